"""Maximum-likelihood estimates of the rationality coefficients (paper eqs. 11 and 12).

Given recorded answers and a reference weight vector theta* (the user's estimated reward),
beta_c is found first by a grid search over the comparison log-likelihood (eq. 11), then beta_f
given beta_c over the rich log-likelihood (eq. 12), as the paper "decoupled" them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import log_expit

from richpref.learning._math import logsumexp
from richpref.learning._validation import as_float_array, check_beta, check_indices
from richpref.learning.observation import (
    CHOICE_A,
    NO_FEATURE,
    FeatureScore,
    comparison_log_probabilities,
    feature_scores,
)

DEFAULT_GRID = np.round(np.arange(1, 10001) * 0.01, 2)
"""10,000 values of beta: 0.01, 0.02, ..., 100 (the authors searched 0.1 to 100)."""


@dataclass(frozen=True)
class BetaEstimate:
    """The result of a grid search.

    Attributes:
        beta: the maximiser (the first, if several grid values tie).
        grid: the values searched, shape ``(num_grid,)``.
        log_likelihood: the log-likelihood at each grid value, shape ``(num_grid,)``.
    """

    beta: float
    grid: np.ndarray
    log_likelihood: np.ndarray


def _check_grid(grid: np.ndarray) -> np.ndarray:
    grid = as_float_array("grid", grid, 1)
    if grid.size == 0 or np.any(grid < 0):
        raise ValueError("grid must be a non-empty list of values >= 0.")
    return grid


def _check_answers(delta_phi, choices, reference):
    reference = as_float_array("reference", reference, 1)
    delta_phi = as_float_array("delta_phi", delta_phi, 2)
    if delta_phi.shape[1] != reference.size:
        raise ValueError(
            f"delta_phi has {delta_phi.shape[1]} features but reference has {reference.size}."
        )
    choices = check_indices("choices", choices, 2, (delta_phi.shape[0],))
    return delta_phi, choices, reference


def comparison_log_likelihood_curve(
    delta_phi: np.ndarray, choices: np.ndarray, reference: np.ndarray, grid: np.ndarray
) -> np.ndarray:
    """Eq. 11's objective ``sum_i log sigmoid(I_i beta theta* . delta_phi_i)`` on a grid.

    Args:
        delta_phi: the asked queries, shape ``(num_answers, num_features)``.
        choices: shape ``(num_answers,)``; ``I_i = +1`` for :data:`CHOICE_A`, ``-1`` for B.
        reference: theta*, shape ``(num_features,)``.
        grid: beta values, shape ``(num_grid,)``.

    Returns:
        Shape ``(num_grid,)``.
    """
    sign = np.where(choices == CHOICE_A, 1.0, -1.0)
    margin = sign * (delta_phi @ reference)  # (N,)
    return log_expit(grid[:, None] * margin[None, :]).sum(axis=1)


def estimate_beta_c(
    delta_phi: np.ndarray,
    choices: np.ndarray,
    reference: np.ndarray,
    grid: np.ndarray = DEFAULT_GRID,
) -> BetaEstimate:
    """The comparison rationality beta_c by maximum likelihood, eq. 11.

    Args:
        delta_phi: the asked queries, shape ``(num_answers, num_features)``.
        choices: the answers, shape ``(num_answers,)``.
        reference: theta*, shape ``(num_features,)``.
        grid: the values searched, shape ``(num_grid,)``.

    Returns:
        The estimate and its log-likelihood curve. If every answer agrees with theta*, the
        likelihood grows with beta and the estimate is the grid's largest value.
    """
    delta_phi, choices, reference = _check_answers(delta_phi, choices, reference)
    grid = _check_grid(grid)
    curve = comparison_log_likelihood_curve(delta_phi, choices, reference, grid)
    return BetaEstimate(float(grid[np.argmax(curve)]), grid, curve)


def estimate_beta_f(
    delta_phi: np.ndarray,
    choices: np.ndarray,
    features: np.ndarray,
    reference: np.ndarray,
    beta_c: float,
    grid: np.ndarray = DEFAULT_GRID,
    feature_score: FeatureScore = "magnitude",
) -> BetaEstimate:
    """The feature rationality beta_f given beta_c by maximum likelihood, eq. 12.

    The log-likelihood is that of the rich answers, ``log P(c | beta_c) + log P(f | beta_f)``;
    answers without a feature (skips) contribute their comparison term only. The paper prints
    eq. 12 with the magnitude score ``|beta_f theta*_f phi_if|``; other scores are accepted.

    Args:
        delta_phi: shape ``(num_answers, num_features)``.
        choices: shape ``(num_answers,)``.
        features: shape ``(num_answers,)``, feature indices or :data:`NO_FEATURE`.
        reference: theta*, shape ``(num_features,)``.
        beta_c: the comparison rationality (from :func:`estimate_beta_c`).
        grid: beta_f values, shape ``(num_grid,)``.
        feature_score: the score of eq. 4.

    Returns:
        The estimate and the rich log-likelihood curve over ``grid``.
    """
    delta_phi, choices, reference = _check_answers(delta_phi, choices, reference)
    beta_c = check_beta("beta_c", beta_c)
    grid = _check_grid(grid)
    features = np.asarray(features, dtype=np.float64)
    if features.shape != choices.shape:
        raise ValueError(f"features must have shape {choices.shape}, got {features.shape}.")
    num_features = reference.size
    bad = (features != np.round(features)) | (features < NO_FEATURE) | (features >= num_features)
    if np.any(bad):  # NaN is caught by the first test
        raise ValueError(
            f"features must be in [0, {num_features}) or NO_FEATURE (-1); got {features}."
        )
    features = features.astype(np.int64)
    # log P(c_i | beta_c) summed; comparison_log_probabilities handles beta_c = inf exactly
    # (an oracle: 0 for consistent answers, log 1/2 at ties) where beta * 0 would be NaN.
    margin = np.where(choices == CHOICE_A, 1.0, -1.0) * (delta_phi @ reference)
    comparison = float(comparison_log_probabilities(margin, beta_c)[:, CHOICE_A].sum())
    answered = np.flatnonzero(features != NO_FEATURE)
    scores = feature_scores(reference, delta_phi[answered], feature_score)  # (n, 1 or 2, d)
    scores = np.broadcast_to(scores, (answered.size, 2, num_features))
    scores = scores[np.arange(answered.size), choices[answered]]  # (n, d)
    picked = np.empty(grid.size)
    step = max(1, 2**22 // max(1, scores.size))  # bound the (grid, n, d) temporaries
    for start in range(0, grid.size, step):
        logits = grid[start : start + step, None, None] * scores[None]  # (g, n, d)
        log_p = logits - logsumexp(logits, axis=-1, keepdims=True)
        picked[start : start + step] = log_p[:, np.arange(answered.size), features[answered]].sum(1)
    curve = comparison + picked
    return BetaEstimate(float(grid[np.argmax(curve)]), grid, curve)
