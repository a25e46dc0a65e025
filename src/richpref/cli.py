"""The ``richpref`` command: thin wrappers over the library."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from richpref import __version__

app = typer.Typer(
    help="Learn what a person wants a robot to do from rich queries (HRI 2018).",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()

MEASURE_TITLES = {
    "p_truth": "P(θ_GT)",
    "close_mass": "mass θ·θ_GT>0.9",
    "map_alignment": "θ_GT·θ̂",
    "regret": "regret",
}


def _fail(error: object) -> None:
    """Prints an error on one unwrapped line and exits with status 1."""
    from rich.markup import escape

    console.print(f"[red]error:[/red] {escape(str(error))}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=1)


def _version(value: bool) -> None:
    if value:
        console.print(f"richpref {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Learn what a person wants a robot to do from rich queries (HRI 2018)."""


@app.command()
def demo(
    queries: int = typer.Option(20, min=1, max=500, help="Answers per run."),
    runs: int = typer.Option(20, min=1, max=10_000, help="Runs per condition."),
    seed: int = typer.Option(0, help="Seed of the toy domain and the simulated users."),
    every: int = typer.Option(5, min=1, help="Print the measures every this many queries."),
) -> None:
    """Oracle and noisy simulated users teach a random toy domain; prints the four measures."""
    from richpref.experiments.demo import MEASURES, demo_conditions, run_demo

    conditions = demo_conditions()
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} conditions"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("demo", total=len(conditions))
        results = run_demo(
            num_queries=queries,
            num_runs=runs,
            seed=seed,
            on_condition=lambda c: progress.update(task, advance=1, description=c.name),
        )
    steps = sorted({*range(0, queries + 1, every), queries})
    for name, history in results.items():
        table = Table(title=f"{name} — mean over {runs} runs (toy domain, seed {seed})")
        table.add_column("queries", justify="right")
        for measure in MEASURES:
            table.add_column(MEASURE_TITLES[measure], justify="right")
        for step in steps:
            table.add_row(str(step), *(f"{history[m][step].mean():.3f}" for m in MEASURES))
        console.print(table)


from richpref.study.commands import study_app  # noqa: E402  (light: imports lazily)

app.add_typer(study_app, name="study")

pool_app = typer.Typer(help="Build and inspect the driving domain's query pool artifact.")
app.add_typer(pool_app, name="pool")


def _load_config(path: Path | None, option: str = "--config"):
    from richpref.driving.artifact import ArtifactError, read_config
    from richpref.driving.pool import DomainConfig

    if path is None:
        return DomainConfig()
    try:
        return read_config(path)
    except ArtifactError as error:
        _fail(f"{option} {error}")


def _check_out(path: Path, option: str = "--out", *, folder: bool = False) -> None:
    """Fails on one line when ``path`` (a file, or a folder to make) cannot be written."""
    from richpref.paths import OutputPathError, check_file_folder, check_output_folder

    try:
        (check_output_folder if folder else check_file_folder)(path)
    except OutputPathError as error:
        _fail(f"{option}: {error}")


@pool_app.command("build")
def pool_build(
    config: Path | None = typer.Option(
        None, "--config", help="JSON file of DomainConfig fields (defaults for the rest)."
    ),
    out: Path = typer.Option(Path("artifacts"), "--out", help="Directory of artifacts."),
) -> None:
    """Builds (or finds) the driving artifact: pool, hypotheses, truths, scales, regret tables."""
    from richpref.driving.artifact import artifact_dir, load_or_build

    domain_config = _load_config(config)
    _check_out(out, folder=True)
    target = artifact_dir(domain_config, out)
    if target.exists():
        console.print(f"up to date: {target}")
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        tasks: dict[str, int] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = progress.add_task(stage, total=total)
            progress.update(tasks[stage], completed=done, total=total)

        start = time.perf_counter()
        _, directory, _ = load_or_build(domain_config, out, report)
    console.print(f"built {directory} in {time.perf_counter() - start:.1f} s")
    _print_info(directory)


@pool_app.command("info")
def pool_info(
    path: Path = typer.Argument(..., help="An artifact directory (see `richpref pool build`)."),
) -> None:
    """Summarises an artifact: sizes, seed, feature scales and the versions it was built with."""
    _print_info(path)


def _installed_versions() -> dict[str, str]:
    import platform

    import jax

    return {
        "richpref": __version__,
        "numpy": np.__version__,
        "jax": jax.__version__,
        "python": platform.python_version(),
    }


def _print_info(path: Path) -> None:
    from rich.markup import escape

    from richpref.driving.artifact import ArtifactError, load, read_manifest
    from richpref.driving.world import FEATURE_NAMES

    try:
        domain = load(path)
        manifest = read_manifest(path)
    except ArtifactError as error:
        _fail(error)
    table = Table(title=f"driving artifact {path}")
    table.add_column("what")
    table.add_column("value", justify="right")
    norms = np.linalg.norm(domain.delta_phi, axis=1)
    rows = {
        "queries": domain.delta_phi.shape[0],
        "training environments": len(domain.train),
        "plausible rewards": domain.plausible.shape[0],
        "hypotheses": domain.hypotheses.shape[0],
        "ground truths": domain.truths.size,
        "test situations": len(domain.test),
        "median |delta_phi|": f"{np.median(norms):.3f}",
        "seed": domain.config.seed,
    }
    for name, value in rows.items():
        table.add_row(name, str(value))
    for name, scale in zip(FEATURE_NAMES, domain.scale, strict=True):
        table.add_row(escape(f"scale of {name}"), f"{scale:.4g}")
    installed = _installed_versions()
    for name, version in sorted(manifest.get("versions", {}).items()):
        now = installed.get(name)
        note = f" (installed: {now})" if now is not None and now != version else ""
        table.add_row(escape(f"built with {name}"), escape(f"{version}{note}"))
    console.print(table)


@app.command()
def render(
    artifact: Path = typer.Argument(..., help="An artifact directory (see `richpref pool build`)."),
    query: int = typer.Option(0, "--query", min=0, help="Index of the query to draw."),
    out: Path = typer.Option(Path("query.png"), "--out", help="Output .png or .gif."),
) -> None:
    """Draws a query (road, other car, trajectories A and B) as a PNG or an animated GIF."""
    from richpref.driving.artifact import ArtifactError, load
    from richpref.driving.render import render_gif, render_png

    if out.suffix.lower() not in (".png", ".gif"):
        raise typer.BadParameter("the output must end in .png or .gif.", param_hint="--out")
    _check_out(out)
    try:
        domain = load(artifact)
    except ArtifactError as error:
        _fail(error)
    if query >= domain.delta_phi.shape[0]:
        raise typer.BadParameter(
            f"the pool has {domain.delta_phi.shape[0]} queries (0 to "
            f"{domain.delta_phi.shape[0] - 1}).",
            param_hint="--query",
        )
    try:
        (render_gif if out.suffix.lower() == ".gif" else render_png)(domain, query, out)
    except OSError as error:
        _fail(f"cannot write {out}: {error.strerror or error}")
    console.print(f"wrote {out}")


def _progress_columns():
    from rich.progress import MofNCompleteColumn, TimeRemainingColumn

    return (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


def _simulate_one(
    preset: str,
    scale: str,
    out: Path,
    executor: str,
    workers,
    scheduler,
    runs_per_task,
    domain,
    artifacts=None,
):
    from richpref.experiments.simulate import simulate

    with Progress(*_progress_columns(), console=console) as progress:
        domain_tasks: dict[str, int] = {}

        def domain_report(stage: str, done: int, total: int) -> None:
            if stage not in domain_tasks:
                domain_tasks[stage] = progress.add_task(f"artifact: {stage}", total=total, rate="")
            progress.update(domain_tasks[stage], completed=done, total=total)

        task = progress.add_task(f"{preset} ({scale})", total=None, rate="")

        def report(done: int, total: int, rate: float) -> None:
            progress.update(task, completed=done, total=total, rate=f"{rate:.1f} runs/s")

        try:
            results, summary = simulate(
                preset,
                scale,
                out,
                executor=executor,
                workers=workers,
                scheduler=scheduler,
                runs_per_task=runs_per_task,
                domain=domain,
                artifacts=artifacts,
                progress=report,
                domain_progress=domain_report,
            )
        except (ValueError, RuntimeError) as error:
            progress.stop()
            _fail(error)
    console.print(
        f"{preset}: {summary.computed} tasks computed, {summary.skipped} already done, "
        f"{summary.seconds:.1f} s; {len(results)} rows under {out}"
    )
    return results


def _check_choice(value: str, choices, name: str) -> str:
    if value not in choices:
        raise typer.BadParameter(f"choose one of {', '.join(choices)}.", param_hint=name)
    return value


@app.command()
def simulate(
    preset: str = typer.Argument(
        ...,
        help="oracle, noisy, noisy_fig4, noisy_fig4_caption, beta_sweep, skip, beta_online, "
        "off_grid, or the authors' reading: authors_oracle, authors_noisy, authors_beta_sweep, "
        "authors_skip.",
    ),
    scale: str = typer.Option("quick", "--scale", help="quick or paper."),
    executor: str = typer.Option("process", "--executor", help="inline, process or dask."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Default: all cores."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786 (implies dask)."
    ),
    out: Path = typer.Option(Path("runs"), "--out", help="Output directory."),
    runs_per_task: int = typer.Option(100, "--runs-per-task", min=1),
    domain: Path | None = typer.Option(
        None, "--domain", help="JSON DomainConfig to use instead of the scale's driving domain."
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
) -> None:
    """Runs (or resumes) one preset's simulations; results go to OUT/results."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(preset, sorted(PRESETS), "PRESET")
    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    config = _load_config(domain, "--domain") if domain else None
    _check_out(out, folder=True)
    _simulate_one(
        preset, scale, out, executor, workers, scheduler, runs_per_task, config, artifacts
    )


@app.command()
def analyze(
    out: Path = typer.Argument(Path("runs"), help="A directory written by `richpref simulate`."),
) -> None:
    """Statistics, figures, claims and report.md from stored results."""
    from richpref.experiments.report import analyze as run_analysis

    try:
        analysis = run_analysis(out)
    except ValueError as error:
        _fail(error)
    console.print(
        f"wrote {analysis.report}, {analysis.stats_csv}, {analysis.claims_csv} and "
        f"{len(analysis.figures)} figures"
    )
    import pandas as pd

    claims = pd.read_csv(analysis.claims_csv)
    table = Table(title="claims of the paper")
    table.add_column("claim")
    table.add_column("reproduces")
    for row in claims.itertuples():
        table.add_row(row.claim, row.reproduces)
    console.print(table)


@app.command()
def reproduce(
    scale: str = typer.Option("quick", "--scale", help="quick (minutes) or paper."),
    executor: str = typer.Option("process", "--executor", help="inline, process or dask."),
    workers: int | None = typer.Option(None, "--workers", min=1),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address."),
    out: Path = typer.Option(Path("runs"), "--out", help="Output directory."),
    domain: Path | None = typer.Option(
        None, "--domain", help="JSON DomainConfig to use instead of the scale's driving domain."
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
) -> None:
    """Builds or loads the artifact, runs every preset, then writes stats, figures and report."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    start = time.perf_counter()
    config = _load_config(domain, "--domain") if domain else None
    _check_out(out, folder=True)
    for preset in PRESETS:
        _simulate_one(preset, scale, out, executor, workers, scheduler, 100, config, artifacts)
    analyze(out)
    console.print(f"reproduce ({scale}) finished in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":  # pragma: no cover
    app()
