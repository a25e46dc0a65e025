"""Small seeded random problems and a catalogue of observation models for the learning tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from richpref.learning import ObservationModel

# (num_hypotheses, num_features, num_queries) of the small problems, one per seed.
SIZES = [(6, 3, 4), (9, 4, 6), (12, 5, 8), (8, 3, 7)]

MODELS = {
    "comparison": ObservationModel("comparison", beta_c=1.7),
    "comparison-oracle": ObservationModel("comparison", beta_c=math.inf),
    "rich-magnitude": ObservationModel("rich", beta_c=2.0, beta_f=1.5),
    "rich-paper": ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="paper"),
    "rich-signed": ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="signed"),
    "rich-oracle-magnitude": ObservationModel("rich", beta_c=math.inf, beta_f=math.inf),
    "rich-oracle-paper": ObservationModel(
        "rich", beta_c=math.inf, beta_f=math.inf, feature_score="paper"
    ),
    "rich-oracle-signed": ObservationModel(
        "rich", beta_c=math.inf, beta_f=math.inf, feature_score="signed"
    ),
    "rich-oracle-choice": ObservationModel("rich", beta_c=math.inf, beta_f=2.5),
    "rich-oracle-feature": ObservationModel("rich", beta_c=3.0, beta_f=math.inf),
    "rich-uniform-feature": ObservationModel("rich", beta_c=1.0, beta_f=0.0),
}

SKIP_MODELS = {
    "skip-magnitude": ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.08),
    "skip-paper": ObservationModel(
        "rich", beta_c=2.0, beta_f=1.0, feature_score="paper", epsilon=0.08
    ),
    "skip-signed": ObservationModel(
        "rich", beta_c=2.0, beta_f=1.0, feature_score="signed", epsilon=0.08
    ),
    "skip-oracle-choice": ObservationModel("rich", beta_c=math.inf, beta_f=1.0, epsilon=0.08),
}

ALL_MODELS = {**MODELS, **SKIP_MODELS}


@dataclass
class Problem:
    """A random problem: unit hypotheses, a pool of feature differences, a random belief."""

    hypotheses: np.ndarray  # (H, d), unit rows
    delta_phi: np.ndarray  # (Q, d)
    belief: np.ndarray  # (H,), a random belief summing to one

    @property
    def num_features(self) -> int:
        return self.hypotheses.shape[1]

    def hyp_lists(self) -> list[list[float]]:
        return self.hypotheses.tolist()


def unit_rows(rng: np.random.Generator, num: int, dim: int) -> np.ndarray:
    rows = rng.normal(size=(num, dim))
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def make_problem(seed: int, num_h: int, num_f: int, num_q: int) -> Problem:
    rng = np.random.default_rng(seed)
    hypotheses = unit_rows(rng, num_h, num_f)
    # Per-query scales from small (near-uniform feature answers, so skips happen) to large.
    delta_phi = rng.normal(size=(num_q, num_f)) * rng.uniform(0.05, 1.5, size=(num_q, 1))
    belief = rng.dirichlet(np.ones(num_h))
    return Problem(hypotheses, delta_phi, belief)


@pytest.fixture(params=range(len(SIZES)), ids=lambda i: "H{}-d{}-Q{}".format(*SIZES[i]))
def problem(request) -> Problem:
    return make_problem(1000 + request.param, *SIZES[request.param])


@pytest.fixture(params=list(MODELS), ids=list(MODELS))
def model(request) -> ObservationModel:
    return MODELS[request.param]


@pytest.fixture(params=list(SKIP_MODELS), ids=list(SKIP_MODELS))
def skip_model(request) -> ObservationModel:
    return SKIP_MODELS[request.param]


@pytest.fixture(params=list(ALL_MODELS), ids=list(ALL_MODELS))
def any_model(request) -> ObservationModel:
    return ALL_MODELS[request.param]
