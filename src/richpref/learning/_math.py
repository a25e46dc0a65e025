"""Small numerical kernels shared by the learning core.

The kernels take an array module ``xp`` (``numpy`` by default): the same code computes in
float64 with NumPy and is traced by ``jax.jit`` (in float32) for the compiled streaming scorer.
"""

from __future__ import annotations

import contextlib

import numpy as np
from scipy.special import log_expit as scipy_log_expit


def as_float(x, xp=np):
    """``x`` as a float array of ``xp``: float64 for NumPy, the traced dtype (float32) for JAX."""
    return np.asarray(x, dtype=np.float64) if xp is np else xp.asarray(x)


def errstate(xp=np, **kwargs):
    """``np.errstate(**kwargs)`` for NumPy; nothing for other array modules (JAX never warns)."""
    return np.errstate(**kwargs) if xp is np else contextlib.nullcontext()


def log_expit(x, xp=np):
    """``log(sigmoid(x))``, stable: SciPy's for NumPy, ``-logaddexp(0, -x)`` for others."""
    return scipy_log_expit(x) if xp is np else -xp.logaddexp(0.0, -x)


def logsumexp(x: np.ndarray, axis: int = -1, keepdims: bool = False, xp=np) -> np.ndarray:
    """``log(sum(exp(x), axis))``, stable, with all ``-inf`` slices giving ``-inf``.

    The same result as ``scipy.special.logsumexp`` (to rounding) for real inputs, several
    times faster on the large tables built here because it skips scipy's general handling.

    Args:
        x: any shape.
        axis: the axis to reduce.
        keepdims: keep the reduced axis with size one.
        xp: the array module (``numpy``, or ``jax.numpy`` inside a compiled kernel).

    Returns:
        ``x``'s shape without ``axis`` (or with size one there).
    """
    x = as_float(x, xp)
    peak = xp.max(x, axis=axis, keepdims=True)
    peak = xp.where(xp.isfinite(peak), peak, 0.0)
    with errstate(xp, divide="ignore"):
        out = xp.log(xp.sum(xp.exp(x - peak), axis=axis, keepdims=True)) + peak
    return out if keepdims else xp.squeeze(out, axis=axis)
