"""``python -m richpref.cli``: the ``richpref`` command (as the study's worker processes run it)."""

from richpref.cli import app

if __name__ == "__main__":  # importing the module (a walk over the package) runs nothing
    app()
