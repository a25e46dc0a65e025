"""``richpref study serve|admin|protocol|analyze|export``: the study's command line.

One piece above 500 lines: the study's command group and the start-up of its server (the
timed stages, loading the domain, the protocol, the first admin password, the workers of
``serve --workers N``), which only ``serve`` and its workers use. The start-up helpers are
the seam to move out next (a ``_startup`` module), keeping this module the thin commands.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import typer
from rich.console import Console

from richpref.driving.world import CAR_LENGTH
from richpref.learning import ACQUISITIONS
from richpref.learning.online_beta import DEFAULT_FACTORS
from richpref.study._learners import DEFAULT_CACHED_LEARNERS

study_app = typer.Typer(
    help="The user study web app: serve it, set the admin password, export and analyze.",
    no_args_is_help=True,
)
console = Console()

DB_HELP = (
    "Database: a SQLite file path (its folder must exist), or a SQLAlchemy URL such as "
    "postgresql+psycopg2://user@host/db (needs richpref[postgres])."
)


def _fail(error: object) -> None:
    from rich.markup import escape

    console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=1)


def _open(db: str):
    from richpref.study.db import DatabaseError, open_database

    try:
        return open_database(db)
    except DatabaseError as error:
        _fail(error)
    except Exception as error:  # a server that is down, a wrong password: say so plainly
        _fail(f"cannot open the database {db!r}: {type(error).__name__}: {error}")


class _Stages:
    """Prints each start-up stage with the time since start, also when stdout is no terminal.

    A lab starts the server under systemd or nohup: every line is written and flushed as the
    stage begins, so the log says what the server is doing while it loads.
    """

    EVERY = 15.0
    """Seconds between the lines of a long stage that reports nothing (:meth:`alive`)."""

    def __init__(self, prefix: str = "") -> None:
        self.start = time.monotonic()
        self.prefix = prefix
        self._last = None
        self._said = self.start
        self._current = ""
        self._lock = threading.Lock()

    def __call__(self, stage: str) -> None:
        with self._lock:
            now = time.monotonic()
            self._said = now
            console.print(
                f"[{now - self.start:7.1f} s] {self.prefix}{stage}", highlight=False, soft_wrap=True
            )
            sys.stdout.flush()

    def build(self, stage: str, done: int, total: int) -> None:
        """An artifact build's progress callback: a line per stage and per quarter of it."""
        quarter = (stage, 4 * done // max(total, 1))
        self._current = f"building the driving artifact: {stage} {done}/{total}"
        if quarter != self._last:
            self._last = quarter
            self(self._current)

    @contextlib.contextmanager
    def alive(self, what: str) -> Iterator[None]:
        """While the block runs, a line at least every :data:`EVERY` s saying it still does.

        A build's stage can run for minutes without a callback (compiling the optimiser, one
        slow quarter): the log then still shows the server is working, and on what.
        """
        self._current = what
        done = threading.Event()

        def tick() -> None:
            while not done.wait(min(1.0, self.EVERY / 3)):
                if time.monotonic() - self._said >= self.EVERY:
                    self(f"{self._current} (still working)")

        timer = threading.Thread(target=tick, name="richpref-stages", daemon=True)
        timer.start()
        try:
            yield
        finally:
            done.set()
            timer.join()


def _domain_config(scale: str, domain_file: Path | None):
    from richpref.driving.artifact import ArtifactError, read_config
    from richpref.experiments.presets import SCALES, domain_config

    if scale not in SCALES:
        raise typer.BadParameter(f"choose one of {SCALES}.", param_hint="--scale")
    if domain_file is None:
        return domain_config(scale)
    try:
        return read_config(domain_file)
    except ArtifactError as error:
        _fail(f"--domain {error}")


def _distance_criterion(content) -> str:
    """The threshold a rendered domain's study applies, with the pool's distances."""
    quartiles = np.quantile(content.distances, [0.25, 0.5, 0.75])
    chosen = "the pool's median, the default" if content.config.min_distance is None else "set"
    return (
        f"min_distance={content.min_distance:.4g} ({chosen}; the pool's distances have "
        f"quartiles {quartiles[0]:.4g}, {quartiles[1]:.4g}, {quartiles[2]:.4g})"
    )


def _feature_domain_dir(domain_file: Path | None) -> Path | None:
    """``--domain`` when it is a folder: a built domain artifact's (any domain); else None.

    A folder that holds no domain artifact fails on one line.
    """
    from richpref.domains.artifact import ArtifactError, read_manifest

    if domain_file is None or not domain_file.is_dir():
        return None
    try:
        read_manifest(domain_file)
    except ArtifactError as error:
        _fail(f"--domain {error}")
    return domain_file


def _load_feature_domain(directory: Path, stages: _Stages):
    from richpref.domains.artifact import ArtifactError, load

    stages(f"loading the domain artifact {directory}")
    try:
        domain = load(directory)
    except ArtifactError as error:
        _fail(f"--domain {error}")
    stages(f"{domain.source.name}: {domain.delta_phi.shape[0]} pool queries")
    return domain


def _check_out_folder(out: Path) -> None:
    """Fails on one line when the output folder ``out`` cannot be made or written."""
    from richpref.paths import OutputPathError, check_output_folder

    try:
        check_output_folder(out)
    except OutputPathError as error:
        _fail(f"--out: {error}")


def _load_domain(config, artifacts: Path, stages: _Stages):
    from richpref.driving import artifact

    stages(f"loading (or building) the driving artifact under {artifacts}")
    try:
        with stages.alive("loading (or building) the driving artifact"):
            domain, directory, _ = artifact.load_or_build(config, artifacts, stages.build)
    except artifact.ArtifactError as error:
        _fail(error)
    stages(f"driving artifact {directory}: {domain.delta_phi.shape[0]} pool queries")
    return domain


SERVER_ENV = "RICHPREF_STUDY_SERVER"
"""The environment variable through which ``serve --workers N`` hands its settings to workers."""
OBJECTIVES = tuple(ACQUISITIONS)
"""``--objective``'s choices: every objective of the registry (StudyConfig refuses one that
cannot use the study's models, such as eq. 10 without an epsilon, with the reason)."""


@study_app.command()
def serve(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (loopback only)."),
    port: int = typer.Option(8000, "--port", min=0, max=65535),
    scale: str = typer.Option("paper", "--scale", help="Driving domain: paper or quick."),
    domain_file: Path | None = typer.Option(
        None,
        "--domain",
        help="JSON DomainConfig file (driving), or a built domain artifact's folder (any "
        "domain: `richpref pool build`), whose rendered frames the browser shows.",
    ),
    artifacts: Path = typer.Option(Path("artifacts"), "--artifacts", help="Artifact folder."),
    queries: int = typer.Option(20, "--queries-per-block", min=1),
    validation: int = typer.Option(10, "--validation-items", min=1),
    objective: str = typer.Option(
        "volume_removal",
        "--objective",
        help="How the next query is chosen: volume_removal (the paper's), information_gain, "
        "or another objective of richpref.learning.ACQUISITIONS.",
    ),
    min_separation: float = typer.Option(
        CAR_LENGTH,
        "--min-separation",
        min=0.0,
        help="Show only queries whose two cars get at least this far apart (world units; "
        "0.09 = one car length).",
    ),
    min_travel: float = typer.Option(
        CAR_LENGTH,
        "--min-travel",
        min=0.0,
        help="... and in which each car ends at least this far from where it started (world "
        "units; default one car length: a car that moves less reads as one standing still).",
    ),
    min_distance: float | None = typer.Option(
        None,
        "--min-distance",
        min=0.0,
        help="A domain artifact (--domain DIR): show only queries whose two trajectories are "
        "at least this far apart (the domain's own distance; default: the median of its "
        "pool's distances; 0: all of them).",
    ),
    seed: int = typer.Option(0, "--seed"),
    completion_code: str | None = typer.Option(
        None, "--completion-code", help="Online studies: the code shown on the last page."
    ),
    completion_url: str | None = typer.Option(
        None, "--completion-url", help="Online studies: where the last page redirects."
    ),
    allowed_host: list[str] = typer.Option(
        [],
        "--allowed-host",
        help="Another Host name the server answers to (repeatable), e.g. the name a reverse "
        "proxy forwards; the bound host and the loopback names are always allowed.",
    ),
    workers: int = typer.Option(
        1, "--workers", min=1, help="Server processes (all state is in the database)."
    ),
    simulate: int = typer.Option(
        0, "--simulate", min=0, help="First fill the study with N simulated participants."
    ),
    run_server: bool = typer.Option(True, "--serve/--no-serve", help="Serve after --simulate."),
    learn_beta: bool = typer.Option(
        False,
        "--learn-beta/--fixed-beta",
        help="Learn each participant's beta online (a joint belief over beta = the pilot's x "
        "0.25..4 and theta) instead of fixing the pilot's (the paper).",
    ),
    synthesise: bool = typer.Option(
        False,
        "--synthesise/--pool-queries",
        help="Ask queries synthesised through the driving simulator (warm-started from the "
        "perceptible pool queries, and as perceptible) where they beat the pool, instead of "
        "pool queries only (the paper); the server compiles the synthesis as it starts.",
    ),
    synthesis_steps: int | None = typer.Option(
        None,
        "--synthesis-steps",
        min=1,
        help="With --synthesise: gradient steps per restart of each synthesis (default 60).",
    ),
    protocol_file: Path | None = typer.Option(
        None,
        "--protocol",
        help="The study's protocol (TOML: investigators, contact, the consent texts, what "
        "withdrawing does, the debrief; `richpref study protocol --template` writes one). "
        "Without it the demonstration protocol is served, which names no investigator.",
    ),
    password_file: Path | None = typer.Option(
        None,
        "--admin-password-file",
        help="Where a new admin password is written (readable by its owner only) when the "
        "output is not a terminal, so that it stays out of nohup and journald logs (default: "
        "beside a SQLite database, DB.admin-password; else ./richpref-admin-password).",
    ),
    cached_learners: int = typer.Option(
        DEFAULT_CACHED_LEARNERS,
        "--cached-learners",
        min=0,
        help="Participants' learners each server process keeps between requests (~31 kB "
        "each), so an answer costs the same whatever came before; 0 replays every block's "
        "answers at each request. The database stays the only record either way.",
    ),
) -> None:
    """Starts the study server (creating and migrating the database if needed)."""
    from richpref.driving import artifact
    from richpref.study.config import Completion, StudyConfig
    from richpref.study.security import DEFAULT_ALLOWED_HOSTS as LOOPBACK
    from richpref.study.service import StudyMismatchError

    if objective not in OBJECTIVES:
        raise typer.BadParameter(f"choose one of {OBJECTIVES}.", param_hint="--objective")
    if synthesis_steps is not None and not synthesise:
        raise typer.BadParameter("needs --synthesise.", param_hint="--synthesis-steps")
    from richpref.study.protocol import DEMONSTRATION, load_protocol

    try:
        served = DEMONSTRATION if protocol_file is None else load_protocol(protocol_file)
    except ValueError as error:
        _fail(f"--protocol: {error}")
    stages = _Stages()
    if served.demonstration:
        console.print(
            "[yellow]warning:[/yellow] serving the demonstration protocol, which names no "
            "investigator: not for real participants (--protocol FILE; `richpref study "
            "protocol --template` writes one to fill in).",
            soft_wrap=True,
        )
    stages(f"opening the database {db}")
    engine, sessions = _open(db)
    feature_domain = _feature_domain_dir(domain_file)
    if feature_domain is not None:
        if synthesise:
            _fail(
                "--synthesise runs on the driving domain only; serve this domain's pool "
                "queries (--pool-queries)."
            )
        domain_config = None
        domain = _load_feature_domain(feature_domain, stages)
    else:
        if min_distance:
            _fail(
                "--min-distance applies to a domain artifact (--domain DIR); the driving "
                "study's criterion is --min-separation and --min-travel."
            )
        domain_config = _domain_config(scale, domain_file)
        domain = _load_domain(domain_config, artifacts, stages)
    try:
        synthesis = None
        if synthesise:
            from richpref.driving.synthesis import SynthesisConfig

            steps = {} if synthesis_steps is None else {"steps": synthesis_steps}
            synthesis = SynthesisConfig(**steps)
        config = StudyConfig(
            queries_per_block=queries,
            validation_items=validation,
            acquisition=objective,
            min_separation=min_separation,
            min_travel=min_travel,
            min_distance=min_distance,
            seed=seed,
            beta_factors=DEFAULT_FACTORS if learn_beta else None,
            synthesis=synthesis,
        )
        completion = Completion(completion_code, completion_url)
    except ValueError as error:
        _fail(error)
    settings = {
        "db": db,
        "artifacts": str(artifacts),
        "domain_config": None if domain_config is None else artifact.config_to_dict(domain_config),
        "feature_domain": None if feature_domain is None else str(feature_domain),
        "study_config": config.to_json(),
        "completion": completion.to_dict(),
        "allowed_hosts": sorted({*LOOPBACK, host, *allowed_host}),
        "cached_learners": cached_learners,
        "protocol": served.to_json(),
    }
    try:
        study = _make_study(domain, sessions, settings, stages)
    except (StudyMismatchError, ValueError) as error:
        _fail(error)
    criterion = (
        _distance_criterion(study.content)
        if feature_domain is not None
        else f"perceptibility criterion (min_separation={config.min_separation}, "
        f"min_travel={config.min_travel})"
    )
    stages(f"{len(study.queries)} of {domain.delta_phi.shape[0]} pool queries pass the {criterion}")
    password = study.make_admin_password()
    if password is not None:
        _hand_over_password(password, password_file or _password_path(db))
    if simulate:
        _simulate(study, simulate, seed)
    if not run_server:
        return
    import uvicorn

    if host not in LOOPBACK:
        console.print(f"[yellow]warning:[/yellow] serving on {host}, beyond this machine.")
    stages(f"serving the study at http://{host}:{port}/  (admin: http://{host}:{port}/admin)")
    if workers == 1:
        from richpref.study.web import create_app

        app = create_app(study, allowed_hosts=settings["allowed_hosts"])
        uvicorn.run(app, host=host, port=port, log_level="info")
    else:
        del study  # each worker builds its own; this process only checked the settings
        os.environ[SERVER_ENV] = json.dumps(settings)
        uvicorn.run(
            "richpref.study.commands:worker_app",
            factory=True,
            host=host,
            port=port,
            workers=workers,
            log_level="info",
        )
    engine.dispose()


def _password_path(db: str) -> Path:
    """Where a new admin password goes by default: beside a SQLite file, else here."""
    from richpref.study.db import database_url

    url = database_url(db)
    if url.startswith("sqlite:///") and url != "sqlite:///:memory:":
        return Path(url.removeprefix("sqlite:///") + ".admin-password")
    return Path("richpref-admin-password")


def _hand_over_password(password: str, path: Path) -> None:
    """Shows a new admin password on a terminal only; elsewhere writes it to ``path`` (0600).

    Output that is not a terminal ends up in nohup, journald or CI logs, which others read.
    """
    change = "change it with `richpref study admin`"
    if console.is_terminal:
        console.print(f"admin password (shown once; {change}): {password}", highlight=False)
        return
    try:
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.fchmod(descriptor, 0o600)  # an existing file keeps its mode otherwise
        with os.fdopen(descriptor, "w") as file:
            file.write(password + "\n")
    except OSError as error:
        _fail(
            f"cannot write the new admin password to {path} ({error.strerror}); choose "
            "another file with --admin-password-file, or set one with `richpref study admin`."
        )
    console.print(
        f"admin password written to {path} (readable by its owner only; {change})",
        soft_wrap=True,  # one line in a log file too
        highlight=False,
    )


def _make_study(domain, sessions, settings: dict, stages: _Stages):
    from richpref.study.config import Completion, StudyConfig
    from richpref.study.protocol import Protocol
    from richpref.study.service import Study

    return Study(
        domain,
        sessions,
        StudyConfig.from_json(settings["study_config"]),
        completion=Completion(**settings["completion"]),
        progress=stages,
        cached_learners=settings.get("cached_learners", DEFAULT_CACHED_LEARNERS),
        protocol=Protocol.from_json(settings["protocol"]) if settings.get("protocol") else None,
    )


def worker_app():
    """The app of one ``serve --workers N`` process, from the settings its parent handed over."""
    from richpref.driving import artifact
    from richpref.study.db import open_database
    from richpref.study.web import create_app

    settings = json.loads(os.environ[SERVER_ENV])
    stages = _Stages(prefix=f"worker {os.getpid()}: ")
    _, sessions = open_database(settings["db"])
    if settings.get("feature_domain"):
        domain = _load_feature_domain(Path(settings["feature_domain"]), stages)
    else:
        config = artifact.config_from_dict(settings["domain_config"])
        domain = _load_domain(config, Path(settings["artifacts"]), stages)
    study = _make_study(domain, sessions, settings, stages)
    stages("ready")
    return create_app(study, allowed_hosts=settings["allowed_hosts"])


def _simulate(study, count: int, seed: int) -> None:
    from rich.progress import Progress

    from richpref.study.simulate import participant_for, run_participant

    start = len(study.participants())
    with Progress(console=console) as progress:
        task = progress.add_task("simulated participants", total=count)
        for k in range(count):
            run_participant(study, participant_for(study.domain, start + k, seed))
            progress.advance(task)


@study_app.command()
def admin(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    password: str = typer.Option(
        ..., "--password", prompt=True, hide_input=True, confirmation_prompt=True
    ),
) -> None:
    """Sets the admin password (stored as a salted scrypt hash)."""
    from richpref.study.service import set_admin_password

    _, sessions = _open(db)
    try:
        set_admin_password(sessions, password)
    except ValueError as error:
        _fail(error)
    console.print("admin password set.")


@study_app.command()
def protocol(
    path: Path | None = typer.Argument(None, help="A protocol file to check."),
    template: bool = typer.Option(
        False, "--template", help="Print the template (every field, and what it is for)."
    ),
) -> None:
    """Writes the protocol template, or checks a protocol file and shows what it says.

    ``richpref study protocol --template > protocol.toml``, fill it in, then
    ``richpref study protocol protocol.toml`` before ``serve --protocol protocol.toml``.
    """
    from richpref.study.protocol import load_protocol, template_text

    if template:
        sys.stdout.write(template_text())
        return
    if path is None:
        raise typer.BadParameter("give a protocol file to check, or --template.")
    try:
        checked = load_protocol(path)
    except ValueError as error:
        _fail(error)
    console.print(
        f"{path}: version {checked.version!r}, {len(checked.investigators)} investigator(s), "
        f"withdrawal {checked.on_withdrawal}s the answers, digest {checked.digest()[:16]}",
        highlight=False,
    )
    if checked.demonstration:
        console.print(
            "[yellow]warning:[/yellow] it is marked as a demonstration (`demonstration = "
            "true`): remove that line once every field is your study's."
        )


@study_app.command()
def export(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    out: Path = typer.Option(Path("study-export"), "--out", help="Output folder."),
    fmt: str = typer.Option("csv", "--format", help="csv or parquet."),
) -> None:
    """Exports every table of answers (no tokens) as CSV or Parquet files, with a codebook.

    The codebook (``codebook.csv`` and ``codebook.md``) says what each column means, its
    type, unit and values. Timestamps are UTC (ISO 8601 in CSV). CSV cells that a
    spreadsheet would run as formulas get a leading ``'``; Parquet is exact.
    """
    from richpref.study import codebook
    from richpref.study._exports import csv_text, export_codebook
    from richpref.study.service import export_tables

    if fmt not in ("csv", "parquet"):
        raise typer.BadParameter("choose csv or parquet.", param_hint="--format")
    _check_out_folder(out)
    _, sessions = _open(db)
    tables = export_tables(sessions)
    columns = export_codebook(sessions)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, table in tables.items():
            path = out / f"{name}.{fmt}"
            if fmt == "csv":
                path.write_text(csv_text(table))
            else:
                table.to_parquet(path, index=False)
            console.print(f"{path}: {len(table)} rows")
        codebook.to_frame(columns).to_csv(out / "codebook.csv", index=False)
        (out / "codebook.md").write_text(codebook.to_markdown(columns))
        console.print(f"{out / 'codebook.csv'} and codebook.md: {len(columns)} columns described")
    except OSError as error:
        _fail(f"cannot write to {out}: {error}")


@study_app.command()
def analyze(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    out: Path = typer.Option(Path("study-analysis"), "--out", help="Output folder."),
    artifacts: Path = typer.Option(Path("artifacts"), "--artifacts", help="Artifact folder."),
    include_simulated: bool = typer.Option(
        False,
        "--include-simulated",
        help="Also analyse simulated participants (excluded by default, never pooled silently).",
    ),
    include_status: list[str] = typer.Option(
        [],
        "--include-status",
        help="Also analyse participants marked pilot or test (repeatable; real participants "
        "only by default).",
    ),
) -> None:
    """The paper's analysis: Likert ANOVAs, validation choices, post-study means, beta MLE.

    Finished real participants only; simulated ones only with --include-simulated, the lab's
    pilot runs and tests only with --include-status. The report opens with how many were
    analysed and excluded.
    """
    from richpref.errors import ArtifactError
    from richpref.study import analysis, report
    from richpref.study.config import StudyConfig
    from richpref.study.models import Setting
    from richpref.study.service import StudyMismatchError, export_tables, stored_domain

    _check_out_folder(out)
    _, sessions = _open(db)
    try:
        with console.status("loading (or building) the study's domain artifact…"):
            domain = stored_domain(sessions, artifacts)
    except (StudyMismatchError, ArtifactError, ImportError) as error:
        _fail(error)
    with sessions() as session:
        config = StudyConfig.from_json(session.get(Setting, "study_config").value)
    try:
        result = analysis.analyze_tables(
            export_tables(sessions),
            domain,
            config,
            include_simulated=include_simulated,
            include_statuses=("real", *include_status),
        )
    except ValueError as error:
        _fail(error)
    try:
        written = report.write(result, out)
    except OSError as error:
        _fail(f"cannot write to {out}: {error}")
    for path in written:
        console.print(str(path))
    console.print(report.to_markdown(result))
