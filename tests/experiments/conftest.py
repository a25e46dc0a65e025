import dataclasses
import json
from pathlib import Path
from typing import NamedTuple

import pytest
from tests.conftest import SMALL

from richpref.driving import artifact
from richpref.experiments.presets import PRESETS, Scale, get_preset

TINY_SCALE = Scale(num_truths=2, seeds_per_truth=2, num_queries=4)


def small_quick_presets(monkeypatch) -> int:
    """Patches every preset's quick scale to a few short runs, and synthesis to a few steps.

    ``reproduce --scale quick`` then runs every preset it would (the same arms, pairings,
    domain draws: at most 2) in about a minute, for the tests of the command and of the
    report. Returns the largest number of domain draws a preset asks for.
    """
    draws = 0
    for name, preset in list(PRESETS.items()):
        quick = preset.scales["quick"]
        small = Scale(
            num_truths=min(quick.num_truths, TINY_SCALE.num_truths),
            seeds_per_truth=min(quick.seeds_per_truth, TINY_SCALE.seeds_per_truth),
            num_queries=min(quick.num_queries, TINY_SCALE.num_queries),
            domains=min(quick.domains, 2),
        )
        draws = max(draws, small.domains)
        patched = dataclasses.replace(
            fast_synthesis(preset), scales={**preset.scales, "quick": small}
        )
        monkeypatch.setitem(PRESETS, name, patched)
    return draws


class QuickRun(NamedTuple):
    """What one ``reproduce --scale quick`` of the test suite left (see :func:`quick_run`)."""

    out: Path
    artifacts: Path
    args: list[str]
    draws: int
    exit_code: int
    output: str


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory, small_domain) -> QuickRun:
    """``richpref reproduce --scale quick`` on the small domain, once per test run.

    Every preset of the quick scale at :func:`small_quick_presets`' sizes; the small domain
    is in the shared artifact folder already, its second draw is built by the command.
    """
    from typer.testing import CliRunner

    from richpref.cli import app

    root = tmp_path_factory.mktemp("quick-reproduce")
    arts = root / "shared-artifacts"
    artifact.save(small_domain, artifact.artifact_dir(SMALL, arts))
    config = root / "domain.json"
    config.write_text(json.dumps(artifact.config_to_dict(SMALL)))
    out = root / "runs"
    args = ["--executor", "inline", "--domain", str(config), "--out", str(out)]
    args += ["--artifacts", str(arts)]
    with pytest.MonkeyPatch.context() as patch:
        draws = small_quick_presets(patch)
        result = CliRunner().invoke(app, ["reproduce", "--scale", "quick", *args])
    return QuickRun(out, arts, args, draws, result.exit_code, result.output)


@pytest.fixture(scope="session")
def small_artifact(small_domain, tmp_path_factory):
    """The shared small driving domain, saved and loaded again: (domain, directory)."""
    directory = artifact.save(small_domain, tmp_path_factory.mktemp("artifacts") / "small")
    return artifact.load(directory), directory


@pytest.fixture(scope="session")
def noisy_preset():
    """The noisy preset restricted to its two volume-removal arms."""
    preset = get_preset("noisy")
    return dataclasses.replace(preset, arms=preset.arms[:2])


def fast_synthesis(preset):
    """``preset`` with few Adam steps and restarts in its synthesising arms (same pairing)."""
    from richpref.driving.synthesis import SynthesisConfig

    fast = SynthesisConfig(steps=8, pool_starts=2, random_starts=2)
    arms = tuple(
        dataclasses.replace(arm, synthesis=fast) if arm.synthesis is not None else arm
        for arm in preset.arms
    )
    return dataclasses.replace(preset, arms=arms)
