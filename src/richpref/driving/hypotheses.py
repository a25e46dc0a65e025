"""Hypothesis sets over the seven driving weights.

The authors drew about 2000 weight vectors from the grid ``{±0.25, ±0.5, ±0.75, ±1}^7`` under
plausibility constraints and normalised them; ground truths are taken from the same set so
that P(theta_GT) is defined. Uniform samples on the sphere are offered too.
"""

from __future__ import annotations

import itertools
from typing import Literal

import numpy as np

from richpref.driving.world import FEATURE_NAMES

GRID_VALUES = (-1.0, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0)

HypothesisSet = Literal["grid", "sphere"]
"""The hypothesis sets: the authors' plausible grid or uniform on the sphere."""


def plausible(weights: np.ndarray) -> np.ndarray:
    """The authors' plausibility constraints on raw grid weights ``(..., 7)`` -> bool ``(...)``.

    theta_lanes >= 0.25, |theta_fences| < 1, theta_road >= 0.25, theta_cars <= -0.75,
    theta_reverse < 0 with |theta_reverse| <= 0.5.
    """
    i = {name: k for k, name in enumerate(FEATURE_NAMES)}
    w = np.asarray(weights)
    return (
        (w[..., i["lanes"]] >= 0.25)
        & (np.abs(w[..., i["fences"]]) < 1)
        & (w[..., i["road"]] >= 0.25)
        & (w[..., i["cars"]] <= -0.75)
        & (w[..., i["reverse"]] < 0)
        & (np.abs(w[..., i["reverse"]]) <= 0.5)
    )


def grid_hypotheses(num: int | None = 2000, *, seed: int = 0) -> np.ndarray:
    """Unit-norm hypotheses from the plausible grid, ``(num, 7)``.

    All plausible grid points are normalised and de-duplicated (points that are multiples of
    each other give the same direction); ``num`` of them are drawn without replacement (all of
    them when ``num`` is None), in a fixed order for a seed.

    Raises:
        ValueError: if more are asked for than exist.
    """
    grid = np.array(list(itertools.product(GRID_VALUES, repeat=len(FEATURE_NAMES))))
    grid = grid[plausible(grid)]
    unit = grid / np.linalg.norm(grid, axis=1, keepdims=True)
    unit = np.unique(np.round(unit, 12), axis=0)
    if num is None:
        return unit
    if num > unit.shape[0]:
        raise ValueError(f"only {unit.shape[0]} distinct plausible grid hypotheses; asked {num}.")
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(unit.shape[0], size=num, replace=False))
    return unit[chosen]


def sphere_hypotheses(num: int, num_features: int = 7, *, seed: int = 0) -> np.ndarray:
    """``num`` hypotheses uniform on the unit sphere, ``(num, num_features)``."""
    points = np.random.default_rng(seed).normal(size=(num, num_features))
    return points / np.linalg.norm(points, axis=1, keepdims=True)


HYPOTHESIS_SETS = {"grid": grid_hypotheses, "sphere": sphere_hypotheses}
"""Each :data:`HypothesisSet`'s sampler, called as ``sampler(num, seed=seed)``."""


def choose_ground_truths(num_hypotheses: int, num: int = 20, *, seed: int = 0) -> np.ndarray:
    """Indices of ``num`` distinct ground truths in a hypothesis set, sorted, ``(num,)``."""
    if num > num_hypotheses:
        raise ValueError(f"cannot choose {num} ground truths from {num_hypotheses} hypotheses.")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(num_hypotheses, size=num, replace=False))
