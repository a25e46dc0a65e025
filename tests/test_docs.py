"""The documentation site builds in strict mode: a broken link or reference fails it.

Its tutorials are the example scripts, which ``tests/domains/test_domains.py`` runs; the
pages include them by section (``--8<--`` markers), so a page always shows what runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_site_builds_strictly(tmp_path):
    env = os.environ | {"NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    for page in ("index.html", "paper/index.html", "tutorials/own-simulator/index.html"):
        assert (tmp_path / page).exists(), page
    api = (tmp_path / "api" / "learning" / "index.html").read_text()
    assert "richpref.learning.belief.replay" in api and ":class:`" not in api


def test_every_page_is_in_the_navigation():
    import yaml

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text().replace("!!", "#"))

    def pages(entries):
        for entry in entries:
            value = next(iter(entry.values())) if isinstance(entry, dict) else entry
            yield from pages(value) if isinstance(value, list) else [value]

    listed = set(pages(config["nav"]))
    docs = ROOT / "docs"
    written = {
        p.relative_to(docs).as_posix()
        for p in docs.rglob("*.md")
        if not p.relative_to(docs).as_posix().startswith(("paper-scale/", "_ext/"))
    }
    assert written == listed
