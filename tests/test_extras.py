"""The layered install: the core runs on NumPy and SciPy alone; each layer names its extra.

A subprocess sees only the standard library, NumPy, SciPy and richpref's source (no
site-packages): that is what ``pip install richpref`` leaves, so the README's minimal example
must run there, and each other layer must refuse on one line that names its extra.
"""

from __future__ import annotations

import re
import subprocess
import sys
import sysconfig
import textwrap
import tomllib
from pathlib import Path

import pytest

from richpref import extras
from richpref.errors import MissingExtraError, RichprefError

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _name(requirement: str) -> tuple[str, set[str]]:
    """``"dask[distributed]>=2024.1"`` -> ``("dask", {"distributed"})``."""
    match = re.fullmatch(r"([A-Za-z0-9_.-]+)(?:\[([^\]]*)\])?.*", requirement)
    assert match, requirement
    return match.group(1).lower(), {e.strip() for e in (match.group(2) or "").split(",") if e}


def _distributions(extra: str) -> set[str]:
    """Every distribution pyproject's ``extra`` installs, following ``richpref[...]``."""
    found = set()
    for requirement in PYPROJECT["project"]["optional-dependencies"][extra]:
        name, inner = _name(requirement)
        if name == "richpref":
            for included in inner:
                found |= _distributions(included)
        else:
            found.add(name)
            found |= inner  # dask[distributed] installs distributed
    return found


def test_the_core_depends_on_numpy_and_scipy_alone():
    assert {_name(r)[0] for r in PYPROJECT["project"]["dependencies"]} == {"numpy", "scipy"}


@pytest.mark.parametrize("extra", sorted(extras.EXTRAS))
def test_each_extra_installs_what_its_layer_checks(extra):
    wanted = {dist.lower() for _, dist in extras.packages(extra)}
    assert wanted <= _distributions(extra)


def test_all_and_dev_install_every_extra():
    everything = set().union(*(_distributions(e) for e in extras.EXTRAS))
    assert everything <= _distributions("all") <= _distributions("dev")


def test_a_missing_extra_is_one_line_naming_it(monkeypatch):
    monkeypatch.setitem(extras.EXTRAS, "driving", (("no_such_module_xyz", "no-such-dist"),))
    with pytest.raises(MissingExtraError) as caught:
        extras.require("experiments", "richpref.experiments")
    message = str(caught.value)
    assert "\n" not in message and "no-such-dist" in message
    assert "pip install 'richpref[experiments]'" in message
    assert isinstance(caught.value, ImportError) and isinstance(caught.value, RichprefError)


def _minimal_example() -> str:
    """The README's minimal example, verbatim."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## A minimal example", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.fixture(scope="module")
def core_only(tmp_path_factory) -> Path:
    """A folder that holds NumPy and SciPy (links to the installed ones) and nothing else."""
    folder = tmp_path_factory.mktemp("core-site")
    site = Path(sysconfig.get_paths()["purelib"])
    for entry in site.iterdir():
        if re.match(r"(numpy|scipy)([.-]|$)", entry.name):
            (folder / entry.name).symlink_to(entry)
    return folder


def _run_core(folder: Path, code: str) -> subprocess.CompletedProcess:
    """Runs ``code`` with no site-packages but ``folder`` and richpref's source."""
    setup = f"import sys; sys.path[:0] = [{str(folder)!r}, {str(ROOT / 'src')!r}]\n"
    return subprocess.run(
        [sys.executable, "-S", "-c", setup + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=folder,
    )


@pytest.mark.slow
def test_the_readme_example_runs_on_the_core_alone(core_only):
    done = _run_core(core_only, _minimal_example() + "\nprint('ran', sorted(measures))\n")
    assert done.returncode == 0, done.stderr
    assert "ran" in done.stdout
    imported = _run_core(
        core_only,
        """
        import richpref.domains, richpref.learning, richpref.toy
        blocked = [m for m in ("jax", "pandas", "matplotlib", "typer") if m in sys.modules]
        print(blocked)
        """,
    )
    assert imported.returncode == 0, imported.stderr
    assert imported.stdout.strip() == "[]"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("module", "extra"),
    [
        ("richpref.driving", "driving"),
        ("richpref.experiments", "experiments"),
        ("richpref.study.blocks", "study"),
        ("richpref.domains.reward", "gymnasium"),
    ],
)
def test_each_layer_names_its_extra_without_it(core_only, module, extra):
    done = _run_core(core_only, f"import {module}")
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("richpref.errors.MissingExtraError:"), done.stderr
    assert f"pip install 'richpref[{extra}]'" in last


@pytest.mark.slow
def test_the_command_says_which_extra_it_needs(core_only):
    done = _run_core(core_only, "from richpref.cli import app; app()")
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr  # one line, no traceback
    assert lines[0].startswith("error: the richpref command needs")
    assert "pip install 'richpref[experiments]'" in lines[0]


def test_a_command_group_without_its_extra_says_so(monkeypatch):
    import typer
    from typer.testing import CliRunner

    from richpref.cli._common import add_missing_extra_command

    monkeypatch.setitem(extras.EXTRAS, "study", (("no_such_module_xyz", "no-such-dist"),))
    app = typer.Typer()

    @app.command()
    def other() -> None:  # a second command, so that "study" is a subcommand
        """Another command."""

    add_missing_extra_command(app, "study", "study", "richpref study")
    result = CliRunner().invoke(app, ["study", "serve", "--db", "x.db"])
    assert result.exit_code == 1
    assert "richpref study needs no-such-dist" in result.output
    assert "pip install 'richpref[study]'" in result.output
