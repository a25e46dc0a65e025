"""``richpref demo``, ``simulate``, ``analyze`` and ``reproduce``: the experiments."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from richpref.cli._common import _check_choice, _check_out, _fail, app, console
from richpref.cli._common import progress as make_progress
from richpref.cli._interrupt import stoppable
from richpref.cli._progress import LOGGER
from richpref.cli.pool import _load_config

MEASURE_TITLES = {
    "p_truth": "P(θ_GT)",
    "close_mass": "mass θ·θ_GT>0.9",
    "map_alignment": "θ_GT·θ̂",
    "regret": "regret",
}


@app.command()
def demo(
    queries: int = typer.Option(20, min=1, max=500, help="Answers per run."),
    runs: int = typer.Option(20, min=1, max=10_000, help="Runs per condition."),
    seed: int = typer.Option(0, help="Seed of the toy domain and the simulated users."),
    every: int = typer.Option(5, min=1, help="Print the measures every this many queries."),
    domain: Path | None = typer.Option(
        None,
        "--domain",
        help="A built artifact of any domain to teach instead of the toy domain (see "
        "`richpref pool build --domain`).",
    ),
) -> None:
    """Oracle and noisy simulated users teach a domain (a random toy one by default)."""
    from richpref.experiments.demo import MEASURES, demo_conditions, run_demo

    built = None
    if domain is not None:
        from richpref.experiments.runner import load_artifact

        try:
            built = load_artifact(domain)
        except (ValueError, ImportError) as error:
            _fail(f"--domain {domain}: {error}")
        if queries > built.delta_phi.shape[0]:
            raise typer.BadParameter(
                f"the pool has {built.delta_phi.shape[0]} queries.", param_hint="--queries"
            )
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
            domain=built,
            on_condition=lambda c: progress.update(task, advance=1, description=c.name),
        )
    steps = sorted({*range(0, queries + 1, every), queries})
    where = "toy domain" if built is None else str(domain)
    for name, history in results.items():
        table = Table(title=f"{name} — mean over {runs} runs ({where}, seed {seed})")
        table.add_column("queries", justify="right")
        for measure in MEASURES:
            table.add_column(MEASURE_TITLES[measure], justify="right")
        for step in steps:
            table.add_row(str(step), *(f"{history[m][step].mean():.3f}" for m in MEASURES))
        console.print(table)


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


TRUTHS = typer.Option(
    None, "--truths", min=1, help="Ground truths per preset (default: the scale's)."
)
SEEDS = typer.Option(None, "--seeds", min=1, help="Seeds per ground truth (default: the scale's).")
QUERIES = typer.Option(None, "--queries", min=1, help="Answers per run (default: the scale's).")
"""The sizes ``simulate`` and ``reproduce`` may replace (:func:`_sizes`)."""


def _sizes(truths: int | None, seeds: int | None, queries: int | None) -> dict | None:
    """``--truths``, ``--seeds``, ``--queries`` as the scale fields they replace (or None)."""
    given = {"num_truths": truths, "seeds_per_truth": seeds, "num_queries": queries}
    return {name: value for name, value in given.items() if value is not None} or None


def _domain_option(path: Path | None, option: str = "--domain"):
    """``--domain``: ``(a DomainConfig or None, an artifact directory or None)``.

    A directory is a built artifact of any domain (driving, or a Gymnasium environment's);
    a file is a JSON DomainConfig of the driving domain.
    """
    if path is None:
        return None, None
    if path.is_dir():
        from richpref.experiments.runner import load_artifact

        try:
            load_artifact(path)
        except (ValueError, ImportError) as error:
            _fail(f"{option} {path}: {error}")
        return None, path
    return _load_config(path, option), None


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
    artifact_path=None,
    sizes=None,
):
    from richpref.experiments.simulate import simulate

    with make_progress(*_progress_columns()) as bars:
        domain_tasks: dict[str, int] = {}

        def domain_report(stage: str, done: int, total: int) -> None:
            if stage not in domain_tasks:
                domain_tasks[stage] = bars.add_task(f"artifact: {stage}", total=total, rate="")
            bars.update(domain_tasks[stage], completed=done, total=total)

        task = bars.add_task(f"{preset} ({scale})", total=None, rate="")

        def report(done: int, total: int, rate: float) -> None:
            bars.update(task, completed=done, total=total, rate=f"{rate:.1f} runs/s")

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
                artifact_path=artifact_path,
                progress=report,
                domain_progress=domain_report,
                sizes_override=sizes,
            )
        except (ValueError, RuntimeError) as error:
            bars.stop()
            _fail(error)
    console.print(
        f"{preset}: {summary.computed} tasks computed, {summary.skipped} already done, "
        f"{summary.seconds:.1f} s; {len(results)} rows under {out}"
    )
    return results


@app.command()
def simulate(
    preset: str = typer.Argument(
        ...,
        help="oracle, noisy, noisy_fig4, noisy_fig4_caption, beta_sweep, skip, beta_online, "
        "off_grid, synthesis_oracle, synthesis_noisy, or the authors' reading: authors_oracle, "
        "authors_noisy, authors_beta_sweep, authors_skip.",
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
        None,
        "--domain",
        help="A JSON DomainConfig to use instead of the scale's driving domain, or a built "
        "artifact directory of any domain (see `richpref pool build --domain`).",
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
    truths: int | None = TRUTHS,
    seeds: int | None = SEEDS,
    queries: int | None = QUERIES,
) -> None:
    """Runs (or resumes) one preset's simulations; results go to OUT/results."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(preset, sorted(PRESETS), "PRESET")
    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    config, artifact_path = _domain_option(domain)
    _check_out(out, folder=True)
    with stoppable():
        _simulate_one(
            preset,
            scale,
            out,
            executor,
            workers,
            scheduler,
            runs_per_task,
            config,
            artifacts,
            artifact_path,
            _sizes(truths, seeds, queries),
        )


@app.command()
def analyze(
    out: Path = typer.Argument(Path("runs"), help="A directory written by `richpref simulate`."),
) -> None:
    """Statistics, figures, claims and report.md from stored results."""
    from richpref.experiments.report import analyze as run_analysis

    try:
        with stoppable():
            analysis = run_analysis(out)
    except ValueError as error:
        _fail(error)
    if analysis.claims_csv is None:
        console.print(
            f"wrote {analysis.report}, {analysis.stats_csv} and {len(analysis.figures)} "
            "figures; no claim of the paper is judged, as no run was on its driving domain"
        )
        return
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
        None,
        "--domain",
        help="A JSON DomainConfig to use instead of the scale's driving domain, or a built "
        "artifact directory of any domain (presets that need several domain draws, or the "
        "driving domain where it is another, are then left out, each with its reason; the "
        "report is then about that domain).",
    ),
    artifacts: Path | None = typer.Option(
        None, "--artifacts", help="Where driving artifacts live (default OUT/artifacts)."
    ),
    truths: int | None = TRUTHS,
    seeds: int | None = SEEDS,
    queries: int | None = QUERIES,
) -> None:
    """Builds or loads the artifact, runs every preset, then writes stats, figures and report."""
    from richpref.experiments.executors import EXECUTORS
    from richpref.experiments.presets import PRESETS, SCALES

    _check_choice(scale, SCALES, "--scale")
    executor = "dask" if scheduler else _check_choice(executor, EXECUTORS, "--executor")
    start = time.perf_counter()
    config, artifact_path = _domain_option(domain)
    _check_out(out, folder=True)
    from richpref.domains.artifact import artifact_kind

    kind = None if artifact_path is None else artifact_kind(artifact_path)
    left_out: dict[str, list[str]] = {}  # reason -> presets
    chosen = []
    for name, preset in PRESETS.items():
        if scale not in preset.reproduce:
            left_out.setdefault("", []).append(name)
            continue
        reason = None if kind is None else preset.not_on_artifact(scale, kind)
        if reason is None:
            chosen.append(name)
        else:
            left_out.setdefault(reason, []).append(name)
    with stoppable():
        for number, name in enumerate(chosen, start=1):
            LOGGER.info("reproduce (%s): preset %s, %d of %d", scale, name, number, len(chosen))
            _simulate_one(
                name,
                scale,
                out,
                executor,
                workers,
                scheduler,
                100,
                config,
                artifacts,
                artifact_path,
                _sizes(truths, seeds, queries),
            )
    for reason, names in left_out.items():
        if reason:
            console.print(f"not run on {artifact_path} ({reason}): " + ", ".join(names))
        else:
            console.print(
                f"not run at scale {scale} (run each with `richpref simulate NAME --scale "
                f"{scale}`): " + ", ".join(names)
            )
    LOGGER.info("reproduce (%s): analysing the results under %s", scale, out)
    analyze(out)
    console.print(f"reproduce ({scale}) finished in {time.perf_counter() - start:.1f} s")
