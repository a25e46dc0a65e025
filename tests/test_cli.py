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


def test_an_out_folder_under_a_file_is_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    for command in (["simulate", "oracle"], ["reproduce"]):
        result = runner.invoke(app, [*command, "--out", str(tmp_path / "file" / "runs")])
        assert result.exit_code == 1 and not isinstance(result.exception, Exception)
        (line,) = [line for line in result.output.splitlines() if line.startswith("error:")]
        assert "--out" in line and "is a file" in line
