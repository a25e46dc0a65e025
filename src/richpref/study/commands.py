"""``richpref study serve|admin|analyze|export``: the study's command line (thin wrappers)."""

from __future__ import annotations

import secrets
from pathlib import Path

import typer
from rich.console import Console

study_app = typer.Typer(
    help="The user study web app: serve it, set the admin password, export and analyze.",
    no_args_is_help=True,
)
console = Console()

DB_HELP = "Database: a SQLite file path, or a SQLAlchemy URL such as postgresql://user@host/db."


def _fail(error: object) -> None:
    console.print(f"[red]error:[/red] {error}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=1)


def _open(db: str):
    from richpref.study.db import DatabaseError, open_database

    try:
        return open_database(db)
    except DatabaseError as error:
        _fail(error)
    except Exception as error:  # a server that is down, a wrong password: say so plainly
        _fail(f"cannot open the database {db!r}: {type(error).__name__}: {error}")


def _domain(scale: str, domain_file: Path | None, artifacts: Path):
    from richpref.driving.artifact import ArtifactError, read_config
    from richpref.experiments.presets import SCALES
    from richpref.experiments.simulate import load_domain

    if scale not in SCALES:
        raise typer.BadParameter(f"choose one of {SCALES}.", param_hint="--scale")
    config = None
    if domain_file is not None:
        try:
            config = read_config(domain_file)
        except ArtifactError as error:
            raise typer.BadParameter(str(error), param_hint="--domain") from None
    with console.status("loading (or building) the driving artifact…"):
        domain, _ = load_domain(scale, artifacts, config=config)
    return domain


@study_app.command()
def serve(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (loopback only)."),
    port: int = typer.Option(8000, "--port", min=0, max=65535),
    scale: str = typer.Option("paper", "--scale", help="Driving domain: paper or quick."),
    domain_file: Path | None = typer.Option(None, "--domain", help="JSON DomainConfig file."),
    artifacts: Path = typer.Option(Path("artifacts"), "--artifacts", help="Artifact folder."),
    queries: int = typer.Option(20, "--queries-per-block", min=1),
    validation: int = typer.Option(10, "--validation-items", min=1),
    seed: int = typer.Option(0, "--seed"),
    simulate: int = typer.Option(
        0, "--simulate", min=0, help="First fill the study with N simulated participants."
    ),
    run_server: bool = typer.Option(True, "--serve/--no-serve", help="Serve after --simulate."),
) -> None:
    """Starts the study server (creating and migrating the database if needed)."""
    from richpref.study.config import StudyConfig
    from richpref.study.service import Study, StudyMismatchError

    engine, sessions = _open(db)
    domain = _domain(scale, domain_file, artifacts)
    try:
        config = StudyConfig(queries_per_block=queries, validation_items=validation, seed=seed)
        with console.status("building the selection tables…"):
            study = Study(domain, sessions, config)
    except (StudyMismatchError, ValueError) as error:
        _fail(error)
    if not study.has_admin_password():
        password = secrets.token_urlsafe(12)
        study.set_admin_password(password)
        console.print(
            f"admin password (shown once; change it with `richpref study admin`): {password}"
        )
    if simulate:
        _simulate(study, simulate, seed)
    if not run_server:
        return
    import uvicorn

    from richpref.study.web import create_app

    if host not in ("127.0.0.1", "localhost", "::1"):
        console.print(f"[yellow]warning:[/yellow] serving on {host}, beyond this machine.")
    console.print(f"study at http://{host}:{port}/  (admin: http://{host}:{port}/admin)")
    uvicorn.run(create_app(study), host=host, port=port, log_level="info")
    engine.dispose()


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
def export(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    out: Path = typer.Option(Path("study-export"), "--out", help="Output folder."),
    fmt: str = typer.Option("csv", "--format", help="csv or parquet."),
) -> None:
    """Exports every table of answers (no tokens) as CSV or Parquet files."""
    from richpref.study.service import export_tables

    if fmt not in ("csv", "parquet"):
        raise typer.BadParameter("choose csv or parquet.", param_hint="--format")
    _, sessions = _open(db)
    out.mkdir(parents=True, exist_ok=True)
    for name, table in export_tables(sessions).items():
        path = out / f"{name}.{fmt}"
        table.to_csv(path, index=False) if fmt == "csv" else table.to_parquet(path, index=False)
        console.print(f"{path}: {len(table)} rows")


@study_app.command()
def analyze(
    db: str = typer.Option("study.db", "--db", help=DB_HELP),
    out: Path = typer.Option(Path("study-analysis"), "--out", help="Output folder."),
    artifacts: Path = typer.Option(Path("artifacts"), "--artifacts", help="Artifact folder."),
) -> None:
    """The paper's analysis: Likert ANOVAs, validation choices, post-study means, beta MLE."""
    from richpref.driving import artifact
    from richpref.study import analysis
    from richpref.study.config import StudyConfig
    from richpref.study.models import Setting
    from richpref.study.service import StudyMismatchError, export_tables, stored_domain_config

    _, sessions = _open(db)
    try:
        domain_config = stored_domain_config(sessions)
    except StudyMismatchError as error:
        _fail(error)
    with sessions() as session:
        config = StudyConfig.from_json(session.get(Setting, "study_config").value)
    with console.status("loading the driving artifact…"):
        domain, _, _ = artifact.load_or_build(domain_config, artifacts)
    result = analysis.analyze_tables(export_tables(sessions), domain, config)
    for path in analysis.write(result, out):
        console.print(str(path))
    console.print(analysis.to_markdown(result))
