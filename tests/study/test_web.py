import io
import re

import httpx
import pandas as pd
import pytest
from fastapi.testclient import TestClient
from tests.study.conftest import SMALL_STUDY

from richpref.study.config import PAPER_OVERALL_ITEMS, POST_ITEMS
from richpref.study.protocol import DEMONSTRATION
from richpref.study.service import (
    InvalidAnswerError,
    StudyError,
    UnknownParticipantError,
    WrongItemError,
    export_tables,
)
from richpref.study.simulate import http_participant, participant_for
from richpref.study.web import ERROR_STATUS, create_app, error_status


@pytest.fixture
def study(make_study):
    made = make_study()
    made.set_admin_password("s3cret")
    return made


@pytest.fixture
def client(study):
    with TestClient(create_app(study), base_url="http://127.0.0.1") as test_client:
        yield test_client


def register(client) -> dict:
    response = client.post("/api/participants", json={"consent": True})
    assert response.status_code == 201
    return {"X-Participant-Token": response.json()["token"]}


def test_the_page_and_its_assets_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "<canvas" in page.text
    assert client.get("/static/app.js").status_code == 200
    icon = client.get("/favicon.ico")  # what every browser asks for: not a 404 in the log
    assert icon.status_code == 200 and icon.headers["content-type"] == "image/svg+xml"
    assert 'rel="icon" href="/favicon.ico"' in page.text
    meta = client.get("/api/meta").json()
    assert [f["name"] for f in meta["features"]][:2] == ["lanes", "fences"]
    assert meta["queries_per_block"] == SMALL_STUDY.queries_per_block
    assert len(meta["validation_items"]) == 4
    assert (
        meta["post_items"]
        == list(DEMONSTRATION.questionnaire)
        == [*POST_ITEMS, *PAPER_OVERALL_ITEMS]
    )


def test_a_simulated_participant_completes_the_study_over_http(client, study):
    token = http_participant(client, participant_for(study.domain, 0))
    state = client.get("/api/state", headers={"X-Participant-Token": token}).json()
    assert state["phase"] == "done"
    tables = export_tables(study.sessions)
    assert tables["training"]["answered_at"].notna().sum() == 2 * SMALL_STUDY.queries_per_block


def test_consent_is_required(client):
    assert client.post("/api/participants", json={"consent": False}).status_code == 422
    assert client.post("/api/participants", json={}).status_code == 422


@pytest.mark.parametrize(
    ("body", "status"),
    [
        ({"block": "comparison", "position": 0, "choice": "middle"}, 422),
        ({"block": "comparison", "position": -1, "choice": "left"}, 422),
        ({"block": "comparison", "position": "0", "choice": "left"}, 422),
        ({"block": "comparison", "position": 0, "choice": "left", "extra": 1}, 422),
        ({"block": "comparison", "position": 0, "choice": "left", "feature": "speed"}, 422),
        ({"block": "comparison", "position": 2, "choice": "left"}, 409),
        ({"block": "rich", "position": 0, "choice": "left", "feature": "speed"}, 409),
        ({"position": 0, "choice": "left"}, 422),
    ],
)
def test_bad_answers_get_a_clear_4xx_and_change_nothing(client, study, body, status):
    headers = register(client)  # participant 1 starts with the comparison block
    before = client.get("/api/state", headers=headers).json()
    response = client.post("/api/answer", json=body, headers=headers)
    assert response.status_code == status
    assert response.json()["detail"]
    assert client.get("/api/state", headers=headers).json() == before
    assert export_tables(study.sessions)["training"]["answered_at"].isna().all()


def test_malformed_bodies_and_tokens(client):
    headers = register(client)
    response = client.post(
        "/api/answer", content=b"{not json", headers=headers | {"Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert client.get("/api/state").status_code == 422  # no token header
    unknown = client.get("/api/state", headers={"X-Participant-Token": "nope"})
    assert unknown.status_code == 404 and "unknown participant token" in unknown.json()["detail"]
    body = {"block": "comparison", "position": 0, "choice": "left"}
    assert (
        client.post("/api/answer", json=body, headers={"X-Participant-Token": "x"}).status_code
        == 404
    )


def test_resubmission_is_idempotent_over_http(client):
    headers = register(client)
    body = {"block": "comparison", "position": 0, "choice": "right"}
    first = client.post("/api/answer", json=body, headers=headers)
    second = client.post("/api/answer", json=body, headers=headers)
    assert first.status_code == second.status_code == 200
    assert first.json() == second.json()
    changed = client.post("/api/answer", json=body | {"choice": "left"}, headers=headers)
    assert changed.status_code == 409


def test_validation_and_post_bodies_are_validated(client, study):
    headers = register(client)
    state = client.get("/api/state", headers=headers).json()
    while state["phase"] == "training":
        body = {"block": state["block"], "position": state["position"], "choice": "left"}
        if state["block"] == "rich":
            body["feature"] = "unknown"
        state = client.post("/api/answer", json=body, headers=headers).json()
    good = {"position": 0, "choice": "left", "ratings": {"left": [4] * 4, "right": [4] * 4}}
    for bad in (
        good | {"ratings": {"left": [4] * 3, "right": [4] * 4}},
        good | {"ratings": {"left": [4, 4, 4, 9], "right": [4] * 4}},
        good | {"ratings": {"left": [4, 4, 4, 4.5], "right": [4] * 4}},
        good | {"choice": "both"},
    ):
        assert client.post("/api/validation", json=bad, headers=headers).status_code == 422
    assert (
        client.post("/api/validation", json=good | {"position": 1}, headers=headers).status_code
        == 409
    )
    n = len(DEMONSTRATION.questionnaire)  # the protocol's items: Table 2's and Fig. 6(c)'s
    assert client.post("/api/post", json={"ratings": [4] * n}, headers=headers).status_code == 409
    for k in range(SMALL_STUDY.validation_items):
        ok = client.post("/api/validation", json=good | {"position": k}, headers=headers)
        assert ok.status_code == 200
    for count in (n - 1, n + 1, 5):
        wrong = client.post("/api/post", json={"ratings": [4] * count}, headers=headers)
        assert wrong.status_code == 422 and f"a list of {n} ratings" in wrong.text
    long = {"ratings": [4] * n, "comment": "x" * 4001}
    assert client.post("/api/post", json=long, headers=headers).status_code == 422
    done = client.post("/api/post", json={"ratings": [4] * n, "comment": "ok"}, headers=headers)
    assert done.json()["phase"] == "done"


def test_admin_needs_the_password(client, study):
    assert client.get("/admin").status_code == 401
    assert client.get("/admin", auth=("admin", "wrong")).status_code == 401
    assert client.get("/admin", auth=("root", "s3cret")).status_code == 401
    http_participant(client, participant_for(study.domain, 1))
    page = client.get("/admin", auth=("admin", "s3cret"))
    assert page.status_code == 200
    code = study.participants()["participant"].iloc[0]
    assert code in page.text
    assert client.get("/admin/export/training.csv").status_code == 401
    # "last answer" is the latest answer's time, and a dash before the first answer (it
    # showed the registration time)
    register(client)
    people = study.participants()
    assert people["last_answered_at"].notna().tolist() == [True, False]
    row = re.findall(r"<tr>(.*?)</tr>", client.get("/admin", auth=("admin", "s3cret")).text)[-1]
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
    started, last, completed = cells[6:9]  # after code, status, external id, order, counts
    assert started != "\N{EN DASH}" and last == "\N{EN DASH}" and completed == "\N{EN DASH}"


def test_admin_exports_and_deletes(client, study):
    auth = ("admin", "s3cret")
    http_participant(client, participant_for(study.domain, 0))
    keep = register(client)
    csv = client.get("/admin/export/training.csv", auth=auth)
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    training = pd.read_csv(io.StringIO(csv.text))
    assert len(training) == 2 * SMALL_STUDY.queries_per_block + 1
    parquet = client.get("/admin/export/validation.parquet", auth=auth)
    assert len(pd.read_parquet(io.BytesIO(parquet.content))) == SMALL_STUDY.validation_items
    assert client.get("/admin/export/secrets.csv", auth=auth).status_code == 404
    participants = pd.read_csv(
        io.StringIO(client.get("/admin/export/participants.csv", auth=auth).text)
    )
    assert "token_hash" not in participants.columns
    code = participants["participant"].iloc[0]
    url = f"/admin/participants/{code}/delete"
    page = client.get("/admin", auth=auth).text
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    form = {"auth": auth, "headers": {"Origin": "http://127.0.0.1"}}
    data = {"confirm": code, "csrf_token": csrf}
    assert client.post(url, data=data | {"confirm": "wrong"}, **form).status_code == 422
    assert client.post(url, data=data, follow_redirects=False, **form).status_code == 303
    assert client.post(url, data=data, **form).status_code == 404
    assert study.participants()["participant"].tolist() == [participants["participant"].iloc[1]]
    assert client.get("/api/state", headers=keep).status_code == 200


def test_the_admin_marks_a_participant_pilot_or_test(client, study):
    auth = ("admin", "s3cret")
    register(client)
    code = study.participants()["participant"].iloc[0]
    page = client.get("/admin", auth=auth).text
    assert f'action="/admin/participants/{code}/status"' in page
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    url = f"/admin/participants/{code}/status"
    form = {"auth": auth, "headers": {"Origin": "http://127.0.0.1"}}
    assert client.post(url, data={"status": "pilot"}, **form).status_code == 403  # no token
    assert client.post(url, data={"status": "vip", "csrf_token": csrf}, **form).status_code == 422
    done = client.post(
        url, data={"status": "pilot", "csrf_token": csrf}, follow_redirects=False, **form
    )
    assert done.status_code == 303
    assert study.participants().set_index("participant").loc[code, "status"] == "pilot"
    assert "0 real, 1 pilot, 0 test; 0 simulated" in client.get("/admin", auth=auth).text
    missing = "/admin/participants/NOSUCH/status"
    assert (
        client.post(missing, data={"status": "test", "csrf_token": csrf}, **form).status_code == 404
    )


def test_admin_without_a_password_says_how_to_set_one(make_study, tmp_path):
    study = make_study(db=tmp_path / "nopass.db")
    with TestClient(create_app(study), base_url="http://127.0.0.1") as client:
        response = client.get("/admin", auth=("admin", "x"))
    assert response.status_code == 503 and "richpref study admin" in response.json()["detail"]


def test_http_participant_reports_errors():
    transport = httpx.MockTransport(lambda request: httpx.Response(500, text="boom"))
    with (
        httpx.Client(transport=transport, base_url="http://x") as client,
        pytest.raises(RuntimeError, match="500 boom"),
    ):
        http_participant(client, None)


def test_the_web_app_maps_each_study_error_to_its_status():
    class Subclass(WrongItemError):
        pass

    errors = [
        UnknownParticipantError("x"),
        WrongItemError("x"),
        InvalidAnswerError("x"),
        StudyError("x"),
        Subclass("x"),
    ]
    assert [error_status(error) for error in errors] == [404, 409, 422, 400, 409]
    assert set(ERROR_STATUS) == {StudyError, *(type(e) for e in errors[:3])}
