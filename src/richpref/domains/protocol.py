"""The domain protocol: what a domain provides, and what richpref builds from it.

A *domain* is anything whose trajectories can be simulated and described by features: the
driving world, a Gymnasium environment, a robot arm. It provides (:class:`TrajectorySource`):

* **situations**: the environments or start states a query is asked in, drawn from a seed
  (``situations(num, seed)`` -> ``(num,)`` integer ids; for a Gymnasium environment, the
  ``reset`` seeds);
* **trajectories**: ``rollout(situation, actions)`` -> :class:`Trajectory`, for an open-loop
  action sequence ``(T, action_dim)`` within ``action_low``/``action_high``;
* **features**: ``features(trajectory)`` -> Phi ``(d,)``, with ``feature_names`` and
  plain-language ``feature_descriptions`` (what a study participant reads);
* **a renderer**: ``frames(situation, actions)`` -> ``(T + 1, height, width, 3)`` uint8 images
  (optional: ``None`` when the domain cannot draw);
* **a distance** between two trajectories of one situation, ``distance(a, b)`` -> float, in
  the domain's own units: the study shows a query only when its two trajectories are at
  least a threshold apart (the driving domain's perceptibility criterion generalised).

From it, :func:`richpref.domains.build.build_feature_domain` builds what the learning core
and the experiments need (:class:`~richpref.domains.Domain`): per-feature scales
(the spread of Phi over random action sequences), hypotheses on the unit sphere and ground
truths among them, a few "plausible" rewards whose optimal trajectories (by the cross-entropy
method, :func:`~richpref.domains.build.cem_optimize`, seeded) in the training situations make
up the query pool (each pair once, negligible differences dropped, each difference divided by
its norm), and regret tables (every hypothesis' optimal trajectory in every test situation, by
the same optimiser). Rewards are linear in the scaled features: ``theta . Phi / scale``.

Implementations: the driving world (:class:`richpref.driving.source.DrivingSource`, whose
features of the pool's own controls are the pool's; it keeps its own builder) and any
Gymnasium environment with a feature set
(:class:`~richpref.domains.gymnasium_source.GymnasiumSource`).

Shapes: ``T`` is the source's ``horizon``, ``d`` its number of features.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """One recorded trajectory.

    Attributes:
        observations: ``(T + 1, obs_dim)``, the start first.
        actions: ``(T, action_dim)``.
        rewards: the environment's own rewards, ``(T,)`` (not used by richpref's rewards).
        infos: one dict per step (whatever the environment reports), length ``T``.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    infos: tuple[dict, ...] = field(default=())


@runtime_checkable
class TrajectorySource(Protocol):
    """What a domain provides (module docstring).

    Attributes:
        name: a short identifier, e.g. ``"gymnasium:Pendulum-v1"``.
        feature_names: ``(d,)`` identifiers.
        feature_descriptions: ``name -> plain-language description``.
        horizon: ``T``, actions per trajectory.
        action_low: ``(action_dim,)`` lower bounds of an action.
        action_high: ``(action_dim,)`` upper bounds.
    """

    name: str
    feature_names: tuple[str, ...]
    feature_descriptions: dict[str, str]
    horizon: int
    action_low: np.ndarray
    action_high: np.ndarray

    def situations(self, num: int, seed: int) -> np.ndarray:
        """``num`` situation ids drawn from ``seed``, ``(num,)`` int64."""

    def rollout(self, situation: int, actions: np.ndarray) -> Trajectory:
        """The trajectory of ``actions`` ``(T, action_dim)`` from ``situation``."""

    def features(self, trajectory: Trajectory) -> np.ndarray:
        """Phi of a trajectory, ``(d,)``."""

    def frames(self, situation: int, actions: np.ndarray) -> np.ndarray | None:
        """Images of the trajectory, ``(T + 1, height, width, 3)`` uint8, or ``None``."""

    def distance(self, a: Trajectory, b: Trajectory) -> float:
        """How different two trajectories of one situation look, in the domain's units."""


def check_source(source: object) -> TrajectorySource:
    """Validates that ``source`` provides the protocol, with consistent shapes.

    Raises:
        TypeError: naming the first missing attribute or method.
        ValueError: for inconsistent names, bounds or horizon.
    """
    for name in (
        "name",
        "feature_names",
        "feature_descriptions",
        "horizon",
        "action_low",
        "action_high",
    ):
        if not hasattr(source, name):
            raise TypeError(f"a domain must have {name!r} (see richpref.domains.protocol).")
    for name in ("situations", "rollout", "features", "frames", "distance"):
        if not callable(getattr(source, name, None)):
            raise TypeError(
                f"a domain must have a method {name}() (see richpref.domains.protocol)."
            )
    names = tuple(source.feature_names)
    if len(names) < 1 or len(set(names)) != len(names):
        raise ValueError(f"feature_names must be distinct and non-empty, got {names}.")
    missing = [n for n in names if n not in source.feature_descriptions]
    if missing:
        raise ValueError(f"feature_descriptions lacks {', '.join(missing)}.")
    if int(source.horizon) != source.horizon or source.horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {source.horizon!r}.")
    low, high = np.asarray(source.action_low), np.asarray(source.action_high)
    if low.shape != high.shape or low.ndim != 1 or not np.all(low < high):
        raise ValueError("action_low and action_high must be (action_dim,) with low < high.")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(
            "action bounds must be finite (an unbounded action space cannot be sampled)."
        )
    return source
