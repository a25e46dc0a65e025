import json

import pytest
from PIL import Image
from tests.conftest import one_line_error
from typer.testing import CliRunner

from richpref import __version__
from richpref.cli import app
from richpref.driving import artifact
from richpref.driving.synthesis import SynthesizedQuery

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


@pytest.fixture(scope="module")
def small_artifact(small_domain, tmp_path_factory):
    return artifact.save(small_domain, tmp_path_factory.mktemp("cli-synth") / "small")


FAST = ["--steps", "5", "--restarts", "2"]


@pytest.fixture(scope="module")
def synthesised_file(small_artifact, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli-query") / "q.json"
    result = runner.invoke(app, ["synthesize", str(small_artifact), *FAST, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in " ".join(result.output.split())
    for word in ("objective", "best pool query", "synthesised", "seconds"):
        assert word in result.output
    return out


def test_synthesize_writes_a_query_no_worse_than_the_pool(synthesised_file, small_domain):
    query = SynthesizedQuery.load(synthesised_file)
    assert query.objective >= query.pool_objective
    assert query.controls.shape == (2, small_domain.config.world.horizon, 2)
    assert 0 <= query.pool_query < small_domain.delta_phi.shape[0]


def test_synthesize_with_answers_marks_them_asked(small_artifact, tmp_path):
    answers = tmp_path / "answers.json"
    answers.write_text(
        json.dumps(
            [
                {"query": 0, "choice": 0, "feature": 1},
                {"query": 3, "choice": 1, "feature": None},
                {"query": 5, "choice": 1},
            ]
        )
    )
    out = tmp_path / "q.json"
    args = ["synthesize", str(small_artifact), *FAST, "--answers", str(answers), "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    query = SynthesizedQuery.load(out)
    assert query.pool_query not in (0, 3, 5)
    assert query.objective >= query.pool_objective
    comparison = [*args[:-2], "--query-type", "comparison", "--out", str(out)]
    answers.write_text(json.dumps([{"query": 2, "choice": 0}]))
    result = runner.invoke(app, comparison)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("{oops", ("--answers", "is not JSON")),
        ('{"query": 1}', ("must hold a list",)),
        ('[{"choice": 0}]', ("answer 0", "query")),
        ('[{"query": 1, "choice": 0}, {"query": 100000, "choice": 1}]', ("answer 1", "100000")),
        ('[{"query": 1, "choice": 2}]', ("choice must be 0 (A) or 1 (B)",)),
        ('[{"query": 1, "choice": 0, "feature": 99}]', ("feature 99",)),
        ('[{"query": "x", "choice": 0}]', ("query must be a pool index",)),
    ],
)
def test_a_bad_answers_file_is_one_line(small_artifact, tmp_path, content, words):
    answers = tmp_path / "answers.json"
    answers.write_text(content)
    out = tmp_path / "q.json"
    args = ["synthesize", str(small_artifact), *FAST, "--answers", str(answers), "--out", str(out)]
    one_line_error(runner.invoke(app, args), "answers.json", *words)
    assert not out.exists()


def test_synthesize_rejects_bad_options(small_artifact, tmp_path):
    out = str(tmp_path / "q.json")
    for option, value in (("--query-type", "ranking"), ("--acquisition", "random")):
        result = runner.invoke(
            app, ["synthesize", str(small_artifact), option, value, "--out", out]
        )
        assert result.exit_code == 2 and option in result.output
    result = runner.invoke(app, ["synthesize", str(tmp_path / "nowhere"), "--out", out])
    assert result.exit_code == 1 and "not a richpref artifact" in " ".join(result.output.split())


@pytest.mark.parametrize("suffix", [".png", ".gif"])
def test_render_a_synthesised_query(small_artifact, synthesised_file, tmp_path, suffix):
    out = tmp_path / f"q{suffix}"
    args = ["render", str(small_artifact), "--synthesised", str(synthesised_file)]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    with Image.open(out) as image:
        assert image.format == suffix[1:].upper()


def test_a_bad_synthesised_file_is_one_line(small_artifact, synthesised_file, tmp_path):
    bad = tmp_path / "bad.json"
    out = str(tmp_path / "q.png")
    data = json.loads(synthesised_file.read_text())
    cases = [
        ("{oops", ("--synthesised", "bad.json", "not JSON")),
        ("[1, 2]", ("bad.json", "does not hold a synthesised query")),
        (json.dumps({"env": 0}), ("bad.json", "needs the fields")),
        (json.dumps({**data, "env": 99}), ("bad.json", "env 99")),
        (json.dumps({**data, "controls": data["controls"][:1]}), ("bad.json", "controls")),
    ]
    for content, words in cases:
        bad.write_text(content)
        result = runner.invoke(app, ["render", str(small_artifact), "--synthesised", str(bad)])
        one_line_error(result, *words)
    result = runner.invoke(
        app,
        ["render", str(small_artifact), "--synthesised", str(tmp_path / "no.json"), "--out", out],
    )
    one_line_error(result, "--synthesised", "no.json")


def test_the_commands_read_the_registry():
    from richpref.cli import _synthesis_objectives
    from richpref.learning import ACQUISITIONS, ObservationModel
    from richpref.study.commands import OBJECTIVES

    assert OBJECTIVES == tuple(ACQUISITIONS)
    rich = ObservationModel("rich", beta_c=5.65, beta_f=2.5)
    assert _synthesis_objectives(rich) == ("volume_removal", "information_gain", "disagreement")
    skipping = ObservationModel("rich", beta_c=5.65, beta_f=2.5, epsilon=0.066)
    assert "skip_volume_removal" in _synthesis_objectives(skipping)
    assert "random" not in _synthesis_objectives(skipping)
