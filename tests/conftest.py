"""The one small driving domain shared by the driving, experiments and study tests."""

import pytest

from richpref.driving.pool import DomainConfig, OptimizerConfig, build_domain

SMALL = DomainConfig(
    num_train_envs=4,
    num_test_envs=2,
    test_starts_per_env=2,
    num_hypotheses=30,
    num_plausible=6,
    num_truths=5,
    min_plausible_fraction=0.75,
    scale_samples=200,
    optimizer=OptimizerConfig(num_restarts=2, num_samples=128, iterations=10),
)
"""A few environments and hypotheses (35 queries, 30 hypotheses): fast to build, every array."""


@pytest.fixture(scope="session")
def small_domain():
    """:data:`SMALL`, built once per test run."""
    return build_domain(SMALL)


def one_line_error(result, *words):
    """The command failed with status 1 on one ``error:`` line naming every word."""
    assert result.exit_code == 1, result.output
    assert not isinstance(result.exception, Exception), result.exception
    assert "Traceback" not in result.output
    (line,) = [line for line in result.output.splitlines() if line.startswith("error:")]
    for word in words:
        assert word in line, line


SHARED_RUNS = {"quick_run"}
"""Session fixtures that cost minutes: every test that uses one runs in the same pytest-xdist
worker (``--dist loadgroup``), so that the fixture is made once per run, not once per worker."""


def pytest_collection_modifyitems(config, items):
    """Groups the tests of each :data:`SHARED_RUNS` fixture onto one xdist worker."""
    for item in items:
        shared = SHARED_RUNS & set(getattr(item, "fixturenames", ()))
        if shared:
            item.add_marker(pytest.mark.xdist_group(sorted(shared)[0]))
