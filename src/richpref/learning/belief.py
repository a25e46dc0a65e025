"""Exact Bayesian belief over a finite hypothesis set, kept in log space (paper eq. 2).

A belief is a float64 array of normalised log probabilities of shape
``(..., num_hypotheses)`` (``logsumexp`` over the last axis is 0); a leading batch axis
``num_runs`` holds many independent runs. Eliminated hypotheses (an oracle model) hold
``-inf``. Normalising after every update keeps the numbers in range however many answers come
in, with any beta.
"""

from __future__ import annotations

import numpy as np

from richpref.learning._math import logsumexp


class ImpossibleObservationError(ValueError):
    """Raised when an answer has zero likelihood under every hypothesis still in the belief."""


def uniform(num_hypotheses: int, num_runs: int | None = None) -> np.ndarray:
    """The uniform prior.

    Args:
        num_hypotheses: size of the hypothesis set.
        num_runs: if given, a batch of that many identical beliefs.

    Returns:
        Shape ``(num_hypotheses,)`` or ``(num_runs, num_hypotheses)``.
    """
    shape = (num_hypotheses,) if num_runs is None else (num_runs, num_hypotheses)
    return np.full(shape, -np.log(num_hypotheses))


def from_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """A log belief from (unnormalised) non-negative weights of shape ``(..., num_hypotheses)``.

    Raises:
        ValueError: if a weight is negative or not finite, or a row sums to zero.
    """
    probabilities = np.asarray(probabilities, dtype=np.float64)
    if not np.all(np.isfinite(probabilities)) or np.any(probabilities < 0):
        raise ValueError("prior weights must be finite and non-negative.")
    if np.any(probabilities.sum(axis=-1) <= 0):
        raise ValueError("prior weights must not all be zero.")
    with np.errstate(divide="ignore"):
        return normalize(np.log(probabilities))


def normalize(log_weights: np.ndarray) -> np.ndarray:
    """Normalises log weights of shape ``(..., num_hypotheses)`` so each row sums to one.

    Raises:
        ImpossibleObservationError: if a row has no finite entry.
    """
    total = logsumexp(log_weights, axis=-1, keepdims=True)
    if not np.all(np.isfinite(total)):
        rows = np.argwhere(~np.isfinite(total[..., 0]))
        raise ImpossibleObservationError(
            "every hypothesis has zero probability"
            + (f" in run {tuple(rows[0])}" if rows.size else "")
            + ": the answers contradict the observation model (for instance a noisy user "
            "answering a learner that models an oracle, beta = inf). Use a finite beta."
        )
    return log_weights - total


def update(log_belief: np.ndarray, log_likelihood: np.ndarray) -> np.ndarray:
    """Bayes' rule, eq. 2: b'(theta) ∝ b(theta) P(a | theta, q), in log space.

    Args:
        log_belief: shape ``(..., num_hypotheses)``.
        log_likelihood: log P(a | theta, q), same shape.

    Returns:
        The normalised posterior, same shape.
    """
    with np.errstate(invalid="ignore"):
        return normalize(log_belief + log_likelihood)


def probabilities(log_belief: np.ndarray) -> np.ndarray:
    """The belief as probabilities, same shape ``(..., num_hypotheses)``."""
    return np.exp(log_belief)


def map_index(log_belief: np.ndarray) -> np.ndarray:
    """Index of the most probable hypothesis (the first among ties), shape ``(...)``."""
    return np.argmax(log_belief, axis=-1)


def mean(log_belief: np.ndarray, hypotheses: np.ndarray) -> np.ndarray:
    """Posterior mean weight vector E_b[theta], shape ``(..., num_features)`` (not unit norm)."""
    return probabilities(log_belief) @ hypotheses


def entropy(log_belief: np.ndarray) -> np.ndarray:
    """Shannon entropy of the belief in nats, shape ``(...)``."""
    p = probabilities(log_belief)
    return -np.sum(np.where(p > 0, p * np.where(p > 0, log_belief, 0.0), 0.0), axis=-1)


def effective_sample_size(log_belief: np.ndarray) -> np.ndarray:
    """Effective number of hypotheses ``1 / sum_theta b(theta)^2``, shape ``(...)``."""
    return 1.0 / np.sum(probabilities(log_belief) ** 2, axis=-1)
