"""Observation models, eqs. 3, 4, 5 and 8, against brute-force loops; sampling; properties.

Everything is checked through the one kernel, :func:`answer_table`, and the three things derived
from it: selection moments (:func:`answer_probabilities`), update factors
(:func:`observation_log_likelihood`) and simulated answers (:func:`sample_answer`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from richpref.learning import (
    CHOICE_A,
    CHOICE_B,
    NO_FEATURE,
    ObservationModel,
    answer_table,
    belief,
    comparison_log_probabilities,
    feature_log_probabilities,
    feature_scores,
    observation_log_likelihood,
    sample_answer,
)
from richpref.learning.observation import answer_probabilities

from . import reference as ref
from .conftest import ALL_MODELS, SIZES, SKIP_MODELS, make_problem

TOL = 1e-9
KINDS = ["magnitude", "paper", "signed"]
BETAS = [0.0, 0.3, 1.0, 5.0, 50.0, math.inf]


def answer_log_probabilities(model, hypotheses, delta_phi):
    """Log P(c, f | theta, q) from the kernel, shape (H, Q, 2, F)."""
    return answer_table(model, hypotheses[:, None, :], delta_phi[None, :, :]).log_answer


def skip_probabilities(model, hypotheses, delta_phi):
    """The kernel's skip mask as (H, Q, 2) zeros and ones."""
    table = answer_table(model, hypotheses[:, None, :], delta_phi[None, :, :])
    return np.broadcast_to(table.skip, table.log_choice.shape).astype(float)


def full_feature_scores(hypotheses, delta_phi, kind):
    """feature_scores on the (H, Q) grid with the choice axis broadcast: (H, Q, 2, d)."""
    scores = feature_scores(hypotheses[:, None, :], delta_phi[None, :, :], kind)
    return np.broadcast_to(scores, (*scores.shape[:2], 2, scores.shape[-1]))


def test_choice_constants():
    assert (CHOICE_A, CHOICE_B, NO_FEATURE) == (0, 1, -1)


# ---------------------------------------------------------------- eq. 3


@pytest.mark.parametrize("beta_c", [0.0, 0.4, 1.7, 8.0, math.inf])
def test_comparison_likelihood_eq3(problem, beta_c):
    model = ObservationModel("comparison", beta_c=beta_c)
    table = np.exp(answer_log_probabilities(model, problem.hypotheses, problem.delta_phi))
    assert table.shape == (len(problem.hypotheses), len(problem.delta_phi), 2, 1)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            expected = ref.choice_probs(theta, dphi, beta_c)
            z = ref.dot(theta, dphi)
            direct = np.exp(comparison_log_probabilities(z, beta_c))
            for c in (0, 1):
                assert table[h, q, c, 0] == pytest.approx(expected[c], abs=TOL)
                assert direct[c] == pytest.approx(expected[c], abs=TOL)


@pytest.mark.parametrize("beta_c", [0.5, 3.0, 40.0])
def test_comparison_log_likelihood_eq3_in_log_space(problem, beta_c):
    z = problem.hypotheses @ problem.delta_phi.T
    logs = comparison_log_probabilities(z, beta_c)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            expected = ref.choice_log_probs(theta, dphi, beta_c)
            assert logs[h, q, 0] == pytest.approx(expected[0], abs=TOL)
            assert logs[h, q, 1] == pytest.approx(expected[1], abs=TOL)


def test_comparison_sigmoid_values():
    # sigma(beta z) at hand-picked points: 1 / (1 + e^-2) and its complement.
    logs = comparison_log_probabilities(np.array([0.5, -0.5, 0.0]), 4.0)
    p = np.exp(logs)
    assert p[0, 0] == pytest.approx(1 / (1 + math.exp(-2)), abs=1e-15)
    assert p[1, 0] == pytest.approx(1 / (1 + math.exp(2)), abs=1e-15)
    np.testing.assert_allclose(p[2], [0.5, 0.5], atol=1e-15)


# ---------------------------------------------------------------- eq. 4


def test_feature_scores_all_kinds(problem):
    for kind in KINDS:
        compact = feature_scores(problem.hypotheses[:, None], problem.delta_phi[None], kind)
        num_c = 2 if kind == "signed" else 1  # only the signed score depends on the choice
        shape = (len(problem.hypotheses), len(problem.delta_phi), num_c, problem.num_features)
        assert compact.shape == shape
        scores = full_feature_scores(problem.hypotheses, problem.delta_phi, kind)
        for h, theta in enumerate(problem.hyp_lists()):
            for q, dphi in enumerate(problem.delta_phi.tolist()):
                for c in (0, 1):
                    expected = ref.feature_scores(theta, dphi, kind, c)
                    np.testing.assert_allclose(scores[h, q, c], expected, rtol=0, atol=1e-15)


def test_feature_score_definitions_by_hand():
    theta = np.array([[0.6, -0.8]])
    dphi = np.array([[0.5, 0.25]])
    mag = full_feature_scores(theta, dphi, "magnitude")[0, 0]
    paper = full_feature_scores(theta, dphi, "paper")[0, 0]
    signed = full_feature_scores(theta, dphi, "signed")[0, 0]
    np.testing.assert_allclose(mag, [[0.3, 0.2], [0.3, 0.2]])
    np.testing.assert_allclose(paper, [[0.3, -0.2], [0.3, -0.2]])
    np.testing.assert_allclose(signed, [[0.3, -0.2], [-0.3, 0.2]])  # s_A = +1, s_B = -1


def test_feature_score_kind_is_validated():
    message = "feature_score must be one of 'magnitude', 'paper', 'signed'; got 'abs'"
    with pytest.raises(ValueError, match=message):
        feature_scores(np.ones(2), np.ones(2), "abs")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("beta_f", [0.0, 0.7, 3.0, math.inf])
def test_feature_likelihood_eq4(problem, kind, beta_f):
    model = ObservationModel("rich", beta_c=1.0, beta_f=beta_f, feature_score=kind)
    logs = feature_log_probabilities(
        full_feature_scores(problem.hypotheses, problem.delta_phi, kind), beta_f
    )
    probs = np.exp(logs)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            for c in (0, 1):
                expected = ref.feature_probs(model, theta, dphi, c)
                np.testing.assert_allclose(probs[h, q, c], expected, rtol=0, atol=TOL)
                if not math.isinf(beta_f):
                    scores = ref.feature_scores(theta, dphi, kind, c)
                    expected_log = ref.log_softmax(scores, beta_f)
                    np.testing.assert_allclose(logs[h, q, c], expected_log, rtol=0, atol=TOL)


def test_signed_feature_depends_on_choice():
    # The signed variant is conditioned on the choice: with beta_f large the chosen
    # trajectory's favouring feature wins, and the two choices pick opposite features.
    theta = np.array([[0.8, 0.6]])
    dphi = np.array([[1.0, -1.0]])  # feature 0 favours A (+0.8), feature 1 favours B (+0.6)
    probs = np.exp(feature_log_probabilities(full_feature_scores(theta, dphi, "signed"), math.inf))
    np.testing.assert_array_equal(probs[0, 0, CHOICE_A], [1.0, 0.0])
    np.testing.assert_array_equal(probs[0, 0, CHOICE_B], [0.0, 1.0])
    # magnitude: 0.8 > 0.6 regardless of the choice
    probs = np.exp(
        feature_log_probabilities(full_feature_scores(theta, dphi, "magnitude"), math.inf)
    )
    np.testing.assert_array_equal(probs[0, 0], [[1.0, 0.0], [1.0, 0.0]])


# ---------------------------------------------------------------- eq. 5


def test_rich_likelihood_eq5_is_product(problem, any_model):
    table = np.exp(answer_log_probabilities(any_model, problem.hypotheses, problem.delta_phi))
    num_f = problem.num_features if any_model.is_rich else 1
    assert table.shape == (len(problem.hypotheses), len(problem.delta_phi), 2, num_f)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            expected = ref.answer_probs(any_model, theta, dphi)
            for (c, f), p in expected.items():
                got = table[h, q, c, 0 if f == ref.SKIP else f]
                assert got == pytest.approx(p, abs=TOL), (h, q, c, f)
            # the product structure itself: P(c, f) = P(c) P(f | c)
            pc = ref.choice_probs(theta, dphi, any_model.beta_c)
            for c in (0, 1):
                assert table[h, q, c].sum() == pytest.approx(pc[c], abs=TOL)


def test_rich_log_likelihood_eq5_in_log_space(problem):
    model = ObservationModel("rich", beta_c=6.0, beta_f=4.0, feature_score="signed")
    logs = answer_log_probabilities(model, problem.hypotheses, problem.delta_phi)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            for c in (0, 1):
                for f in range(problem.num_features):
                    expected = ref.answer_log_likelihood(model, theta, dphi, c, f)
                    assert logs[h, q, c, f] == pytest.approx(expected, abs=TOL)


def test_selection_moments_are_the_kernels_probabilities(problem, any_model):
    p, skip = answer_probabilities(any_model, problem.hypotheses, problem.delta_phi)
    table = np.exp(answer_log_probabilities(any_model, problem.hypotheses, problem.delta_phi))
    np.testing.assert_allclose(p, table, rtol=1e-13, atol=0)
    assert (skip is None) == (any_model.epsilon is None)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            for (c, f), expected in ref.answer_probs(any_model, theta, dphi).items():
                assert p[h, q, c, max(f, 0)] == pytest.approx(expected, abs=TOL)
            if skip is not None:
                for c in (0, 1):
                    assert skip[h, q, c] == float(ref.skips(any_model, theta, dphi, c))


def test_kernel_broadcasts_over_leading_axes(problem):
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="signed", epsilon=0.1)
    grid = answer_table(model, problem.hypotheses[:, None], problem.delta_phi[None])
    for h, theta in enumerate(problem.hypotheses):
        row = answer_table(model, theta, problem.delta_phi)  # (Q, ...): one hypothesis
        for got, expected in zip(row, grid, strict=True):
            np.testing.assert_array_equal(got, expected[h])
    single = answer_table(model, problem.hypotheses[0], problem.delta_phi[0])
    assert single.log_choice.shape == (2,)
    assert single.log_feature.shape == (2, problem.num_features)
    assert single.skip.shape == (2,)


# ---------------------------------------------------------------- eq. 8


def test_skip_indicator_eq8(problem, skip_model):
    skip = skip_probabilities(skip_model, problem.hypotheses, problem.delta_phi)
    assert skip.shape == (len(problem.hypotheses), len(problem.delta_phi), 2)
    for h, theta in enumerate(problem.hyp_lists()):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            for c in (0, 1):
                expected = 1.0 if ref.skips(skip_model, theta, dphi, c) else 0.0
                assert skip[h, q, c] == expected, (h, q, c)


def test_skip_fixtures_are_not_trivial():
    # The skip tests above must see both skipped and answered (theta, q) pairs.
    counts = {name: [0, 0] for name in SKIP_MODELS}
    for i, size in enumerate(SIZES):
        p = make_problem(1000 + i, *size)
        for name, model in SKIP_MODELS.items():
            for theta in p.hyp_lists():
                for dphi in p.delta_phi.tolist():
                    counts[name][ref.skips(model, theta, dphi, 0)] += 1
    for name, (answered, skipped) in counts.items():
        assert answered > 0 and skipped > 0, name


def test_skip_indicator_threshold_by_hand():
    # Two features, beta_f = 1, magnitude scores (0.6 x, 0): P(f = 0) = sigmoid(0.6 x), so
    # x = logit(0.5 + delta) / 0.6 puts both probabilities delta away from 1/2.
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.0, epsilon=0.06)
    theta = np.array([0.6, 0.8])

    def skips(delta, model=model):
        x = math.log((0.5 + delta) / (0.5 - delta)) / 0.6
        return answer_table(model, theta, np.array([x, 0.0])).skip.tolist()

    assert skips(0.05) == [True]
    assert skips(0.07) == [False]
    # every feature tied: uniform answers, a skip even with epsilon = 0
    exact = ObservationModel("rich", beta_c=1.0, beta_f=1.0, epsilon=0.0)
    assert answer_table(exact, np.full(4, 0.5), np.zeros(4)).skip.tolist() == [True]
    assert skips(1e-3, exact) == [False]


def test_skip_is_none_without_epsilon(problem):
    table = answer_table(ObservationModel("rich"), problem.hypotheses[:, None], problem.delta_phi)
    assert table.skip is None
    comparison = answer_table(
        ObservationModel("comparison"), problem.hypotheses[:, None], problem.delta_phi
    )
    assert comparison.skip is None
    assert comparison.log_feature.shape == (len(problem.hypotheses), len(problem.delta_phi), 1, 1)
    assert np.all(comparison.log_feature == 0.0)


# ---------------------------------------------------------------- beta = inf, exact ties


def _probs(model, theta, dphi):
    table = answer_log_probabilities(model, np.array([theta]), np.array([dphi]))
    return np.exp(table[0, 0])


def test_oracle_comparison_ties_split_evenly():
    oracle = ObservationModel("comparison", beta_c=math.inf)
    # delta_phi orthogonal to theta (0.48 - 0.48: exactly 0, or ~1e-17 with FMA)
    np.testing.assert_array_equal(
        _probs(oracle, [0.6, 0.8, 0.0], [0.8, -0.6, 0.3])[:, 0], [0.5, 0.5]
    )
    # orthogonal up to rounding (theta . delta_phi is ~1e-17, not exactly 0)
    theta = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    dphi = np.cross(theta, [0.3, -0.7, 0.2])
    assert abs(float(theta @ dphi)) < 1e-15
    np.testing.assert_array_equal(_probs(oracle, theta, dphi)[:, 0], [0.5, 0.5])
    # a small but real difference is not a tie
    np.testing.assert_array_equal(_probs(oracle, [1.0, 0.0], [1e-6, 5.0])[:, 0], [1.0, 0.0])
    np.testing.assert_array_equal(_probs(oracle, [1.0, 0.0], [-1e-6, 5.0])[:, 0], [0.0, 1.0])


def test_oracle_feature_ties_split_evenly():
    theta = [0.5, 0.5, 0.5, 0.5]
    dphi = [1.0, -1.0, 0.5, 0.2]  # contributions +0.5, -0.5, 0.25, 0.1
    for kind, expected_a, expected_b in [
        ("magnitude", [0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0]),
        ("paper", [0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0]),
        ("signed", [1, 0, 0, 0], [0, 1, 0, 0]),
    ]:
        model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score=kind)
        p = _probs(model, theta, dphi)  # z = theta . dphi = 0.425 > 0: choice A for sure
        np.testing.assert_array_equal(p[CHOICE_A], expected_a)
        np.testing.assert_array_equal(p[CHOICE_B], [0, 0, 0, 0])
        pf = np.exp(
            feature_log_probabilities(
                full_feature_scores(np.array([theta]), np.array([dphi]), kind), math.inf
            )
        )[0, 0]
        np.testing.assert_array_equal(pf[CHOICE_B], expected_b)
    # "paper" with negative weights ties features 1 and 2; "magnitude" ties 0, 1 and 2
    theta = [-0.5, 0.5, 0.5, -0.5]
    dphi = [1.0, 1.0, -1.0, 0.3]
    scores = np.array([theta]), np.array([dphi])
    p_paper = np.exp(feature_log_probabilities(full_feature_scores(*scores, "paper"), math.inf))
    p_mag = np.exp(feature_log_probabilities(full_feature_scores(*scores, "magnitude"), math.inf))
    np.testing.assert_allclose(p_paper[0, 0, 0], [0, 0.5, 0.5, 0], atol=1e-15)
    np.testing.assert_allclose(p_mag[0, 0, 0], [1 / 3, 1 / 3, 1 / 3, 0], atol=1e-15)
    # both choice and feature tied: every answer with a maximal feature gets 1/2 * 1/2
    model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf)
    p = _probs(model, [0.6, 0.8], [0.8, -0.6])  # z = 0, contributions |0.48| and |-0.48|
    np.testing.assert_allclose(p, [[0.25, 0.25], [0.25, 0.25]], atol=1e-15)


def test_oracle_all_features_tied_is_a_skip():
    model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, epsilon=0.01)
    skip = skip_probabilities(model, np.array([[0.5, 0.5, 0.5, 0.5]]), np.array([[1, -1, 1, -1.0]]))
    np.testing.assert_array_equal(skip[0, 0], [1.0, 1.0])
    skip = skip_probabilities(model, np.array([[0.5, 0.5, 0.5, 0.5]]), np.array([[1, -1, 1, -0.9]]))
    np.testing.assert_array_equal(skip[0, 0], [0.0, 0.0])


@pytest.mark.parametrize("beta", [1e4, 1e5, 1e6])
@pytest.mark.parametrize("kind", KINDS)
def test_large_beta_approaches_oracle(beta, kind):
    p = make_problem(7, 12, 4, 8)
    finite = ObservationModel("rich", beta_c=beta, beta_f=beta, feature_score=kind)
    oracle = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score=kind)
    got = np.exp(answer_log_probabilities(finite, p.hypotheses, p.delta_phi))
    checked = 0
    for h, theta in enumerate(p.hyp_lists()):
        for q, dphi in enumerate(p.delta_phi.tolist()):
            gaps = [abs(ref.dot(theta, dphi))]
            for c in (0, 1):
                s = sorted(ref.feature_scores(theta, dphi, kind, c), reverse=True)
                gaps.append(s[0] - s[1])
            if min(gaps) < 1e-2:  # a near-tie: the limit is approached only slowly
                continue
            checked += 1
            for (c, f), expected in ref.answer_probs(oracle, theta, dphi).items():
                assert got[h, q, c, f] == pytest.approx(expected, abs=1e-12)
    assert checked > 40


# ---------------------------------------------------------------- the update factor of eq. 2


def test_observation_log_likelihood_matches_loops(problem):
    rng = np.random.default_rng(5)
    for model in [
        ObservationModel("comparison", beta_c=2.5),
        ObservationModel("rich", beta_c=1.3, beta_f=2.2),
        ObservationModel("rich", beta_c=1.3, beta_f=2.2, feature_score="paper"),
        ObservationModel("rich", beta_c=1.3, beta_f=2.2, feature_score="signed", epsilon=0.1),
    ]:
        n = 12
        queries = rng.integers(0, len(problem.delta_phi), n)
        choices = rng.integers(0, 2, n)
        if model.is_rich:
            features = rng.integers(-1, problem.num_features, n)  # -1: skipped
            features[:2] = [NO_FEATURE, 0]
        else:
            features = np.full(n, NO_FEATURE)
        dphi = problem.delta_phi[queries]
        got = observation_log_likelihood(model, problem.hypotheses, dphi, choices, features)
        assert got.shape == (n, len(problem.hypotheses))
        for r in range(n):
            for h, theta in enumerate(problem.hyp_lists()):
                expected = ref.answer_log_likelihood(
                    model, theta, dphi[r].tolist(), int(choices[r]), int(features[r])
                )
                assert got[r, h] == pytest.approx(expected, abs=TOL)


def test_update_factors_are_gathered_from_the_kernel(problem, any_model):
    rng = np.random.default_rng(3)
    n = 10
    queries = rng.integers(0, len(problem.delta_phi), n)
    choices = rng.integers(0, 2, n)
    num_f = problem.num_features if any_model.is_rich else 0
    features = rng.integers(-1, num_f, n) if any_model.is_rich else np.full(n, NO_FEATURE)
    got = observation_log_likelihood(
        any_model, problem.hypotheses, problem.delta_phi[queries], choices, features
    )
    table = answer_table(any_model, problem.hypotheses[:, None], problem.delta_phi[None])
    for r in range(n):
        if features[r] == NO_FEATURE:
            expected = table.log_choice[:, queries[r], choices[r]]
        else:
            expected = table.log_answer[:, queries[r], choices[r], features[r]]
        np.testing.assert_array_equal(got[r], expected)


def test_skip_updates_with_comparison_only(problem):
    rich = ObservationModel("rich", beta_c=2.0, beta_f=3.0, epsilon=0.05)
    comparison = ObservationModel("comparison", beta_c=2.0)
    dphi = problem.delta_phi[:3]
    choices = np.array([0, 1, 1])
    skipped = np.full(3, NO_FEATURE)
    a = observation_log_likelihood(rich, problem.hypotheses, dphi, choices, skipped)
    b = observation_log_likelihood(comparison, problem.hypotheses, dphi, choices, skipped)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)


@pytest.mark.parametrize("lapse", [0.0, 1e-3])
@pytest.mark.parametrize("score", ["magnitude", "paper", "signed"])
def test_skip_likelihood_matches_loops(problem, score, lapse):
    """With skip_likelihood, every update factor is the brute-force P(c, f) P(skip | c)."""
    rng = np.random.default_rng(11)
    model = ObservationModel(
        "rich",
        beta_c=1.3,
        beta_f=0.6,
        feature_score=score,
        epsilon=0.08,
        skip_likelihood=True,
        skip_lapse=lapse,
    )
    n = 16
    queries = rng.integers(0, len(problem.delta_phi), n)
    choices = rng.integers(0, 2, n)
    features = rng.integers(-1, problem.num_features, n)
    features[:2] = [NO_FEATURE, 0]
    dphi = problem.delta_phi[queries]
    got = np.exp(observation_log_likelihood(model, problem.hypotheses, dphi, choices, features))
    zeros = ones = 0
    for r in range(n):
        for h, theta in enumerate(problem.hyp_lists()):
            expected = ref.skip_evidence_likelihood(
                model, theta, dphi[r].tolist(), int(choices[r]), int(features[r])
            )
            assert got[r, h] == pytest.approx(expected, rel=1e-12, abs=1e-300)
            plain = ref.answer_likelihood(
                model, theta, dphi[r].tolist(), int(choices[r]), int(features[r])
            )
            zeros += expected <= 2 * lapse * plain
            ones += expected > 2 * lapse * plain
    assert zeros > 0 and ones > 0, "the case must exercise both sides of the indicator"


def test_skip_likelihood_needs_epsilon_and_is_off_by_default():
    assert ObservationModel("rich", epsilon=0.1).skip_likelihood is False
    with pytest.raises(ValueError, match="needs its threshold: give epsilon"):
        ObservationModel("rich", skip_likelihood=True)
    with pytest.raises(TypeError, match="skip_likelihood must be True or False"):
        ObservationModel("rich", epsilon=0.1, skip_likelihood="yes")
    with pytest.raises(ValueError, match="skip_lapse must be in"):
        ObservationModel("rich", epsilon=0.1, skip_likelihood=True, skip_lapse=0.5)
    with pytest.raises(ValueError, match="only with skip_likelihood=True"):
        ObservationModel("rich", epsilon=0.1, skip_lapse=0.01)


def test_a_lapse_keeps_a_contradicted_belief_alive():
    """Every hypothesis contradicts the answer: exact eq. 8 raises, a lapse leaves it as it was."""
    hypotheses = np.array([[1.0, 0.0], [0.8, 0.6]])
    pool = np.array([[3.0, 0.0]])  # feature 0 stands out for both: neither would skip
    exact = ObservationModel("rich", beta_c=1.0, beta_f=2.0, epsilon=0.05, skip_likelihood=True)
    with pytest.raises(belief.ImpossibleObservationError):
        belief.replay(exact, hypotheses, pool, [0], [0], [NO_FEATURE])
    lapsed = dataclasses.replace(exact, skip_lapse=1e-6)
    comparison = ObservationModel("comparison", beta_c=1.0)
    np.testing.assert_allclose(
        belief.replay(lapsed, hypotheses, pool, [0], [0], [NO_FEATURE]),
        belief.replay(comparison, hypotheses, pool, [0], [0], [NO_FEATURE]),
        atol=1e-12,
    )


def test_skip_likelihood_keeps_the_truth_when_epsilons_agree_and_can_lose_it_otherwise():
    """A learner with the user's epsilon never zeroes the truth; a smaller epsilon can."""
    rng = np.random.default_rng(2)
    hypotheses = rng.normal(size=(300, 4))
    hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    pool = rng.normal(size=(400, 4)) * 0.05  # small differences: feature answers near uniform
    user = ObservationModel("rich", beta_c=5.0, beta_f=2.5, epsilon=0.066)
    same = dataclasses.replace(user, skip_likelihood=True)
    smaller = dataclasses.replace(same, epsilon=0.06)
    lost = 0
    for truth in range(20):
        choices, features = sample_answer(user, hypotheses[truth], pool, rng)
        kept = observation_log_likelihood(same, hypotheses, pool, choices, features)
        assert np.isfinite(kept[:, truth]).all()
        other = observation_log_likelihood(smaller, hypotheses, pool, choices, features)
        lost += not np.isfinite(other[:, truth]).all()
    assert lost > 0


# ---------------------------------------------------------------- sampling (simulated users)


def _empirical(model, theta, dphi, n, seed, batched=False):
    """Answer frequencies from n calls, or from one call for a batch of n users."""
    rng = np.random.default_rng(seed)
    if batched:
        choices, features = sample_answer(model, np.tile(theta, (n, 1)), np.array(dphi), rng)
        assert choices.shape == features.shape == (n,)
        answers = list(zip(choices.tolist(), features.tolist(), strict=True))
    else:
        answers = [sample_answer(model, np.array(theta), np.array(dphi), rng) for _ in range(n)]
    counts = {}
    for answer in answers:
        counts[answer] = counts.get(answer, 0) + 1
    return {a: k / n for a, k in counts.items()}


@pytest.mark.parametrize(
    "model",
    [
        ObservationModel("comparison", beta_c=1.0),
        ObservationModel("rich", beta_c=1.5, beta_f=2.0),
        ObservationModel("rich", beta_c=1.5, beta_f=2.0, feature_score="signed"),
        ObservationModel("rich", beta_c=1.5, beta_f=0.5, epsilon=0.1),
    ],
    ids=["comparison", "rich", "signed", "skip"],
)
@pytest.mark.parametrize("batched", [False, True], ids=["calls", "batch"])
def test_sample_answer_follows_the_model(model, batched):
    # Empirical frequencies within 5 standard errors of the brute-force probabilities.
    n = 3000
    theta = [0.6, -0.48, 0.64]
    for i, dphi in enumerate([[0.5, 0.4, 0.3], [0.1, 0.05, -0.1], [-3.0, 0.2, 0.1]]):
        if model.epsilon is None:
            expected = ref.answer_probs(model, theta, dphi)
        else:
            expected = ref.answer_probs_with_skip(model, theta, dphi)
        freq = _empirical(model, theta, dphi, n, seed=i, batched=batched)
        assert set(freq) <= {a for a, p in expected.items() if p > 0}
        for a, p in expected.items():
            se = math.sqrt(p * (1 - p) / n)
            assert abs(freq.get(a, 0.0) - p) <= 5 * se + 1e-3, (a, p, freq.get(a))


@pytest.mark.parametrize("name", ["comparison", "rich-signed", "rich-oracle-paper", "skip-signed"])
def test_a_batch_of_one_draws_what_one_call_draws(name):
    model = ALL_MODELS[name]
    p = make_problem(12, 6, 3, 9)
    for seed in range(5):
        for theta, dphi in zip(p.hypotheses, p.delta_phi, strict=False):
            single = sample_answer(model, theta, dphi, np.random.default_rng(seed))
            assert all(type(x) is int for x in single)
            batch = sample_answer(model, theta[None], dphi[None], np.random.default_rng(seed))
            assert [x.tolist() for x in batch] == [[single[0]], [single[1]]]


def test_batched_users_answer_their_own_queries():
    # One call for num_runs users, each with its own theta and query: an oracle answers each
    # with its own argmax, and the batch needs no Python loop.
    p = make_problem(13, 40, 4, 40)
    model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score="signed")
    choices, features = sample_answer(model, p.hypotheses, p.delta_phi, np.random.default_rng(0))
    assert choices.shape == features.shape == (40,)
    for r, (theta, dphi) in enumerate(zip(p.hyp_lists(), p.delta_phi.tolist(), strict=True)):
        assert choices[r] == (0 if ref.dot(theta, dphi) > 0 else 1)
        assert features[r] == ref.argmax_first(
            ref.feature_scores(theta, dphi, "signed", choices[r])
        )
    # theta broadcast against a batch of queries, and a batch of skips
    skip = ObservationModel("rich", beta_c=1.0, beta_f=0.5, epsilon=0.1)
    theta = np.array([0.6, -0.48, 0.64])
    small = np.array([[0.1, 0.05, -0.1]] * 5)  # every feature answer near uniform: skipped
    choices, features = sample_answer(skip, theta, small, np.random.default_rng(1))
    assert choices.shape == (5,) and features.tolist() == [NO_FEATURE] * 5


def test_skip_fixture_for_sampling_skips_sometimes():
    model = ObservationModel("rich", beta_c=1.5, beta_f=0.5, epsilon=0.1)
    theta = [0.6, -0.48, 0.64]
    assert ref.skips(model, theta, [0.1, 0.05, -0.1], 0)
    assert not ref.skips(model, theta, [-3.0, 0.2, 0.1], 0)


def test_oracle_sample_answer_is_the_argmax(problem):
    rng = np.random.default_rng(0)
    for kind in KINDS:
        model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score=kind)
        for theta in problem.hyp_lists():
            for dphi in problem.delta_phi.tolist():
                c, f = sample_answer(model, np.array(theta), np.array(dphi), rng)
                assert c == (0 if ref.dot(theta, dphi) > 0 else 1)
                scores = ref.feature_scores(theta, dphi, kind, c)
                assert f == ref.argmax_first(scores)


def test_oracle_sample_answer_breaks_ties_at_random():
    model = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf)
    freq = _empirical(model, [0.6, 0.8], [0.8, -0.6], 2000, seed=3)
    assert set(freq) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    for p in freq.values():
        assert abs(p - 0.25) < 0.05


def test_sample_answer_skips_exactly_when_eq8_says(skip_model):
    p = make_problem(11, 10, 3, 8)
    rng = np.random.default_rng(1)
    for theta in p.hyp_lists():
        for dphi in p.delta_phi.tolist():
            c, f = sample_answer(skip_model, np.array(theta), np.array(dphi), rng)
            assert (f == NO_FEATURE) == ref.skips(skip_model, theta, dphi, c)


# ---------------------------------------------------------------- properties


model_strategy = st.builds(
    ObservationModel,
    query=st.sampled_from(["comparison", "rich"]),
    beta_c=st.sampled_from(BETAS),
    beta_f=st.sampled_from(BETAS),
    feature_score=st.sampled_from(KINDS),
)


@settings(max_examples=40, deadline=None, database=None)
@given(
    model=model_strategy,
    seed=st.integers(0, 10_000),
    num_f=st.integers(2, 6),
    scale=st.sampled_from([1e-3, 0.1, 1.0, 30.0]),
    epsilon=st.sampled_from([None, 0.0, 0.05, 0.3]),
)
def test_answer_probabilities_sum_to_one(model, seed, num_f, scale, epsilon):
    p = make_problem(seed, 7, num_f, 5)
    dphi = p.delta_phi * scale
    table = np.exp(answer_log_probabilities(model, p.hypotheses, dphi))
    assert np.all(np.isfinite(table)) and np.all(table >= 0)
    np.testing.assert_allclose(table.sum(axis=(-2, -1)), 1.0, rtol=0, atol=1e-12)
    if model.is_rich:
        feature = np.exp(
            feature_log_probabilities(
                full_feature_scores(p.hypotheses, dphi, model.feature_score), model.beta_f
            )
        )
        np.testing.assert_allclose(feature.sum(axis=-1), 1.0, rtol=0, atol=1e-12)
    if model.is_rich and epsilon is not None:
        skip_model = ObservationModel(
            "rich", model.beta_c, model.beta_f, model.feature_score, epsilon=epsilon
        )
        skip = skip_probabilities(skip_model, p.hypotheses, dphi)
        with_skip = (table * (1 - skip)[..., None]).sum(axis=(-2, -1)) + (
            table.sum(axis=-1) * skip
        ).sum(axis=-1)
        np.testing.assert_allclose(with_skip, 1.0, rtol=0, atol=1e-12)
