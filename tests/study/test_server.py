"""The real server: `richpref study serve` in a subprocess, driven over HTTP."""

import socket
import subprocess
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import httpx
import pytest
from tests.study.conftest import SMALL_STUDY, Server

from richpref.driving.world import FEATURE_NAMES
from richpref.study.db import open_database
from richpref.study.service import export_tables
from richpref.study.simulate import http_participant, participant_for

pytestmark = pytest.mark.slow
PARTICIPANTS = 20


def _replay_matches(study, training) -> None:
    """Each shown query is what the learner picks from that participant's own earlier answers."""
    for (_, block), rows in training.groupby(["participant", "block"]):
        answers = []
        for row in rows.sort_values("position").itertuples():
            expected = study.learners.next_query(block, answers)
            assert row.query_index == expected
            feature = (
                None
                if row.feature in (None, "unknown") or row.feature != row.feature
                else FEATURE_NAMES.index(row.feature)
            )
            answers.append(
                SimpleNamespace(
                    query_index=row.query_index, choice="AB".index(row.choice), feature=feature
                )
            )


def test_twenty_participants_at_once(server, make_study, study_domain):
    def one(k):
        with httpx.Client(base_url=server.url, timeout=60) as client:
            return http_participant(client, participant_for(study_domain, k))

    with ThreadPoolExecutor(PARTICIPANTS) as pool:
        tokens = list(pool.map(one, range(PARTICIPANTS)))
    assert len(set(tokens)) == PARTICIPANTS
    engine, sessions = open_database(str(server.db))
    tables = export_tables(sessions)
    engine.dispose()
    people = tables["participants"]
    assert len(people) == PARTICIPANTS and people["completed_at"].notna().all()
    per = tables["training"].groupby("participant")
    assert (per.size() == 2 * SMALL_STUDY.queries_per_block).all()
    assert tables["training"]["answered_at"].notna().all()
    assert (
        tables["validation"].groupby("participant").size() == SMALL_STUDY.validation_items
    ).all()
    assert len(tables["post"]) == PARTICIPANTS
    assert sorted(people["block_order"].value_counts().tolist()) == [10, 10]
    _replay_matches(make_study(), tables["training"])


def test_a_restart_mid_session_loses_nothing(study_artifacts, study_domain, tmp_path):
    _, root, config_file = study_artifacts
    db = tmp_path / "restart.db"
    first = Server(db, root, config_file).start()
    client = httpx.Client(base_url=first.url, timeout=30)
    token = client.post("/api/participants", json={"consent": True}).json()["token"]
    headers = {"X-Participant-Token": token}
    state = client.get("/api/state", headers=headers).json()
    for _ in range(4):  # into the second block
        body = {"block": state["block"], "position": state["position"], "choice": "left"}
        if state["block"] == "rich":
            body["feature"] = "cars"
        state = client.post("/api/answer", json=body, headers=headers).json()
    client.close()
    engine, sessions = open_database(str(db))
    before = export_tables(sessions)["training"].dropna(subset=["answered_at"])
    engine.dispose()
    assert len(before) == 4
    first.kill()  # no shutdown: as if the machine lost power

    second = Server(db, root, config_file)
    second.port = first.port
    second.start()
    try:
        with httpx.Client(base_url=second.url, timeout=30) as client:
            assert client.get("/api/state", headers=headers).json() == state
            # A resubmission of the last answer (the browser retrying) changes nothing.
            again = client.post("/api/answer", json=body, headers=headers)
            assert again.status_code == 200 and again.json() == state
            participant = participant_for(study_domain, 0)
            while (request := participant.respond(state)) is not None:
                path, body = request
                response = client.post(path, json=body, headers=headers)
                assert response.status_code == 200, response.text
                state = response.json()
        assert state["phase"] == "done"
    finally:
        second.stop()
    engine, sessions = open_database(str(db))
    after = export_tables(sessions)["training"]
    engine.dispose()
    assert len(after) == 2 * SMALL_STUDY.queries_per_block
    columns = ["block", "position", "query_index", "choice", "feature", "answered_at"]
    assert after[columns].head(len(before)).equals(before[columns])


def test_the_server_binds_to_loopback_only(server):
    addresses = subprocess.run(["hostname", "-I"], capture_output=True, text=True).stdout.split()
    outside = [a for a in addresses if not a.startswith("127.") and ":" not in a]
    if not outside:
        pytest.skip("this machine has no non-loopback IPv4 address")
    with pytest.raises(OSError), socket.create_connection((outside[0], server.port), timeout=2):
        pass
    assert httpx.get(f"{server.url}/api/meta").status_code == 200
