"""The examples' shared size switch: ``--tiny`` builds a domain in seconds (the tests use it)."""

from __future__ import annotations

import sys

from richpref.domains import FeatureDomainConfig

TINY = FeatureDomainConfig(
    num_train_situations=4,
    num_test_situations=2,
    num_hypotheses=30,
    num_truths=4,
    num_plausible=5,
    scale_samples=8,
)
"""A very small domain: seconds to build."""


def tiny() -> bool:
    """Whether the script was run with ``--tiny``."""
    return "--tiny" in sys.argv[1:]
