"""The ``richpref`` command: thin wrappers over the library.

One module a group of commands: :mod:`~richpref.cli.experiments` (``demo``, ``simulate``,
``analyze``, ``reproduce``), :mod:`~richpref.cli.pool` (``pool build``, ``pool info``),
:mod:`~richpref.cli.queries` (``render``, ``synthesize``) and the study's
(:mod:`richpref.study.commands`); :mod:`~richpref.cli._common` holds the app they register on.
"""

from richpref.cli import experiments, pool, queries  # noqa: F401  (registers the commands)
from richpref.cli._common import app
from richpref.cli.queries import _synthesis_objectives
from richpref.study.commands import study_app  # light: it imports lazily

app.add_typer(study_app, name="study")

__all__ = ["_synthesis_objectives", "app"]

if __name__ == "__main__":  # pragma: no cover
    app()
