"""Boundary checks for the learning core: clear errors that say what is wrong and how to fix it."""

from __future__ import annotations

import math
import numbers

import numpy as np

UNIT_NORM_TOL = 1e-6


def as_float_array(name: str, value: object, ndim: int) -> np.ndarray:
    """Converts ``value`` to a float64 array of rank ``ndim`` with finite entries.

    Args:
        name: the argument's name, used in error messages.
        value: anything ``np.asarray`` accepts.
        ndim: the required rank.

    Returns:
        A float64 array (a view when ``value`` already is one).

    Raises:
        ValueError: if the rank is wrong or an entry is NaN or infinite.
    """
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {array.shape}.")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"{name} contains NaN or infinity (first at index {tuple(bad)}).")
    return array


def check_hypotheses(hypotheses: object, name: str = "hypotheses") -> np.ndarray:
    """Validates a hypothesis set: shape ``(num_hypotheses, num_features)``, rows of unit norm.

    Args:
        hypotheses: the array.
        name: what the messages call it (``"particles"`` for a particle belief's).

    Raises:
        ValueError: naming the first offending row.
    """
    hypotheses = as_float_array(name, hypotheses, 2)
    if hypotheses.shape[0] == 0 or hypotheses.shape[1] == 0:
        raise ValueError(f"{name} must be non-empty, got shape {hypotheses.shape}.")
    norms = np.linalg.norm(hypotheses, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_NORM_TOL)
    if bad.size:
        raise ValueError(
            f"{name} must have unit norm; row {bad[0]} has norm {norms[bad[0]]:.6g} "
            f"({bad.size} rows in all). Divide each row by its norm first."
        )
    return hypotheses


def check_delta_phi(delta_phi: object, num_features: int, name: str = "delta_phi") -> np.ndarray:
    """Validates feature differences of shape ``(num_queries, num_features)``.

    Raises:
        ValueError: if the shape does not match ``num_features`` or an entry is not finite.
    """
    delta_phi = as_float_array(name, delta_phi, 2)
    if delta_phi.shape[1] != num_features:
        raise ValueError(
            f"{name} has {delta_phi.shape[1]} features per query but the hypotheses have "
            f"{num_features}; both must describe the same features."
        )
    if delta_phi.shape[0] == 0:
        raise ValueError(f"{name} must hold at least one query.")
    return delta_phi


def check_number(name: str, value: object, what: str = "a number") -> float:
    """A real number given as one (not a string, a boolean or None), as a float.

    Raises:
        ValueError: for anything else, naming it.
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be {what}, got {value!r}.")
    return float(value)


def check_beta(name: str, beta: float) -> float:
    """Validates a rationality coefficient: a number in [0, inf]."""
    beta = check_number(name, beta, "a number in [0, inf]")
    if math.isnan(beta) or beta < 0:
        raise ValueError(f"{name} must be in [0, inf] (use math.inf for an oracle), got {beta}.")
    return beta


def check_literal(name: str, value: object, options: tuple[str, ...]) -> str:
    """Validates a value of a ``Literal`` type: one of ``options``.

    Raises:
        ValueError: listing the valid values.
    """
    if not isinstance(value, str) or value not in options:
        valid = ", ".join(repr(option) for option in options)
        raise ValueError(f"{name} must be one of {valid}; got {value!r}.")
    return value


PROBABILITY_TOLERANCE = 1e-6
"""How far from 1 a belief's probabilities may sum (float32 tables round to about 1e-7)."""


def check_probabilities(name: str, value: object, num_hypotheses: int) -> np.ndarray:
    """A belief as probabilities: finite, >= 0, summing to 1 over the last axis.

    Args:
        name: the argument's name, for the message.
        value: shape ``(..., num_hypotheses)``.
        num_hypotheses: ``H``.

    Raises:
        ValueError: for another last axis, a negative or non-finite entry, or rows that do
            not sum to 1 (within :data:`PROBABILITY_TOLERANCE`): pass probabilities, e.g.
            ``learner.probabilities``, not a log belief or unnormalised weights.
    """
    probs = np.asarray(value, dtype=np.float64)
    if probs.ndim < 1 or probs.shape[-1] != num_hypotheses:
        raise ValueError(
            f"{name} must have shape (..., {num_hypotheses}), one entry per hypothesis; "
            f"got {probs.shape}."
        )
    if not np.all(np.isfinite(probs)) or np.any(probs < 0):
        raise ValueError(f"{name} must be finite and >= 0 (probabilities, not a log belief).")
    sums = probs.sum(axis=-1)
    if np.any(np.abs(sums - 1.0) > PROBABILITY_TOLERANCE):
        worst = float(sums.flat[np.argmax(np.abs(sums - 1.0))])
        raise ValueError(
            f"{name} must sum to 1 over the hypotheses, got a sum of {worst:.6g}: normalise "
            "the weights first (or pass learner.probabilities)."
        )
    return probs


def check_indices(name: str, value: object, size: int, shape: tuple[int, ...]) -> np.ndarray:
    """Validates an integer index array of a given shape with entries in ``[0, size)``."""
    array = np.asarray(value)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}.")
    if array.size and not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.isfinite(array)) or not np.all(np.equal(np.mod(array, 1), 0)):
            raise ValueError(f"{name} must hold integers, got {array!r}.")
        array = array.astype(np.int64)
    array = array.astype(np.int64, copy=False)
    bad = (array < 0) | (array >= size)
    if np.any(bad):
        raise ValueError(
            f"{name} must lie in [0, {size}); got {array[bad][0]} at position "
            f"{tuple(np.argwhere(bad)[0])}."
        )
    return array
