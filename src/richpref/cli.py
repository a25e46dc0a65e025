"""The ``richpref`` command: thin wrappers over the library."""

from __future__ import annotations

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


if __name__ == "__main__":  # pragma: no cover
    app()
