"""The domain-agnostic learning core: observation models, belief, selection, measures, beta.

Everything here is pure array math on ``hypotheses`` ``(num_hypotheses, num_features)`` and a
pool of feature differences ``delta_phi`` ``(num_queries, num_features)``; no files, no printing.
"""

from richpref.learning import anatomy, belief, fused, online_beta, particles
from richpref.learning.acquisition import (
    ACQUISITIONS,
    Acquisition,
    AcquisitionName,
    AuthorsCodeSkipVolumeRemoval,
    Disagreement,
    InformationGain,
    RandomSelection,
    SkipAwareVolumeRemoval,
    VolumeRemoval,
    get_acquisition,
    score_queries,
)
from richpref.learning.anatomy import Anatomy, objective_anatomy
from richpref.learning.belief import ImpossibleObservationError
from richpref.learning.beta import BetaEstimate, estimate_beta_c, estimate_beta_f
from richpref.learning.demonstration import demonstration_log_likelihood, demonstration_prior
from richpref.learning.learner import Learner, Observation
from richpref.learning.metrics import (
    all_measures,
    close_mass,
    map_alignment,
    normalised_return,
    probability_of_truth,
    regret,
)
from richpref.learning.observation import (
    CHOICE_A,
    CHOICE_B,
    NO_FEATURE,
    AnswerTable,
    ObservationModel,
    answer_table,
    comparison_log_probabilities,
    feature_log_probabilities,
    feature_scores,
    observation_log_likelihood,
    sample_answer,
)
from richpref.learning.online_beta import BetaGrid, OnlineBetaLearner
from richpref.learning.particle_learner import ParticleLearner
from richpref.learning.particles import (
    AnswerHistory,
    ParticleBelief,
    ParticleConfig,
    sample_sphere,
    systematic_resample,
)
from richpref.learning.protocol import ActiveLearner, LearnerSpec, make_learner
from richpref.learning.scoring import PoolScorer

__all__ = [
    "ACQUISITIONS",
    "CHOICE_A",
    "CHOICE_B",
    "NO_FEATURE",
    "Acquisition",
    "AcquisitionName",
    "ActiveLearner",
    "Anatomy",
    "AnswerHistory",
    "AnswerTable",
    "AuthorsCodeSkipVolumeRemoval",
    "BetaEstimate",
    "BetaGrid",
    "Disagreement",
    "ImpossibleObservationError",
    "InformationGain",
    "Learner",
    "LearnerSpec",
    "Observation",
    "ObservationModel",
    "OnlineBetaLearner",
    "ParticleBelief",
    "ParticleConfig",
    "ParticleLearner",
    "PoolScorer",
    "RandomSelection",
    "SkipAwareVolumeRemoval",
    "VolumeRemoval",
    "all_measures",
    "anatomy",
    "answer_table",
    "belief",
    "close_mass",
    "comparison_log_probabilities",
    "demonstration_log_likelihood",
    "demonstration_prior",
    "estimate_beta_c",
    "estimate_beta_f",
    "feature_log_probabilities",
    "feature_scores",
    "fused",
    "get_acquisition",
    "make_learner",
    "map_alignment",
    "normalised_return",
    "objective_anatomy",
    "observation_log_likelihood",
    "online_beta",
    "particles",
    "probability_of_truth",
    "regret",
    "sample_answer",
    "sample_sphere",
    "score_queries",
    "systematic_resample",
]
