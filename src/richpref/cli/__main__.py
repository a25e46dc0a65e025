"""``python -m richpref.cli``: the ``richpref`` command (as the study's worker processes run it)."""

from richpref.cli import app

app()
