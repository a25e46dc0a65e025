"""Small numerical kernels shared by the learning core."""

from __future__ import annotations

import numpy as np


def logsumexp(x: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """``log(sum(exp(x), axis))``, stable, with all ``-inf`` slices giving ``-inf``.

    The same result as ``scipy.special.logsumexp`` (to rounding) for real inputs, several
    times faster on the large tables built here because it skips scipy's general handling.

    Args:
        x: any shape.
        axis: the axis to reduce.
        keepdims: keep the reduced axis with size one.

    Returns:
        ``x``'s shape without ``axis`` (or with size one there).
    """
    x = np.asarray(x, dtype=np.float64)
    peak = np.max(x, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - peak), axis=axis, keepdims=True)) + peak
    return out if keepdims else np.squeeze(out, axis=axis)
