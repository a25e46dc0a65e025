"""The anatomy of eq. 7 (noise + disagreement) and the disagreement objective, against loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from richpref.learning import (
    Disagreement,
    Learner,
    ObservationModel,
    PoolScorer,
    get_acquisition,
    objective_anatomy,
    score_queries,
)
from richpref.learning.anatomy import asked_anatomy, feature_evidence

from . import reference as ref
from .conftest import ALL_MODELS, make_problem

TOL = 1e-9


def test_parts_match_the_loops(problem, any_model):
    parts = objective_anatomy(any_model, problem.hypotheses, problem.delta_phi, problem.belief)
    hyps, belief = problem.hyp_lists(), problem.belief.tolist()
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        assert parts.noise[q] == pytest.approx(
            ref.answer_noise(any_model, hyps, belief, dphi), abs=TOL
        )
        assert parts.disagreement[q] == pytest.approx(
            ref.disagreement(any_model, hyps, belief, dphi), abs=TOL
        )
        assert parts.information[q] == pytest.approx(
            ref.information_gain(any_model, hyps, belief, dphi), abs=TOL
        )


def test_disagreement_objective_scores_the_disagreement_part(problem, any_model):
    direct = score_queries(
        "disagreement", any_model, problem.hypotheses, problem.delta_phi, problem.belief
    )
    scorer = PoolScorer(
        problem.hypotheses, problem.delta_phi, any_model, "disagreement", dtype=np.float64
    )
    pooled = scorer.scores(problem.belief[None, :])[0]
    parts = objective_anatomy(any_model, problem.hypotheses, problem.delta_phi, problem.belief)
    np.testing.assert_array_equal(direct, parts.disagreement)
    np.testing.assert_allclose(pooled, direct, rtol=0, atol=1e-13)
    information = score_queries(
        "information_gain", any_model, problem.hypotheses, problem.delta_phi, problem.belief
    )
    np.testing.assert_array_equal(parts.information, information)
    assert isinstance(get_acquisition("disagreement"), Disagreement)


def test_asked_anatomy_is_the_diagonal(problem, any_model):
    rng = np.random.default_rng(4)
    beliefs = rng.dirichlet(np.ones(len(problem.hypotheses)), size=len(problem.delta_phi))
    full = objective_anatomy(any_model, problem.hypotheses, problem.delta_phi, beliefs)
    asked = asked_anatomy(any_model, problem.hypotheses, problem.delta_phi, beliefs)
    for got, every in zip(asked, full, strict=True):
        assert got.shape == (len(problem.delta_phi),)
        np.testing.assert_allclose(got, np.diagonal(every), rtol=0, atol=1e-14)


property_models = st.builds(
    ObservationModel,
    query=st.sampled_from(["comparison", "rich"]),
    beta_c=st.sampled_from([0.0, 0.5, 2.0, 30.0, math.inf]),
    beta_f=st.sampled_from([0.0, 0.5, 2.0, 30.0, math.inf]),
    feature_score=st.sampled_from(["magnitude", "paper", "signed"]),
)


@settings(max_examples=40, deadline=None, database=None)
@given(
    model=property_models,
    seed=st.integers(0, 10_000),
    num_f=st.integers(2, 5),
    concentration=st.sampled_from([0.05, 1.0, 20.0]),
    epsilon=st.sampled_from([None, 0.02, 0.2]),
)
def test_noise_plus_disagreement_is_volume_removal(model, seed, num_f, concentration, epsilon):
    if epsilon is not None and model.is_rich:
        model = ObservationModel(
            "rich", model.beta_c, model.beta_f, model.feature_score, epsilon=epsilon
        )
    p = make_problem(seed, 8, num_f, 5)
    belief = np.random.default_rng(seed + 1).dirichlet(np.full(8, concentration))
    parts = objective_anatomy(model, p.hypotheses, p.delta_phi, belief)
    volume = score_queries("volume_removal", model, p.hypotheses, p.delta_phi, belief)
    np.testing.assert_allclose(parts.noise + parts.disagreement, volume, rtol=0, atol=1e-12)
    np.testing.assert_allclose(parts.volume_removal, volume, rtol=0, atol=1e-12)
    num_answers = 2 * (num_f if model.is_rich else 1)
    assert np.all(parts.disagreement >= -1e-12)
    assert np.all(parts.disagreement <= 1.0 - 1.0 / num_answers + 1e-12)
    assert np.all((parts.noise >= -1e-12) & (parts.noise <= 1.0 + 1e-12))
    for q, dphi in enumerate(p.delta_phi.tolist()):
        expected = ref.volume_removal(model, p.hyp_lists(), belief.tolist(), dphi)
        assert parts.volume_removal[q] == pytest.approx(expected, abs=1e-12)


@settings(max_examples=20, deadline=None, database=None)
@given(seed=st.integers(0, 10_000), name=st.sampled_from(list(ALL_MODELS)))
def test_point_mass_belief_has_no_disagreement(seed, name):
    model = ALL_MODELS[name]
    p = make_problem(seed, 8, 3, 5)
    point = np.zeros(8)
    point[seed % 8] = 1.0
    parts = objective_anatomy(model, p.hypotheses, p.delta_phi, point)
    np.testing.assert_allclose(parts.disagreement, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(parts.information, 0.0, rtol=0, atol=1e-12)
    volume = score_queries("volume_removal", model, p.hypotheses, p.delta_phi, point)
    np.testing.assert_allclose(parts.noise, volume, rtol=0, atol=1e-12)


def test_batch_of_beliefs_scores_each_row(problem):
    model = ALL_MODELS["skip-signed"]
    beliefs = np.random.default_rng(2).dirichlet(np.ones(len(problem.hypotheses)), size=(2, 3))
    parts = objective_anatomy(model, problem.hypotheses, problem.delta_phi, beliefs)
    assert parts.noise.shape == (2, 3, len(problem.delta_phi))
    for index in np.ndindex(2, 3):
        single = objective_anatomy(model, problem.hypotheses, problem.delta_phi, beliefs[index])
        for got, alone in zip(parts, single, strict=True):
            np.testing.assert_allclose(got[index], alone, rtol=0, atol=1e-14)


def test_disagreement_learner_asks_the_best_disagreement():
    p = make_problem(7, 20, 4, 15)
    model = ObservationModel("rich", 2.0, 1.5)
    learner = Learner(p.hypotheses, p.delta_phi, model, "disagreement", dtype=np.float64)
    first = learner.select()
    parts = objective_anatomy(model, p.hypotheses, p.delta_phi, np.full(20, 1 / 20))
    assert first == int(np.argmax(parts.disagreement))


@pytest.mark.parametrize("score", ["magnitude", "paper", "signed"])
def test_feature_evidence_matches_the_loops(problem, score):
    """E_f~P(f|theta_GT,c)[log P(f|theta_GT,c) - log sum_theta b(theta) P(f|theta,c)]."""
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.7, feature_score=score)
    rng = np.random.default_rng(4)
    runs = 6
    queries = rng.integers(0, len(problem.delta_phi), runs)
    choices = rng.integers(0, 2, runs)
    truths = rng.integers(0, len(problem.hypotheses), runs)
    beliefs = rng.dirichlet(np.ones(len(problem.hypotheses)), runs)
    got = feature_evidence(
        model, problem.hypotheses, problem.delta_phi[queries], choices, beliefs, truths
    )
    hyps = problem.hyp_lists()
    for r in range(runs):
        dphi = problem.delta_phi[queries[r]].tolist()
        c = int(choices[r])
        truth = ref.feature_probs(model, hyps[truths[r]], dphi, c)
        mixture = [
            sum(
                b * ref.feature_probs(model, theta, dphi, c)[f]
                for b, theta in zip(beliefs[r], hyps, strict=True)
            )
            for f in range(len(truth))
        ]
        expected = sum(p * math.log(p / m) for p, m in zip(truth, mixture, strict=True) if p > 0)
        assert got[r] == pytest.approx(expected, abs=1e-12)
        assert got[r] >= -1e-15  # a KL divergence
    # the truth alone in the belief: the answer can tell nothing more
    point = np.eye(len(problem.hypotheses))[truths]
    none = feature_evidence(
        model, problem.hypotheses, problem.delta_phi[queries], choices, point, truths
    )
    np.testing.assert_allclose(none, 0.0, atol=1e-14)
