"""The joint belief over beta and theta: Bayes' rule, marginal selection, learning beta."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import Learner, ObservationModel, PoolScorer
from richpref.learning.belief import ImpossibleObservationError
from richpref.learning.observation import sample_answer
from richpref.learning.online_beta import BetaGrid, OnlineBetaLearner

from . import reference as ref
from .conftest import make_problem

PILOT = ObservationModel("rich", beta_c=2.0, beta_f=1.5)
COMPARISON = ObservationModel("comparison", beta_c=3.0)


def _answers(model, truth, delta_phi, queries, seed):
    rng = np.random.default_rng(seed)
    return [sample_answer(model, truth, delta_phi[q], rng) for q in queries]


@pytest.mark.parametrize("acquisition", ["volume_removal", "information_gain", "random"])
@pytest.mark.parametrize("pilot", [PILOT, COMPARISON], ids=["rich", "comparison"])
def test_a_grid_of_one_model_is_the_learner(acquisition, pilot):
    p = make_problem(21, 40, 4, 30)
    grid = BetaGrid((pilot,), (1.0,))
    online = OnlineBetaLearner(p.hypotheses, p.delta_phi, grid, acquisition, num_runs=3)
    fixed = Learner(p.hypotheses, p.delta_phi, pilot, acquisition, num_runs=3)
    rng = np.random.default_rng(22)
    truths = p.hypotheses[[1, 2, 3]]
    for _ in range(8):
        queries = fixed.select()
        np.testing.assert_array_equal(online.select(), queries)
        choices, features = sample_answer(pilot, truths, p.delta_phi[queries], rng)
        fixed.observe(choices, features)
        online.observe(choices, features)
        np.testing.assert_array_equal(online.log_belief[:, 0], fixed.log_belief)
    np.testing.assert_array_equal(online.probabilities, fixed.probabilities)


def test_joint_posterior_is_bayes_rule_over_pairs():
    p = make_problem(31, 7, 3, 9)
    grid = BetaGrid.around(PILOT, factors=(0.5, 1.0, 3.0), spread=1.0)
    learner = OnlineBetaLearner(p.hypotheses, p.delta_phi, grid, "volume_removal")
    queries = [0, 4, 4, 7, 2]
    answers = _answers(
        ObservationModel("rich", beta_c=4.0, beta_f=3.0), p.hypotheses[2], p.delta_phi, queries, 32
    )
    answers[1] = (answers[1][0], -1)  # a skip updates with P(c) only
    for q, (c, f) in zip(queries, answers, strict=True):
        learner.observe(c, None if f < 0 else f, query_index=q)
    # brute force: every (model, theta) pair, every answer, then normalise
    weights = {}
    for b, model in enumerate(grid.models):
        for h, theta in enumerate(p.hypotheses):
            w = grid.prior[b] / len(p.hypotheses)
            for q, (c, f) in zip(queries, answers, strict=True):
                w *= ref.answer_likelihood(
                    model, theta, p.delta_phi[q], c, ref.SKIP if f < 0 else f
                )
            weights[b, h] = w
    total = sum(weights.values())
    expected = np.array([[weights[b, h] / total for h in range(7)] for b in range(3)])
    np.testing.assert_allclose(learner.joint_probabilities, expected, rtol=1e-10, atol=0)
    np.testing.assert_allclose(learner.probabilities, expected.sum(axis=0), rtol=1e-10)
    np.testing.assert_allclose(learner.beta_probabilities, expected.sum(axis=1), rtol=1e-10)
    np.testing.assert_allclose(learner.expected_betas, expected.sum(axis=1) @ grid.betas)


def _pair_tables(grid, hypotheses, dphi):
    return [ref.answer_probs(m, theta, dphi) for m in grid.models for theta in hypotheses]


@pytest.mark.parametrize("acquisition", ["volume_removal", "information_gain"])
def test_scores_marginalise_beta(acquisition):
    p = make_problem(41, 6, 3, 8)
    grid = BetaGrid.around(PILOT, factors=(0.5, 2.0), spread=1.0)
    learner = OnlineBetaLearner(p.hypotheses, p.delta_phi, grid, acquisition, dtype=np.float64)
    learner.observe(0, 1, query_index=3)
    learner.observe(1, None, query_index=5)
    pairs = learner.joint_probabilities.ravel()  # (model, theta) pairs, models outermost
    scores = learner.scores()
    for q in range(p.delta_phi.shape[0]):
        if learner.asked[0, q]:
            assert scores[q] == -math.inf
            continue
        tables = _pair_tables(grid, p.hypotheses, p.delta_phi[q])
        answers = list(tables[0])
        marginal = {a: sum(w * t[a] for w, t in zip(pairs, tables, strict=True)) for a in answers}
        if acquisition == "volume_removal":  # eq. 7 over the pairs, literally
            expected = sum(
                w * sum(t[a] * (1.0 - marginal[a]) for a in answers)
                for w, t in zip(pairs, tables, strict=True)
            )
        else:  # I(answer; (beta, theta))
            expected = ref.entropy(marginal.values()) - sum(
                w * ref.entropy([t[a] for a in answers]) for w, t in zip(pairs, tables, strict=True)
            )
        assert scores[q] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_the_beta_posterior_finds_the_users_beta(factor):
    """A user at half or twice the pilot's beta: after 150 answers the grid's mode is theirs."""
    p = make_problem(51, 300, 3, 400)
    grid = BetaGrid.around(PILOT, factors=(0.25, 0.5, 1.0, 2.0, 4.0))
    user = grid.models[grid.factors.index(factor)]
    learner = OnlineBetaLearner(p.hypotheses, p.delta_phi, grid, "random", num_runs=3, seed=5)
    rng = np.random.default_rng(52)
    truths = p.hypotheses[[10, 20, 30]]
    for _ in range(150):
        queries = learner.select()
        learner.observe(*sample_answer(user, truths, p.delta_phi[queries], rng))
    modes = np.asarray(grid.factors)[np.argmax(learner.beta_probabilities, axis=1)]
    np.testing.assert_array_equal(modes, factor)


def test_grid_construction_and_errors():
    grid = BetaGrid.around(PILOT)
    assert grid.factors == (0.25, 0.5, 1.0, 2.0, 4.0)
    assert np.argmax(grid.prior) == 2 and math.isclose(sum(grid.prior), 1.0)
    assert grid.prior[1] / grid.prior[2] == pytest.approx(math.exp(-0.5))
    np.testing.assert_allclose(grid.betas[3], [4.0, 3.0])
    with pytest.raises(ValueError, match="only in their betas"):
        BetaGrid((PILOT, ObservationModel("rich", beta_c=2.0, beta_f=1.5, epsilon=0.1)), (1, 1))
    with pytest.raises(ValueError, match="positive probabilities"):
        BetaGrid((PILOT,), (0.0,))
    with pytest.raises(ValueError, match="positive probabilities"):
        BetaGrid((PILOT, PILOT), (1.0,))
    with pytest.raises(ValueError, match="at least one"):
        BetaGrid((), ())
    with pytest.raises(ValueError, match="infinite beta"):
        BetaGrid.around(ObservationModel("comparison", beta_c=math.inf))
    with pytest.raises(ValueError, match="factors must be positive"):
        BetaGrid.around(PILOT, factors=(0.0, 1.0))
    p = make_problem(1, 5, 3, 4)
    with pytest.raises(TypeError, match="BetaGrid"):
        OnlineBetaLearner(p.hypotheses, p.delta_phi, PILOT)
    other = PoolScorer(p.hypotheses, p.delta_phi, COMPARISON)
    with pytest.raises(ValueError, match="one scorer per model"):
        OnlineBetaLearner(p.hypotheses, p.delta_phi, grid, scorers=[other])
    with pytest.raises(ValueError, match="a scorer is for"):
        OnlineBetaLearner(p.hypotheses, p.delta_phi, BetaGrid((PILOT,), (1,)), scorers=[other])


def test_an_impossible_answer_leaves_the_belief_unchanged():
    hypotheses = np.array([[1.0, 0.0], [0.6, 0.8]])
    pool = np.array([[1.0, 0.0], [-1.0, 0.0]])
    oracle = ObservationModel("comparison", beta_c=math.inf)
    learner = OnlineBetaLearner(hypotheses, pool, BetaGrid((oracle,), (1.0,)))
    learner.observe(0, query_index=0)  # both hypotheses prefer A
    before = learner.log_belief.copy()
    with pytest.raises(ImpossibleObservationError):
        learner.observe(0, query_index=1)  # and both prefer B on the reversed query
    np.testing.assert_array_equal(learner.log_belief, before)
    assert learner.num_observed == 1 and not learner.asked[0, 1]
