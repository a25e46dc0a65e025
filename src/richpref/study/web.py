"""The study's HTTP interface (FastAPI): the participant's JSON API, the page, the admin side.

Participant endpoints take the participant's token in the ``X-Participant-Token`` header
(the browser keeps it in local storage, so a reload continues where it left off). Every
request body is validated by pydantic (unknown fields are refused); the study's own checks
raise :class:`~richpref.study.service.StudyError`, answered with its status (404 unknown
token, 409 wrong or changed item, 422 invalid value) and ``{"detail": message}``.

The admin pages use HTTP Basic authentication (user ``admin``) against the scrypt hash
stored in the database.
"""

from __future__ import annotations

import hmac
import html
import io
from pathlib import Path
from typing import Annotated, Literal

from fastapi import Depends, FastAPI, Form, Header, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.security import HTTPBasic, HTTPBasicCredentials
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field

from richpref.study.service import Study, StudyError

STATIC = Path(__file__).parent / "static"
TABLES = ("participants", "training", "validation", "post")
Rating = Annotated[int, Field(ge=1, le=7, strict=True)]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ConsentBody(_Body):
    """Consent to take part (must be ``true``)."""

    consent: Literal[True]


class AnswerBody(_Body):
    """A training answer."""

    block: Literal["comparison", "rich"]
    position: Annotated[int, Field(ge=0, strict=True)]
    choice: Literal["left", "right"]
    feature: str | None = None


class RatingsBody(_Body):
    """The Table 1 ratings of the two trajectories."""

    left: Annotated[list[Rating], Field(min_length=4, max_length=4)]
    right: Annotated[list[Rating], Field(min_length=4, max_length=4)]


class ValidationBody(_Body):
    """A validation answer."""

    position: Annotated[int, Field(ge=0, strict=True)]
    choice: Literal["left", "right"]
    ratings: RatingsBody


class PostBody(_Body):
    """The post-study questionnaire."""

    ratings: Annotated[list[Rating], Field(min_length=5, max_length=5)]
    comment: Annotated[str, Field(max_length=4000)] = ""


Token = Annotated[str, Header(alias="X-Participant-Token", min_length=1)]
_basic = HTTPBasic(realm="richpref study admin")


def _require_admin(
    request: Request, credentials: Annotated[HTTPBasicCredentials, Depends(_basic)]
) -> None:
    """Checks the admin's HTTP Basic credentials (user ``admin``) against the stored hash."""
    study: Study = request.app.state.study
    if not study.has_admin_password():
        raise HTTPException(503, "no admin password is set: run `richpref study admin --db URL`.")
    user_ok = hmac.compare_digest(credentials.username.encode(), b"admin")
    if not (study.check_admin_password(credentials.password) and user_ok):
        raise HTTPException(
            401, "wrong admin user or password.", headers={"WWW-Authenticate": "Basic"}
        )


Admin = Annotated[None, Depends(_require_admin)]


def create_app(study: Study) -> FastAPI:
    """The web app serving ``study``."""
    app = FastAPI(title="richpref study", docs_url=None, redoc_url=None)
    app.state.study = study

    @app.exception_handler(StudyError)
    def _study_error(_request: Request, error: StudyError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=error.status)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/meta")
    def meta() -> dict:
        """The features in plain words, the questionnaire items and the road geometry."""
        return study.meta()

    @app.post("/api/participants", status_code=201)
    def register(body: ConsentBody) -> dict:
        """Registers a participant who consented; returns their token."""
        token, code = study.create_participant()
        return {"token": token, "code": code}

    @app.get("/api/state")
    def state(token: Token) -> dict:
        """The participant's current item."""
        return study.state(token)

    @app.post("/api/answer")
    def answer(body: AnswerBody, token: Token) -> dict:
        """A training answer; returns the next state."""
        return study.answer_query(token, body.block, body.position, body.choice, body.feature)

    @app.post("/api/validation")
    def validation(body: ValidationBody, token: Token) -> dict:
        """A validation answer; returns the next state."""
        return study.answer_validation(
            token, body.position, body.choice, body.ratings.left, body.ratings.right
        )

    @app.post("/api/post")
    def post(body: PostBody, token: Token) -> dict:
        """The post-study questionnaire; returns the final state."""
        return study.answer_post(token, body.ratings, body.comment)

    @app.get("/admin", response_class=HTMLResponse)
    def admin_page(_: Admin) -> str:
        return _admin_html(study)

    @app.get("/admin/export/{table}.{fmt}")
    def export(table: str, fmt: str, _: Admin) -> Response:
        if table not in TABLES or fmt not in ("csv", "parquet"):
            raise HTTPException(404, f"export one of {TABLES} as .csv or .parquet.")
        frame = study.tables()[table]
        if fmt == "csv":
            return Response(
                frame.to_csv(index=False),
                media_type="text/csv",
                headers={"Content-Disposition": f'attachment; filename="{table}.csv"'},
            )
        buffer = io.BytesIO()
        frame.to_parquet(buffer, index=False)
        return Response(
            buffer.getvalue(),
            media_type="application/vnd.apache.parquet",
            headers={"Content-Disposition": f'attachment; filename="{table}.parquet"'},
        )

    @app.post("/admin/participants/{code}/delete")
    def delete(code: str, _: Admin, confirm: Annotated[str, Form()] = "") -> Response:
        if confirm != code:
            raise HTTPException(422, "type the participant's code to confirm the deletion.")
        study.delete_participant(code)
        return RedirectResponse("/admin", status_code=303)

    return app


def _admin_html(study: Study) -> str:
    people = study.participants()
    rows = []
    for _, p in people.iterrows():
        code = html.escape(str(p["participant"]))
        rows.append(
            "<tr>"
            + "".join(
                f"<td>{html.escape(str(v))}</td>"
                for v in (
                    p["participant"],
                    p["block_order"],
                    "yes" if p["simulated"] else "",
                    p["training_answered"],
                    p["validation_answered"],
                    p["created_at"],
                    p["updated_at"],
                    p["completed_at"] if p["completed_at"] is not None else "",
                )
            )
            + f'<td><form method="post" action="/admin/participants/{code}/delete" '
            f"onsubmit=\"return confirm('Delete {code} and all their answers?')\">"
            f'<input type="hidden" name="confirm" value="{code}">'
            '<button type="submit">delete</button></form></td></tr>'
        )
    per_block = study.config.queries_per_block
    exports = " · ".join(
        f'{t}: <a href="/admin/export/{t}.csv">CSV</a> <a href="/admin/export/{t}.parquet">'
        "Parquet</a>"
        for t in TABLES
    )
    head = (
        "<th>code</th><th>order</th><th>simulated</th>"
        f"<th>training answers (of {2 * per_block})</th>"
        f"<th>validation answers (of {study.config.validation_items})</th>"
        "<th>started</th><th>last answer</th><th>completed</th><th></th>"
    )
    return (
        '<!doctype html><html><head><meta charset="utf-8"><title>richpref study: admin</title>'
        '<link rel="stylesheet" href="/static/style.css"></head><body class="admin">'
        f"<h1>Study participants ({len(people)})</h1><p>Export: {exports}</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
        "</body></html>"
    )
