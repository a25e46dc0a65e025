"""What every ``richpref`` command shares: the app, the console, one-line failures."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer
from rich.console import Console

from richpref import __version__

app = typer.Typer(
    help="Learn what a person wants a robot to do from rich queries (HRI 2018).",
    no_args_is_help=True,
    add_completion=False,
)
console = Console(soft_wrap=True)
"""Standard output; long lines are not wrapped (a log file or a pipe keeps them whole)."""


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
    log_level: str | None = typer.Option(
        None,
        "--log-level",
        help="DEBUG, INFO, WARNING or ERROR (default: INFO when the output is not a terminal "
        "or goes to --log-file, else WARNING).",
    ),
    log_file: Path | None = typer.Option(
        None, "--log-file", help="Append the log (stages, progress lines) to this file."
    ),
) -> None:
    """Learn what a person wants a robot to do from rich queries (HRI 2018)."""
    from richpref.cli._progress import configure_logging

    # Your own sources (`--domain module:factory`, and the artifacts they built) import from
    # the current folder; spawned workers inherit the path. Last on the path, so that a file
    # there never shadows an installed package the command imports.
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())

    if log_file is not None:
        _check_out(log_file, "--log-file")
    try:
        configure_logging(log_level, log_file, console.is_terminal)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--log-level") from None


def progress(*columns):
    """Rich progress bars in a terminal; elsewhere (a file, a pipe) progress as log lines.

    Either way the same calls: ``with progress(...) as p: task = p.add_task(...);
    p.update(task, completed=..., total=...)`` (:class:`~richpref.cli._progress.LogProgress`).
    """
    from rich.progress import Progress

    from richpref.cli._progress import LogProgress

    if console.is_terminal:
        return Progress(*columns, console=console)
    return LogProgress()


def _check_out(path: Path, option: str = "--out", *, folder: bool = False) -> None:
    """Fails on one line when ``path`` (a file, or a folder to make) cannot be written."""
    from richpref.paths import OutputPathError, check_file_folder, check_output_folder

    try:
        (check_output_folder if folder else check_file_folder)(path)
    except OutputPathError as error:
        _fail(f"{option}: {error}")


def _check_choice(value: str, choices, name: str) -> str:
    if value not in choices:
        raise typer.BadParameter(f"choose one of {', '.join(choices)}.", param_hint=name)
    return value


def add_missing_extra_command(app: typer.Typer, name: str, extra: str, what: str) -> None:
    """Registers ``name`` on ``app`` as a command that says which extra ``what`` needs.

    Stands in for a command group whose extra is not installed, so that ``richpref --help``
    still lists it and ``richpref study serve ...`` says on one line what to install.
    """
    from richpref.errors import MissingExtraError
    from richpref.extras import require

    @app.command(
        name,
        help=f"(needs the {extra} extra: pip install 'richpref[{extra}]')",
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
        add_help_option=False,
    )
    def _needs_extra(context: typer.Context) -> None:
        try:
            require(extra, what)
        except MissingExtraError as error:
            _fail(error)
