"""Domains: the one built :class:`Domain`, the domain protocol, a generic builder, Gymnasium.

:mod:`~richpref.domains.domain` is the one built domain every builder returns (the driving
one too) and the typed extension a kind of domain adds to it; :mod:`~richpref.domains.
artifact` the one artifact format; :mod:`~richpref.domains.seeds` the seeds by purpose.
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
    FeatureDomainConfig,
    best_known,
    build_feature_domain,
    cem_optimize,
    pool_pairs,
)
from richpref.domains.domain import Domain, DomainExtension
from richpref.domains.gymnasium_source import FeatureSet, GymnasiumSource, load_feature_set
from richpref.domains.protocol import Trajectory, TrajectorySource, check_source
from richpref.domains.seeds import SeedStreams

__all__ = [
    "CEMConfig",
    "Domain",
    "DomainExtension",
    "FeatureDomainConfig",
    "FeatureSet",
    "GymnasiumSource",
    "SeedStreams",
    "Trajectory",
    "TrajectorySource",
    "best_known",
    "build_feature_domain",
    "cem_optimize",
    "check_source",
    "load_feature_set",
    "pool_pairs",
]
