"""Online studies: recruitment-platform ids, resuming by them, completion codes."""

from concurrent.futures import ThreadPoolExecutor

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from tests.study.conftest import SMALL_STUDY
from tests.study.test_service import answer_training

from richpref.study.config import Completion
from richpref.study.db import downgrade, make_engine, migrate
from richpref.study.service import InvalidAnswerError, Study, export_tables, hash_token
from richpref.study.web import create_app

PID = "5f8e2a9c1b3d4e6f7a8b9c0d"


def finish(study, token):
    _, state = answer_training(study, token)
    while state["phase"] == "validation":
        state = study.answer_validation(token, state["position"], "left", [4] * 4, [4] * 4)
    return study.answer_post(token, [4] * len(state["items"]))


def test_the_same_external_id_resumes_instead_of_starting_a_second_participant(make_study):
    study = make_study()
    first = study.register(external_id=PID, external_study="S1", external_session="X1")
    assert not first.resumed
    state = study.state(first.token)
    study.answer_query(
        first.token, state["block"], 0, "left", None if state["block"] == "comparison" else "cars"
    )
    again = study.register(external_id=PID, external_study="S1", external_session="X2")
    assert again.resumed and again.code == first.code and again.token != first.token
    # Both tokens reach the same participant, at the same item.
    assert study.state(again.token) == study.state(first.token)
    assert study.state(again.token)["position"] == 1 and study.state(again.token)["online"]
    people = study.participants()
    assert len(people) == 1
    assert people[["external_id", "external_study", "external_session"]].values.tolist() == [
        [PID, "S1", "X1"]
    ]
    assert study.resume(PID).code == first.code


def test_a_participant_without_external_id_is_not_online(make_study):
    study = make_study()
    token, _ = study.create_participant()
    assert study.state(token)["online"] is False
    assert study.participants()["external_id"].isna().all()


@pytest.mark.parametrize("bad", ["", "a b", "x" * 129, "<script>", "ü", 7])
def test_malformed_external_ids_are_refused(make_study, bad):
    study = make_study()
    with pytest.raises(InvalidAnswerError, match="external_id"):
        study.register(external_id=bad)
    assert study.participants().empty


def test_concurrent_registrations_with_one_id_make_one_participant(make_study):
    study = make_study()
    with ThreadPoolExecutor(6) as pool:
        results = list(pool.map(lambda _: study.register(external_id=PID), range(6)))
    assert len({r.code for r in results}) == 1
    assert sum(not r.resumed for r in results) == 1
    assert len(study.participants()) == 1
    assert len(export_tables(study.sessions)["training"]) == 1  # one first query, not six


def test_the_last_page_carries_the_completion_code_and_url(make_study, study_domain, tmp_path):
    url = "https://app.prolific.com/submissions/complete?cc=C1A2B3"
    study = make_study()
    completed = Study(
        study_domain, study.sessions, SMALL_STUDY, completion=Completion("C1A2B3", url)
    )
    token = completed.register(external_id=PID).token
    state = finish(completed, token)
    assert state["phase"] == "done"
    assert state["completion"] == {"code": "C1A2B3", "url": url}
    assert finish(study, study.create_participant()[0])["completion"] == {"code": None, "url": None}


@pytest.mark.parametrize(
    ("code", "url"),
    [("", None), ("x" * 65, None), (None, "javascript:alert(1)"), (None, "ftp://x")],
)
def test_bad_completion_settings_are_refused(code, url):
    with pytest.raises(ValueError, match="completion"):
        Completion(code, url)


def test_deleting_a_participant_deletes_their_external_id_and_tokens(make_study):
    study = make_study()
    registration = study.register(external_id=PID)
    study.resume(PID)
    study.delete_participant(registration.code)
    with study.sessions() as session:
        assert session.scalar(sa.text("SELECT count(*) FROM participant_tokens")) == 0
    assert not study.register(external_id=PID).resumed  # a fresh participant


def test_over_http(make_study):
    study = make_study()
    with TestClient(create_app(study), base_url="http://127.0.0.1") as client:
        body = {"consent": True, "external_id": PID, "external_study": "S", "external_session": "X"}
        first = client.post("/api/participants", json=body)
        assert first.status_code == 201 and "resumed" not in first.json()
        again = client.post("/api/participants", json=body)
        assert again.status_code == 200 and again.json()["resumed"] is True
        assert again.json()["code"] == first.json()["code"]
        resumed = client.post("/api/resume", json={"external_id": PID})
        assert resumed.status_code == 200 and resumed.json()["code"] == first.json()["code"]
        assert client.post("/api/resume", json={"external_id": "unknown1"}).status_code == 404
        for bad in ({"external_id": "a b"}, {"external_id": ""}, {}, {"external_id": PID, "x": 1}):
            assert client.post("/api/resume", json=bad).status_code == 422
        bad = {"consent": True, "external_id": "x" * 129}
        assert client.post("/api/participants", json=bad).status_code == 422
        state = client.get("/api/state", headers={"X-Participant-Token": resumed.json()["token"]})
        assert state.json()["online"] is True
    assert len(study.participants()) == 1


def test_the_migration_keeps_every_existing_token(tmp_path):
    """A database made by the first schema: its participants' tokens still work after 0002."""
    engine = make_engine(str(tmp_path / "old.db"))
    migrate(engine, "0001")
    with engine.begin() as connection:
        connection.execute(
            sa.text(
                "INSERT INTO participants (code, token_hash, block_order, seed, simulated, "
                "created_at, updated_at) VALUES ('AB12CD34', :h, 'comparison,rich', 7, 0, "
                "'2026-01-01 00:00:00', '2026-01-01 00:00:00')"
            ),
            {"h": hash_token("old-token")},
        )
        connection.execute(
            sa.text(
                "INSERT INTO training_queries (participant_id, block, position, query_index, "
                "a_on_left, shown_at, answered_at, choice) VALUES (1, 'comparison', 0, 3, 1, "
                "'2026-01-01 00:00:00', '2026-01-01 00:01:00', 0)"
            )
        )
    migrate(engine)
    with engine.connect() as connection:
        rows = connection.execute(sa.text("SELECT token_hash FROM participant_tokens")).all()
        assert rows == [(hash_token("old-token"),)]
        # Rebuilding the participants table must not cascade into the answers.
        answers = connection.execute(
            sa.text("SELECT participant_id, query_index FROM training_queries")
        )
        assert answers.all() == [(1, 3)]
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    downgrade(engine, "0001")
    with engine.connect() as connection:
        rows = connection.execute(sa.text("SELECT code, token_hash FROM participants")).all()
        assert rows == [("AB12CD34", hash_token("old-token"))]
    engine.dispose()
