"""Domains beyond driving: the domain protocol, a generic builder, and a Gymnasium adapter.

:mod:`~richpref.domains.protocol` says what a domain provides (situations, trajectories,
features with plain-language descriptions, frames, a distance) and what richpref builds from
it; :mod:`~richpref.domains.build` builds it (scales, hypotheses, the query pool, regret
tables, with a seeded cross-entropy optimiser); :mod:`~richpref.domains.gymnasium_source`
makes any Gymnasium environment with a :class:`FeatureSet` a domain (the optional extra
``richpref[gymnasium]``), and :mod:`~richpref.domains.classic_control` gives feature sets of
two classic-control environments.
"""

from richpref.domains.build import (
    CEMConfig,
    FeatureDomain,
    FeatureDomainConfig,
    best_known,
    build_feature_domain,
    cem_optimize,
    pool_pairs,
)
from richpref.domains.gymnasium_source import FeatureSet, GymnasiumSource, load_feature_set
from richpref.domains.protocol import Trajectory, TrajectorySource, check_source

__all__ = [
    "CEMConfig",
    "FeatureDomain",
    "FeatureDomainConfig",
    "FeatureSet",
    "GymnasiumSource",
    "Trajectory",
    "TrajectorySource",
    "best_known",
    "build_feature_domain",
    "cem_optimize",
    "check_source",
    "load_feature_set",
    "pool_pairs",
]
