"""Several server processes on one database; start-up that says what it is doing."""

import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from tests.study.conftest import SMALL_STUDY, Server
from tests.study.test_server import _replay_matches

from richpref.study.db import open_database
from richpref.study.service import Study, export_tables
from richpref.study.simulate import http_participant, participant_for

pytestmark = pytest.mark.slow
STAGE = re.compile(r"^\[\s*\d+\.\d s\] ", re.MULTILINE)


class Alternating:
    """An httpx.Client-like object that sends each request to the next of several servers."""

    def __init__(self, urls):
        self.clients = [httpx.Client(base_url=url, timeout=60) for url in urls]
        self.calls = 0

    def _next(self):
        self.calls += 1
        return self.clients[self.calls % len(self.clients)]

    def get(self, *args, **kwargs):
        return self._next().get(*args, **kwargs)

    def post(self, *args, **kwargs):
        return self._next().post(*args, **kwargs)

    def close(self):
        for client in self.clients:
            client.close()


def _check_nothing_lost_or_duplicated(url, study_domain, count):
    engine, sessions = open_database(url)
    tables = export_tables(sessions)
    people = tables["participants"]
    assert len(people) == count and people["completed_at"].notna().all()
    training = tables["training"]
    assert training["answered_at"].notna().all()
    assert not training.duplicated(["participant", "block", "position"]).any()
    assert (training.groupby("participant").size() == 2 * SMALL_STUDY.queries_per_block).all()
    assert (
        tables["validation"].groupby("participant").size() == SMALL_STUDY.validation_items
    ).all()
    assert len(tables["post"]) == count
    # Every shown query is the one the participant's own answers lead to.
    _replay_matches(Study(study_domain, sessions, SMALL_STUDY), training)
    engine.dispose()


def test_two_server_processes_share_one_postgresql_database(
    postgres_url, study_artifacts, study_domain, tmp_path
):
    _, root, config_file = study_artifacts
    secret = tmp_path / "admin-password"  # whichever server makes the password writes it
    pw = ["--admin-password-file", str(secret)]
    servers = [Server(postgres_url, root, config_file, *pw, log_dir=tmp_path) for _ in range(2)]
    for server in servers:  # both start together: migrations and settings must not race
        server.launch()
    try:
        for server in servers:
            server.wait_ready()

        def one(k):
            client = Alternating([s.url for s in servers[k % 2 :] + servers[: k % 2]])
            try:
                return http_participant(client, participant_for(study_domain, k))
            finally:
                client.close()

        with ThreadPoolExecutor(10) as pool:
            tokens = list(pool.map(one, range(10)))
        assert len(set(tokens)) == 10
        _check_nothing_lost_or_duplicated(postgres_url, study_domain, 10)
        # The admin page of one server issues a CSRF token the other accepts (a shared key).
        logs = "".join(server.log_path.read_text() for server in servers)
        assert logs.count(f"admin password written to {secret}") == 1
        password = secret.read_text().strip()
        assert password not in logs
        auth = ("admin", password)
        page = httpx.get(f"{servers[0].url}/admin", auth=auth).text
        csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
        code = re.search(r'action="/admin/participants/([0-9A-F]+)/delete"', page).group(1)
        deleted = httpx.post(
            f"{servers[1].url}/admin/participants/{code}/delete",
            data={"csrf_token": csrf, "confirm": code},
            headers={"Origin": servers[1].url},
            auth=auth,
        )
        assert deleted.status_code in (200, 303), deleted.text
    finally:
        for server in servers:
            server.stop()
    engine, sessions = open_database(postgres_url)
    assert code not in set(export_tables(sessions)["participants"]["participant"])
    engine.dispose()


def test_serve_with_two_workers_on_postgresql(
    postgres_url, study_artifacts, study_domain, tmp_path
):
    _, root, config_file = study_artifacts
    server = Server(postgres_url, root, config_file, "--workers", "2", log_dir=tmp_path)
    server.start()
    try:

        def one(k):
            with httpx.Client(base_url=server.url, timeout=60) as client:
                return http_participant(client, participant_for(study_domain, k))

        with ThreadPoolExecutor(8) as pool:
            list(pool.map(one, range(8)))
    finally:
        server.stop()
    log = server.log_path.read_text()
    assert len(set(re.findall(r"worker (\d+): ready", log))) == 2, log[-2000:]
    _check_nothing_lost_or_duplicated(postgres_url, study_domain, 8)


def test_start_up_prints_timed_stages_when_stdout_is_not_a_terminal(study_artifacts, tmp_path):
    _, root, config_file = study_artifacts
    args = [sys.executable, "-m", "richpref.cli", "study", "serve", "--no-serve"]
    args += ["--db", str(tmp_path / "s.db"), "--artifacts", str(root), "--domain", str(config_file)]
    args += ["--queries-per-block", "3", "--validation-items", "3"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, check=True)
    stages = STAGE.findall(done.stdout)
    assert len(stages) >= 6, done.stdout
    for text in (
        "opening the database",
        "driving artifact",
        "rolling out every drive",
        "building the selection tables of the rich block",
        "pass the perceptibility criterion",
    ):
        assert re.search(rf"^\[\s*\d+\.\d s\] .*{text}", done.stdout, re.MULTILINE), done.stdout
