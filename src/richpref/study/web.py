"""The study's HTTP interface (FastAPI): the participant's JSON API, the page, the admin side.

Participant endpoints take the participant's token in the ``X-Participant-Token`` header
(the browser keeps it in local storage, so a reload continues where it left off). Every
request body is validated by pydantic (unknown fields are refused); the study's own checks
raise a :class:`~richpref.study.service.StudyError`, answered with the status
:data:`ERROR_STATUS` maps it to (404 unknown token, 409 wrong or changed item, 422 invalid
value) and ``{"detail": message}``.

The admin pages use HTTP Basic authentication (user ``admin``) against the scrypt hash
stored in the database.

Protections (:mod:`richpref.study.security`): only the Host names in ``allowed_hosts`` are
served (400 otherwise; default the loopback names), request bodies are limited to 64 KiB
(413), every response carries a strict Content-Security-Policy and the other security
headers, failed admin logins are throttled per client address (429 with ``Retry-After``,
before the password is checked), state-changing admin routes need a same-origin request and
the admin page's CSRF token (403), 422 bodies never echo the input, and CSV exports defuse
spreadsheet formulas. The OpenAPI schema declares every error body.
"""

from __future__ import annotations

import hmac
import html
import io
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Literal

import pandas as pd
from fastapi import Depends, FastAPI, Form, Header, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.security import HTTPBasic, HTTPBasicCredentials
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from richpref.study import codebook
from richpref.study.bodies import (
    AnswerBody,
    ConsentBody,
    PostBody,
    ResumeBody,
    Status,
    ValidationBody,
    WithdrawBody,
    answer_body,
)
from richpref.study.config import STATUSES
from richpref.study.security import (
    DEFAULT_ALLOWED_HOSTS,
    CsrfGuard,
    LoginThrottle,
    SecurityMiddleware,
    client_address,
    error_responses,
    same_origin,
    validation_error_handler,
)
from richpref.study.service import (
    InvalidAnswerError,
    Study,
    StudyError,
    UnknownParticipantError,
    WrongItemError,
    csv_text,
)

STATIC = Path(__file__).parent / "static"
IMMUTABLE = "public, max-age=31536000, immutable"
"""The cache policy of a URL whose content never changes (sprites: the URL names the domain)."""
TABLES = ("participants", "training", "validation", "post", "protocols")


ERROR_STATUS: dict[type[StudyError], int] = {
    UnknownParticipantError: 404,
    WrongItemError: 409,
    InvalidAnswerError: 422,
    StudyError: 400,
}
"""The HTTP status of each error the study raises (the nearest class in its MRO decides)."""


def error_status(error: StudyError) -> int:
    """The HTTP status answering ``error`` (:data:`ERROR_STATUS`)."""
    return next(ERROR_STATUS[c] for c in type(error).__mro__ if c in ERROR_STATUS)


Token = Annotated[str, Header(alias="X-Participant-Token", min_length=1)]
_basic = HTTPBasic(realm="richpref study admin")


def _require_admin(
    request: Request, credentials: Annotated[HTTPBasicCredentials, Depends(_basic)]
) -> None:
    """Checks the admin's HTTP Basic credentials (user ``admin``) against the stored hash.

    A client address locked out by the app's :class:`LoginThrottle` gets 429 without its
    password being checked.
    """
    study: Study = request.app.state.study
    throttle: LoginThrottle = request.app.state.login_throttle
    client = client_address(request)
    wait = throttle.retry_after(client)
    if wait > 0:
        raise HTTPException(
            429,
            "too many failed admin logins: try again later.",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    if not study.has_admin_password():
        raise HTTPException(503, "no admin password is set: run `richpref study admin --db URL`.")
    user_ok = hmac.compare_digest(credentials.username.encode(), b"admin")
    if not (study.check_admin_password(credentials.password) and user_ok):
        throttle.failure(client)
        raise HTTPException(
            401, "wrong admin user or password.", headers={"WWW-Authenticate": "Basic"}
        )
    throttle.success(client)


Admin = Annotated[None, Depends(_require_admin)]


def _require_admin_post(
    request: Request, _: Admin, csrf_token: Annotated[str, Form(max_length=100)] = ""
) -> None:
    """An admin's state-changing request: same-origin, with the admin page's CSRF token."""
    if not same_origin(request.headers):
        raise HTTPException(403, "cross-site request refused: use the admin page.")
    if not request.app.state.csrf.valid(csrf_token):
        raise HTTPException(403, "missing or expired CSRF token: reload the admin page.")


AdminPost = Annotated[None, Depends(_require_admin_post)]
"""For every state-changing admin route (admin credentials, then the CSRF checks)."""


def create_app(study: Study, *, allowed_hosts: Iterable[str] | None = None) -> FastAPI:
    """The web app serving ``study``.

    Args:
        study: the study to serve.
        allowed_hosts: the Host header names served, any port (others get 400: no DNS
            rebinding); default :data:`~richpref.study.security.DEFAULT_ALLOWED_HOSTS`, the
            loopback names. When given, exactly these are served: a server reached by other
            names lists them all (``::1`` or ``[::1]`` alike).
    """
    app = FastAPI(
        title="richpref study", docs_url=None, redoc_url=None, responses=error_responses(400)
    )
    app.state.study = study
    app.state.login_throttle = LoginThrottle()
    app.state.csrf = CsrfGuard(study.shared_secret("admin_csrf"))  # one key for all workers
    hosts = DEFAULT_ALLOWED_HOSTS if allowed_hosts is None else tuple(allowed_hosts)
    app.add_middleware(SecurityMiddleware, allowed_hosts=hosts)
    app.add_exception_handler(RequestValidationError, validation_error_handler)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException) -> Response:
        # FastAPI answers a body its JSON parser gives up on (a number of over 4300 digits)
        # with a 400 that no schema describes; it is an invalid request like any other.
        if error.status_code == 400 and error.detail == "There was an error parsing the body":
            detail = "the request body could not be read as JSON (a number of over 4300 digits?)."
            return JSONResponse({"detail": detail}, status_code=422)
        return await http_exception_handler(request, error)

    @app.exception_handler(StudyError)
    def _study_error(_request: Request, error: StudyError) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=error_status(error))

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:  # browsers ask for it whatever the page links
        return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get(
        "/media/frames/{key}/{split}/{where}/{which}.png",
        response_class=Response,
        responses={200: {"content": {"image/png": {}}, "description": "The sprite (PNG)."}}
        | error_responses(404, 422),
    )
    def frames(
        key: Annotated[str, PathParam(max_length=64)],
        split: Literal["train", "test"],
        where: Annotated[int, PathParam(ge=0, le=10**6)],
        which: Annotated[int, PathParam(ge=0, le=10**6)],
    ) -> Response:
        """One trajectory's frames, tiled into one PNG, for a domain other than driving.

        The URL is in the state's ``frames`` (with the tiles' layout); it names the domain,
        so the response is cached for good.
        """
        sprite = study.content.sprite(key, split, where, which)
        if sprite is None:
            raise HTTPException(404, "no such frames: take the URL from the state.")
        return Response(sprite, media_type="image/png", headers={"Cache-Control": IMMUTABLE})

    @app.get("/api/meta")
    def meta() -> dict:
        """The features in plain words, the questionnaire items and the road geometry."""
        return study.meta()

    @app.post(
        "/api/participants",
        status_code=201,
        responses={200: {"description": "A known external id: the participant resumes."}}
        | error_responses(413, 422),
    )
    def register(body: ConsentBody, response: Response) -> dict:
        """Registers a participant who consented; returns their token.

        A known ``external_id`` resumes that participant (200, ``resumed: true``) instead of
        registering a second one.
        """
        registration = study.register(
            status=body.status,
            external_id=body.external_id,
            external_study=body.external_study,
            external_session=body.external_session,
        )
        if registration.resumed:
            response.status_code = 200
            return {"token": registration.token, "code": registration.code, "resumed": True}
        return {"token": registration.token, "code": registration.code}

    @app.post("/api/resume", responses=error_responses(404, 413, 422))
    def resume(body: ResumeBody) -> dict:
        """A new token for the participant with this external id (their older ones still work)."""
        registration = study.resume(body.external_id)
        return {"token": registration.token, "code": registration.code}

    @app.get("/api/state", responses=error_responses(404, 422))
    def state(token: Token) -> dict:
        """The participant's current item."""
        return study.state(token)

    def answer(body: AnswerBody, token: Token) -> dict:
        """A training answer; returns the next state."""
        return study.answer_query(token, body.block, body.position, body.choice, body.feature)

    # The body's model is this study's (its blocks and features), built at run time; the
    # module's postponed annotations cannot name it, so it is set on the function itself.
    answer.__annotations__["body"] = answer_body(study.config.blocks, study.feature_names)
    app.post("/api/answer", responses=error_responses(404, 409, 413, 422))(answer)

    @app.post("/api/validation", responses=error_responses(404, 409, 413, 422))
    def validation(body: ValidationBody, token: Token) -> dict:
        """A validation answer; returns the next state."""
        return study.answer_validation(
            token, body.position, body.choice, body.ratings.left, body.ratings.right
        )

    @app.post("/api/post", responses=error_responses(404, 409, 413, 422))
    def post(body: PostBody, token: Token) -> dict:
        """The post-study questionnaire; returns the final state."""
        return study.answer_post(token, body.ratings, body.comment)

    @app.post("/api/withdraw", responses=error_responses(404, 413, 422))
    def withdraw(body: WithdrawBody, token: Token) -> dict:
        """Withdraws the participant, from any page; returns the withdrawn state.

        Their answers are deleted, or kept flagged as withdrawn, as the protocol says.
        """
        return study.withdraw(token)

    @app.get(
        "/admin",
        response_class=Response,  # not HTMLResponse: the errors are JSON
        responses={
            200: {"content": {"text/html": {"schema": {"type": "string"}}}},
            **error_responses(401, 429, 503),
        },
    )
    def admin_page(_: Admin) -> HTMLResponse:
        return HTMLResponse(_admin_html(study, app.state.csrf.token()))

    @app.get(
        "/admin/export/{table}.{fmt}",
        response_class=Response,
        responses={
            200: {"content": {"text/csv": {}, "application/vnd.apache.parquet": {}}},
            **error_responses(401, 404, 422, 429, 503),
        },
    )
    def export(table: str, fmt: str, _: Admin) -> Response:
        if table not in (*TABLES, "codebook") or fmt not in ("csv", "parquet"):
            raise HTTPException(404, f"export one of {TABLES} or the codebook as .csv or .parquet.")
        frame = (
            codebook.to_frame(study.codebook()) if table == "codebook" else study.tables()[table]
        )
        if fmt == "csv":
            return Response(
                csv_text(frame),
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

    @app.post(
        "/admin/participants/{code}/delete",
        response_class=RedirectResponse,
        status_code=303,
        responses=error_responses(401, 403, 404, 413, 422, 429, 503),
    )
    def delete(
        code: str, _: AdminPost, confirm: Annotated[str, Form(max_length=100)] = ""
    ) -> Response:
        if confirm != code:
            raise HTTPException(422, "type the participant's code to confirm the deletion.")
        study.delete_participant(code)
        return RedirectResponse("/admin", status_code=303)

    @app.post(
        "/admin/participants/{code}/status",
        response_class=RedirectResponse,
        status_code=303,
        responses=error_responses(401, 403, 404, 413, 422, 429, 503),
    )
    def set_status(code: str, _: AdminPost, status: Annotated[Status, Form()]) -> Response:
        """Marks a participant real, pilot or test (the analysis analyses real ones only)."""
        study.set_status(code, status)
        return RedirectResponse("/admin", status_code=303)

    return app


MISSING = "\N{EN DASH}"
"""What the admin page shows for a missing value (an unfinished participant's timestamps)."""


def _cell(value: object) -> str:
    """An admin table cell: HTML-escaped, :data:`MISSING` if missing, timestamps to the second."""
    if value is None or (not isinstance(value, str | list | dict) and pd.isna(value)):
        return MISSING
    if isinstance(value, pd.Timestamp):
        value = value.strftime("%Y-%m-%d %H:%M:%S")
    return html.escape(str(value)) if str(value) != "" else MISSING


def _admin_html(study: Study, csrf_token: str) -> str:
    """The admin page: every participant (comments, simulated ones marked), exports, delete.

    Each delete form carries ``csrf_token`` and asks for the participant's code to be typed;
    ``/static/admin.js`` (no inline script: the CSP forbids it) asks for a confirmation too.
    """
    people = study.participants()
    comments = study.tables()["post"].set_index("participant")["comment"].to_dict()
    external = "external_id" in people.columns
    simulated = int(people["simulated"].astype(bool).sum()) if len(people) else 0
    rows = []
    for _, p in people.iterrows():
        code = html.escape(str(p["participant"]))
        badge = '<span class="badge">simulated</span>' if p["simulated"] else ""
        options = "".join(
            f'<option value="{s}"{" selected" if s == p["status"] else ""}>{s}</option>'
            for s in STATUSES
        )
        cells = [
            f"<td>{code} {badge}</td>",
            f'<td><form class="status" method="post" action="/admin/participants/{code}/status">'
            f'<input type="hidden" name="{CsrfGuard.FIELD}" value="{html.escape(csrf_token)}">'
            f'<select name="status" aria-label="status of {code}">{options}</select>'
            '<button type="submit">set</button></form></td>',
            *([f"<td>{_cell(p['external_id'])}</td>"] if external else []),
            *(
                f"<td>{_cell(p[c])}</td>"
                for c in (
                    "block_order",
                    "training_answered",
                    "validation_answered",
                    "created_at",
                    "last_answered_at",
                    "completed_at",
                )
            ),
            f'<td class="comment">{_cell(comments.get(p["participant"]))}</td>',
        ]
        row_class = ' class="simulated"' if p["simulated"] else ""
        rows.append(
            f"<tr{row_class}>"
            + "".join(cells)
            + f'<td><form class="delete" method="post" action="/admin/participants/{code}/delete"'
            f' data-code="{code}">'
            f'<input type="hidden" name="{CsrfGuard.FIELD}" value="{html.escape(csrf_token)}">'
            f'<input type="text" name="confirm" required autocomplete="off" size="10"'
            f' placeholder="type {code}" aria-label="type {code} to confirm">'
            '<button type="submit">delete</button></form></td></tr>'
        )
    per_block = study.config.queries_per_block
    exports = " · ".join(
        f'{t}: <a href="/admin/export/{t}.csv">CSV</a> <a href="/admin/export/{t}.parquet">'
        "Parquet</a>"
        for t in (*TABLES, "codebook")
    )
    head = "".join(
        f"<th>{name}</th>"
        for name in (
            "code",
            "status (real, pilot, test)",
            *(["external id"] if external else []),
            "order",
            f"training answers (of {len(study.config.blocks) * per_block})",
            f"validation answers (of {study.config.validation_items})",
            "started",
            "last answer",
            "completed",
            "comment",
            "delete (type the code)",
        )
    )
    return (
        '<!doctype html><html><head><meta charset="utf-8"><title>richpref study: admin</title>'
        '<link rel="stylesheet" href="/static/style.css">'
        '<link rel="icon" href="/favicon.ico" type="image/svg+xml">'
        '<script src="/static/admin.js" defer></script></head><body class="admin">'
        f"<h1>Study participants ({len(people)}: {_status_counts(people, simulated)})</h1>"
        "<p>Only real participants are analysed by default: mark the lab's pilot runs and "
        "tests as such (or start them at <code>/?status=pilot</code>).</p>"
        f"<p>Export: {exports}</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
        "</body></html>"
    )


def _status_counts(people: pd.DataFrame, simulated: int) -> str:
    """``"5 real, 2 pilot, 0 test; 3 simulated"`` (the statuses of the people, not the program)."""
    people = people[~people["simulated"].astype(bool)] if len(people) else people
    counts = people["status"].value_counts() if len(people) else pd.Series(dtype=int)
    marked = ", ".join(f"{int(counts.get(s, 0))} {s}" for s in STATUSES)
    return f"{marked}; {simulated} simulated"
