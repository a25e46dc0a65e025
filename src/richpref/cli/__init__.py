"""The ``richpref`` command: thin wrappers over the library.

One module a group of commands: :mod:`~richpref.cli.experiments` (``demo``, ``simulate``,
``analyze``, ``reproduce``), :mod:`~richpref.cli.pool` (``pool build``, ``pool info``),
:mod:`~richpref.cli.queries` (``render``, ``synthesize``) and the study's
(:mod:`richpref.study.commands`); :mod:`~richpref.cli._common` holds the app they register on.

The command is installed with the core, but runs on the ``experiments`` extra, and its
``study`` group on the ``study`` extra. Without them it says so on one line and exits with
status 1, rather than with a traceback (:mod:`richpref.extras`).
"""

from richpref.errors import MissingExtraError
from richpref.extras import missing, require

try:
    require("experiments", "the richpref command")
except MissingExtraError as error:  # the core install: say what to install, on one line
    _missing = str(error)

    def app() -> None:
        """Exits with the one line that names the extra to install."""
        raise SystemExit(f"error: {_missing}")

    __all__ = ["app"]
else:
    from richpref.cli import experiments, pool, queries  # noqa: F401  (registers the commands)
    from richpref.cli._common import add_missing_extra_command, app
    from richpref.cli.queries import _synthesis_objectives

    if missing("study"):
        add_missing_extra_command(app, "study", "study", "richpref study")
    else:
        from richpref.study.commands import study_app  # light: it imports lazily

        app.add_typer(study_app, name="study")

    __all__ = ["_synthesis_objectives", "app"]

if __name__ == "__main__":  # pragma: no cover
    app()
