from typer.testing import CliRunner

from richpref import __version__
from richpref.cli import app

runner = CliRunner()


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_demo_prints_measures_for_each_condition():
    result = runner.invoke(app, ["demo", "--queries", "4", "--runs", "3", "--every", "2"])
    assert result.exit_code == 0, result.output
    for name in ("oracle comparison", "oracle rich", "noisy comparison", "noisy rich"):
        assert name in result.output
    assert "P(θ_GT)" in result.output


def test_demo_rejects_bad_option():
    result = runner.invoke(app, ["demo", "--queries", "0"])
    assert result.exit_code != 0
    assert "queries" in result.output.lower()
