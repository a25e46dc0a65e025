import dataclasses

import pytest

from richpref.driving import artifact
from richpref.driving.pool import DomainConfig, OptimizerConfig, build_domain
from richpref.experiments.presets import Scale, get_preset

TINY = DomainConfig(
    num_train_envs=3,
    num_test_envs=1,
    test_starts_per_env=2,
    num_hypotheses=40,
    num_plausible=5,
    num_truths=4,
    min_plausible_fraction=0.6,
    scale_samples=100,
    optimizer=OptimizerConfig(num_restarts=1, num_samples=64, iterations=5),
)
TINY_SCALE = Scale(num_truths=2, seeds_per_truth=2, num_queries=4)


@pytest.fixture(scope="session")
def tiny_artifact(tmp_path_factory):
    """A built and saved tiny driving domain: (domain, directory)."""
    domain = build_domain(TINY)
    directory = artifact.save(domain, tmp_path_factory.mktemp("artifacts") / "tiny")
    return artifact.load(directory), directory


@pytest.fixture(scope="session")
def noisy_preset():
    """The noisy preset restricted to its two volume-removal arms."""
    preset = get_preset("noisy")
    return dataclasses.replace(preset, arms=preset.arms[:2])
