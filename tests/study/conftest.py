import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest
import sqlalchemy as sa
from tests.conftest import SMALL

from richpref.driving import artifact
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.service import Study

POSTGRES = os.environ.get("RICHPREF_TEST_POSTGRES_URL")
STUDY_DOMAIN = SMALL  # the driving tests' small domain: 35 queries, 30 hypotheses
SMALL_STUDY = StudyConfig(queries_per_block=3, validation_items=3)


@pytest.fixture(scope="session")
def study_artifacts(tmp_path_factory, small_domain):
    """A small driving domain saved where `--artifacts DIR --domain FILE` finds it."""
    root = tmp_path_factory.mktemp("study-artifacts")
    domain = small_domain  # built once per test run, shared with the other test packages
    artifact.save(domain, artifact.artifact_dir(STUDY_DOMAIN, root))
    config_file = root / "domain.json"
    config_file.write_text(json.dumps(artifact.config_to_dict(STUDY_DOMAIN)))
    return domain, root, config_file


@pytest.fixture(scope="session")
def study_domain(study_artifacts):
    return study_artifacts[0]


PENDULUM_STUDY = StudyConfig(queries_per_block=3, validation_items=2)


@pytest.fixture(scope="session")
def pendulum_artifact(tmp_path_factory):
    """A tiny Pendulum-v1 domain artifact (any domain's study): ``(domain, directory)``."""
    from richpref.domains.artifact import load_or_build
    from richpref.domains.build import FeatureDomainConfig
    from richpref.domains.classic_control import PENDULUM
    from richpref.domains.gymnasium_source import GymnasiumSource

    config = FeatureDomainConfig(
        num_train_situations=4,
        num_test_situations=2,
        num_hypotheses=24,
        num_truths=6,
        num_plausible=7,
        scale_samples=8,
    )
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=10)
    domain, directory, _ = load_or_build(source, config, tmp_path_factory.mktemp("pendulum"))
    return domain, directory


@pytest.fixture
def make_pendulum_study(pendulum_artifact, tmp_path):
    """Builds studies on the Pendulum domain: make_pendulum_study(config=..., db=...)."""
    engines = []

    def make(config=PENDULUM_STUDY, db=None):
        engine, sessions = open_database(str(db or tmp_path / "pendulum.db"))
        engines.append(engine)
        return Study(pendulum_artifact[0], sessions, config)

    yield make
    for engine in engines:
        engine.dispose()


@pytest.fixture
def make_study(study_domain, tmp_path):
    """Builds studies on fresh SQLite files: make_study(config=..., db=...)."""
    engines = []

    def make(config=SMALL_STUDY, db=None, **options):
        engine, sessions = open_database(str(db or tmp_path / "study.db"))
        engines.append(engine)
        return Study(study_domain, sessions, config, **options)

    yield make
    for engine in engines:
        engine.dispose()


@pytest.fixture
def postgres_url():
    """A fresh PostgreSQL database (dropped afterwards) on RICHPREF_TEST_POSTGRES_URL's server."""
    if not POSTGRES:
        pytest.skip("set RICHPREF_TEST_POSTGRES_URL (.ci/run starts a PostgreSQL server)")
    name = f"richpref_test_{secrets.token_hex(4)}"
    admin = sa.create_engine(POSTGRES, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(sa.text(f"CREATE DATABASE {name}"))
    url = sa.engine.make_url(POSTGRES).set(database=name).render_as_string(hide_password=False)
    yield url
    with admin.connect() as connection:
        connection.execute(sa.text(f"DROP DATABASE {name} WITH (FORCE)"))
    admin.dispose()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Server:
    """`richpref study serve` in a subprocess, on a free loopback port."""

    def __init__(self, db, artifacts, config_file, *extra, log_dir=None):
        self.db, self.artifacts, self.config_file, self.extra = db, artifacts, config_file, extra
        self.log_dir = log_dir or self.db.parent
        self.process = None
        self.port = free_port()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 120.0) -> "Server":
        return self.launch().wait_ready(timeout)

    def launch(self) -> "Server":
        """Starts the process without waiting for it to serve."""
        args = [
            sys.executable,
            "-m",
            "richpref.cli",
            "study",
            "serve",
            "--db",
            str(self.db),
            "--port",
            str(self.port),
            "--artifacts",
            str(self.artifacts),
            "--domain",
            str(self.config_file),
            "--queries-per-block",
            str(SMALL_STUDY.queries_per_block),
            "--validation-items",
            str(SMALL_STUDY.validation_items),
            *self.extra,
        ]
        env = dict(os.environ, JAX_PLATFORMS="cpu")
        self.log = open(self.log_path, "ab")
        self.process = subprocess.Popen(  # in its log's folder: what it writes stays there
            args, stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=self.log_dir
        )
        return self

    @property
    def log_path(self):
        return self.log_dir / f"server-{self.port}.log"

    def wait_ready(self, timeout: float = 120.0) -> "Server":
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited: {self.read_log()}")
            try:
                if httpx.get(f"{self.url}/api/meta", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        self.stop()
        raise RuntimeError(f"server did not start: {self.read_log()}")

    def read_log(self) -> str:
        self.log.flush()
        return self.log_path.read_text(errors="replace")[-3000:]

    def kill(self) -> None:
        """Kills the server without letting it shut down (as a crash would)."""
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(30)
        self.log.close()

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()
        if not self.log.closed:
            self.log.close()


@pytest.fixture
def server(study_artifacts, tmp_path):
    """A running study server on a fresh SQLite database (``server.db``)."""
    _, root, config_file = study_artifacts
    running = Server(tmp_path / "study.db", root, config_file).start()
    yield running
    running.stop()
