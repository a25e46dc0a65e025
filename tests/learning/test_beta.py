"""Maximum-likelihood beta, eqs. 11 and 12, by loops over a small grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import (
    NO_FEATURE,
    ObservationModel,
    estimate_beta_c,
    estimate_beta_f,
    sample_answer,
)
from richpref.learning.beta import DEFAULT_GRID

from . import reference as ref
from .conftest import unit_rows

GRID = np.array([0.0, 0.1, 0.5, 1.0, 1.7, 2.5, 4.0, 7.0, 12.0])


@pytest.fixture
def answers():
    """40 noisy rich answers (some skipped) from theta* with beta_c = 2, beta_f = 3."""
    rng = np.random.default_rng(31)
    reference = unit_rows(rng, 1, 4)[0]
    delta_phi = rng.normal(size=(40, 4))
    user = ObservationModel("rich", beta_c=2.0, beta_f=3.0)
    choices, features = [], []
    for i, dphi in enumerate(delta_phi):
        c, f = sample_answer(user, reference, dphi, rng)
        choices.append(c)
        features.append(NO_FEATURE if i % 5 == 0 else f)
    return delta_phi, np.array(choices), np.array(features), reference


def _first_argmax(values):
    return ref.argmax_first(values)


def test_beta_c_eq11(answers):
    delta_phi, choices, _, reference = answers
    assert 0 < choices.sum() < len(choices)  # some answers disagree with theta*
    est = estimate_beta_c(delta_phi, choices, reference, grid=GRID)
    curve = ref.beta_c_curve(delta_phi.tolist(), choices.tolist(), reference.tolist(), GRID)
    np.testing.assert_allclose(est.log_likelihood, curve, rtol=1e-12, atol=1e-9)
    assert est.beta == GRID[_first_argmax(curve)]
    np.testing.assert_array_equal(est.grid, GRID)
    assert 0 < est.beta < GRID[-1]  # an interior maximum: the test can tell grid points apart


def test_beta_c_eq11_literal_form(answers):
    # eq. 11 exactly as printed: log 1 / (1 + exp(-I_i beta theta*^T Phi_i)).
    delta_phi, choices, _, reference = answers
    est = estimate_beta_c(delta_phi, choices, reference, grid=GRID)
    for g, beta in enumerate(GRID.tolist()):
        total = 0.0
        for dphi, c in zip(delta_phi.tolist(), choices.tolist(), strict=True):
            sign = 1 if c == 0 else -1
            total += math.log(1.0 / (1.0 + math.exp(-sign * beta * ref.dot(reference, dphi))))
        assert est.log_likelihood[g] == pytest.approx(total, abs=1e-9)


def test_beta_f_eq12_literal_form(answers):
    # eq. 12 as printed, with the magnitude score |beta_f theta*_f phi_if|.
    delta_phi, choices, features, reference = answers
    beta_c = 2.5
    est = estimate_beta_f(delta_phi, choices, features, reference, beta_c, grid=GRID)
    theta = reference.tolist()
    for g, beta_f in enumerate(GRID.tolist()):
        total = 0.0
        for dphi, c, f in zip(delta_phi.tolist(), choices.tolist(), features.tolist(), strict=True):
            sign = 1 if c == 0 else -1
            denominator = 1.0 + math.exp(-sign * beta_c * ref.dot(theta, dphi))
            if f == NO_FEATURE:
                total += math.log(1.0 / denominator)
                continue
            numerator = math.exp(abs(beta_f * theta[f] * dphi[f]))
            normaliser = sum(
                math.exp(abs(beta_f * t * x)) for t, x in zip(theta, dphi, strict=True)
            )
            total += math.log(numerator / (denominator * normaliser))
        assert est.log_likelihood[g] == pytest.approx(total, abs=1e-9)
    assert est.beta == GRID[_first_argmax(est.log_likelihood.tolist())]


@pytest.mark.parametrize("kind", ["magnitude", "paper", "signed"])
def test_beta_f_eq12_all_scores(answers, kind):
    delta_phi, choices, features, reference = answers
    est = estimate_beta_f(
        delta_phi, choices, features, reference, 1.3, grid=GRID, feature_score=kind
    )
    curve = ref.beta_f_curve(
        delta_phi.tolist(),
        choices.tolist(),
        features.tolist(),
        reference.tolist(),
        1.3,
        GRID.tolist(),
        kind,
    )
    np.testing.assert_allclose(est.log_likelihood, curve, rtol=1e-12, atol=1e-9)
    assert est.beta == GRID[_first_argmax(curve)]


def test_beta_f_with_oracle_beta_c_and_a_tie():
    # beta_c = inf: consistent answers contribute log 1 = 0, an exact tie log 1/2.
    reference = np.array([0.6, 0.8, 0.0])
    delta_phi = np.array([[0.8, -0.6, 0.3], [1.0, 0.5, -0.2], [0.2, 1.0, 0.1]])
    assert abs(delta_phi[0] @ reference) < 1e-15  # a tie (up to rounding, e.g. with FMA)
    choices = np.array([1, 0, 0])
    features = np.array([2, 0, 1])
    est = estimate_beta_f(delta_phi, choices, features, reference, math.inf, grid=GRID)
    curve = ref.beta_f_curve(
        delta_phi.tolist(), choices.tolist(), features.tolist(), reference.tolist(), math.inf, GRID
    )
    np.testing.assert_allclose(est.log_likelihood, curve, rtol=1e-12, atol=1e-12)
    assert est.beta == GRID[_first_argmax(curve)]


def test_estimates_recover_the_simulated_betas():
    rng = np.random.default_rng(4)
    reference = unit_rows(rng, 1, 5)[0]
    delta_phi = rng.normal(size=(3000, 5))
    user = ObservationModel("rich", beta_c=2.0, beta_f=4.0)
    answers = [sample_answer(user, reference, d, rng) for d in delta_phi]
    choices = np.array([a[0] for a in answers])
    features = np.array([a[1] for a in answers])
    grid = np.round(np.arange(1, 201) * 0.05, 2)
    beta_c = estimate_beta_c(delta_phi, choices, reference, grid=grid).beta
    beta_f = estimate_beta_f(delta_phi, choices, features, reference, beta_c, grid=grid).beta
    assert 1.6 < beta_c < 2.5
    assert 3.2 < beta_f < 5.0


def test_all_consistent_answers_give_the_largest_grid_value():
    rng = np.random.default_rng(0)
    reference = unit_rows(rng, 1, 3)[0]
    delta_phi = rng.normal(size=(10, 3))
    choices = np.where(delta_phi @ reference > 0, 0, 1)
    assert estimate_beta_c(delta_phi, choices, reference, grid=GRID).beta == GRID[-1]


def test_flat_likelihood_gives_the_first_grid_value():
    # Every query orthogonal to theta*: the comparison curve is N log 1/2 for every beta_c;
    # with every feature skipped the beta_f curve is flat too. The first maximiser is returned.
    reference = np.array([0.6, 0.8, 0.0])
    delta_phi = np.array([[0.8, -0.6, 0.3], [-0.4, 0.3, 1.0], [0.0, 0.0, 2.0]])
    choices = np.array([0, 1, 1])
    grid = np.array([0.5, 3.0, 1.0])
    est = estimate_beta_c(delta_phi, choices, reference, grid=grid)
    np.testing.assert_allclose(est.log_likelihood, 3 * math.log(0.5), rtol=0, atol=1e-12)
    assert est.beta == 0.5
    est = estimate_beta_f(delta_phi, choices, np.full(3, NO_FEATURE), reference, 2.0, grid=grid)
    assert est.beta == 0.5


def test_default_grid():
    assert DEFAULT_GRID.size == 10_000
    assert DEFAULT_GRID[0] == 0.01 and DEFAULT_GRID[-1] == 100.0
    np.testing.assert_allclose(np.diff(DEFAULT_GRID), 0.01, atol=1e-9)


# ---------------------------------------------------------------- errors


def test_beta_estimates_reject_bad_input(answers):
    delta_phi, choices, features, reference = answers
    with pytest.raises(ValueError, match="grid"):
        estimate_beta_c(delta_phi, choices, reference, grid=np.array([-1.0, 1.0]))
    with pytest.raises(ValueError, match="grid"):
        estimate_beta_c(delta_phi, choices, reference, grid=np.array([]))
    with pytest.raises(ValueError, match="NaN"):
        estimate_beta_c(delta_phi, choices, reference, grid=np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="choices must have shape"):
        estimate_beta_c(delta_phi, choices[:-1], reference, grid=GRID)
    with pytest.raises(ValueError, match=r"choices must lie in \[0, 2\)"):
        estimate_beta_c(delta_phi, np.full(len(choices), 2), reference, grid=GRID)
    with pytest.raises(ValueError, match="features but reference has"):
        estimate_beta_c(delta_phi[:, :3], choices, reference, grid=GRID)
    bad = delta_phi.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        estimate_beta_c(bad, choices, reference, grid=GRID)
    with pytest.raises(ValueError, match="beta_c must be in"):
        estimate_beta_f(delta_phi, choices, features, reference, -1.0, grid=GRID)
    with pytest.raises(ValueError, match="features must have shape"):
        estimate_beta_f(delta_phi, choices, features[:-1], reference, 1.0, grid=GRID)
    for value in (4, -2):
        bad_f = features.copy()
        bad_f[3] = value
        with pytest.raises(ValueError, match=r"features must be in \[0, 4\)"):
            estimate_beta_f(delta_phi, choices, bad_f, reference, 1.0, grid=GRID)
    for value in (np.nan, 1.5):
        bad_f = features.astype(float)
        bad_f[3] = value
        with pytest.raises(ValueError, match=r"features must be in \[0, 4\)"):
            estimate_beta_f(delta_phi, choices, bad_f, reference, 1.0, grid=GRID)
