import dataclasses

import pytest

from richpref.driving import artifact
from richpref.experiments.presets import Scale, get_preset

TINY_SCALE = Scale(num_truths=2, seeds_per_truth=2, num_queries=4)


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
