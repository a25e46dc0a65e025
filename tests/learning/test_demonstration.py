"""Demonstrations as Boltzmann choices among alternatives, against plain loops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.errors import ImpossibleObservationError
from richpref.learning import Learner, ObservationModel
from richpref.learning.demonstration import (
    choice_log_probabilities,
    demonstration_log_likelihood,
    demonstration_prior,
    sample_demonstration,
)

from .conftest import unit_rows


@pytest.fixture
def case():
    rng = np.random.default_rng(21)
    return unit_rows(rng, 9, 4), rng.normal(size=(5, 4))


def _loop_probability(theta, choices, chosen, beta) -> float:
    rewards = [sum(t * f for t, f in zip(theta, row, strict=True)) for row in choices]
    if math.isinf(beta):
        best = max(rewards)
        winners = [k for k, r in enumerate(rewards) if r >= best - 1e-12]
        return 1.0 / len(winners) if chosen in winners else 0.0
    weights = [math.exp(beta * r) for r in rewards]
    return weights[chosen] / sum(weights)


@pytest.mark.parametrize("beta", [0.0, 0.7, 3.0, math.inf])
def test_the_likelihood_matches_a_loop_and_sums_to_one(case, beta):
    hypotheses, choices = case
    table = choice_log_probabilities(hypotheses, choices, beta)
    for h, theta in enumerate(hypotheses.tolist()):
        for k in range(len(choices)):
            expected = _loop_probability(theta, choices.tolist(), k, beta)
            assert math.exp(table[h, k]) == pytest.approx(expected, abs=1e-12)
        assert np.exp(table[h]).sum() == pytest.approx(1.0, abs=1e-12)
    got = demonstration_log_likelihood(hypotheses, choices, 2, beta)
    np.testing.assert_array_equal(got, table[:, 2])


def test_large_beta_tends_to_the_oracle_and_zero_to_uniform(case):
    hypotheses, choices = case
    oracle = np.exp(choice_log_probabilities(hypotheses, choices, math.inf))
    sharp = np.exp(choice_log_probabilities(hypotheses, choices, 1e4))
    np.testing.assert_allclose(sharp, oracle, atol=1e-6)
    flat = np.exp(choice_log_probabilities(hypotheses, choices, 0.0))
    np.testing.assert_allclose(flat, 1 / len(choices))


def test_the_prior_is_the_product_of_the_likelihoods_in_any_order(case):
    hypotheses, choices = case
    rng = np.random.default_rng(4)
    demos = [(choices[rng.permutation(5)[:3]], int(rng.integers(3))) for _ in range(4)]
    prior = demonstration_prior(hypotheses, demos, beta=2.0)
    expected = np.ones(len(hypotheses))
    for h, theta in enumerate(hypotheses.tolist()):
        for alternatives, chosen in demos:
            expected[h] *= _loop_probability(theta, alternatives.tolist(), chosen, 2.0)
    np.testing.assert_allclose(prior, expected / expected.sum(), rtol=1e-10)
    np.testing.assert_allclose(demonstration_prior(hypotheses, demos[::-1], 2.0), prior)
    weighted = demonstration_prior(hypotheses, demos, 2.0, prior=np.arange(1.0, 10.0))
    np.testing.assert_allclose(
        weighted, prior * np.arange(1, 10) / (prior * np.arange(1, 10)).sum()
    )
    learner = Learner(hypotheses, rng.normal(size=(6, 4)), ObservationModel("rich"), prior=prior)
    np.testing.assert_allclose(learner.probabilities, prior, rtol=1e-12)


def test_contradicting_oracle_demonstrations_are_impossible():
    hypotheses = np.array([[1.0, 0.0], [0.0, 1.0]])
    choices = np.array([[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ImpossibleObservationError):
        demonstration_prior(hypotheses, [(choices, 0), (choices, 1)], beta=math.inf)


def test_a_simulated_demonstrator_chooses_by_the_same_rule(case):
    hypotheses, choices = case
    theta = hypotheses[0]
    counts = np.bincount(
        [sample_demonstration(theta, choices, 1.5, np.random.default_rng(k)) for k in range(3000)],
        minlength=len(choices),
    )
    expected = np.exp(choice_log_probabilities(theta[None], choices, 1.5)[0])
    np.testing.assert_allclose(counts / counts.sum(), expected, atol=0.03)
    best = int(np.argmax(choices @ theta))
    assert sample_demonstration(theta, choices, math.inf, np.random.default_rng(0)) == best


@pytest.mark.parametrize(
    ("choices", "chosen", "words"),
    [
        (np.ones((1, 4)), 0, "K >= 2"),
        (np.ones((3, 2)), 0, "(K, 4)"),
        (np.ones((3, 4)), 3, "index one of the 3"),
        (np.ones((3, 4)), True, "index one of the 3"),
    ],
)
def test_bad_input_is_refused_naming_it(case, choices, chosen, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        demonstration_log_likelihood(case[0], choices, chosen, 1.0)
    with pytest.raises(ValueError, match="beta"):
        demonstration_log_likelihood(case[0], case[1], 0, -1.0)
