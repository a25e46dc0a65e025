"""Any Gymnasium environment as a richpref domain, with a feature function of its trajectories.

:class:`GymnasiumSource` follows :class:`~richpref.domains.protocol.TrajectorySource`: a
situation is a ``reset`` seed, a trajectory is an open-loop action sequence rolled out from
it and recorded (observations, actions, rewards, infos), Phi is a user's
:class:`FeatureSet` of that record, frames are the environment's own ``rgb_array`` renders,
and the distance between two trajectories is the largest distance between their
observations at one time step. Environments must have a bounded ``Box`` action space.

The recorded actions are the ones applied, clipped to the action space. A trajectory that
terminates early (a goal reached, a fall) keeps its last observation for the remaining steps,
with reward 0 and zero actions recorded (none is applied): every trajectory has the same
horizon, so features stay comparable; a feature that should count only the steps before the
end can find it in ``infos`` (each remaining step's info is ``{"terminated": True}``).

Gymnasium is an optional extra: ``pip install 'richpref[gymnasium]'``.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from richpref.domains.protocol import Trajectory
from richpref.errors import MissingExtraError
from richpref.extras import require

EXTRA = "pip install 'richpref[gymnasium]'"
"""How to install what this module needs."""


@dataclass(frozen=True)
class FeatureSet:
    """A feature function of recorded trajectories, with its features' names and meanings.

    Attributes:
        names: ``(d,)`` identifiers.
        descriptions: ``name -> plain-language description`` (shown to study participants).
        function: ``function(trajectory) -> (d,)``.
        spec: where it is importable from, ``"module:attribute"``: what an artifact records to
            rebuild it (set by :func:`load_feature_set`; None: the domain cannot be saved).
    """

    names: tuple[str, ...]
    descriptions: dict[str, str]
    function: Callable[[Trajectory], np.ndarray]
    spec: str | None = None

    def __call__(self, trajectory: Trajectory) -> np.ndarray:
        """Phi of ``trajectory``, ``(d,)`` float64.

        Raises:
            ValueError: when the function returns another shape or a non-finite value.
        """
        phi = np.asarray(self.function(trajectory), dtype=np.float64)
        if phi.shape != (len(self.names),):
            raise ValueError(
                f"the feature function returned shape {phi.shape}; its FeatureSet names "
                f"{len(self.names)} features."
            )
        if not np.all(np.isfinite(phi)):
            raise ValueError(f"the feature function returned a non-finite value: {phi}.")
        return phi


def load_feature_set(spec: str) -> FeatureSet:
    """The :class:`FeatureSet` named ``"module:attribute"`` (e.g. the CLI's ``--features``).

    Raises:
        ValueError: for a malformed spec, a missing module or attribute, or an attribute
            that is not a FeatureSet.
    """
    module_name, sep, attribute = str(spec).partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"features must be given as module:attribute, got {spec!r}.")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"cannot import {module_name!r} for the features: {error}.") from None
    value = getattr(module, attribute, None)
    if not isinstance(value, FeatureSet):
        raise ValueError(
            f"{spec} must be a richpref.domains.FeatureSet (names, descriptions, function), "
            f"got {type(value).__name__}."
        )
    return value if value.spec == spec else dataclasses.replace(value, spec=spec)


def _gymnasium():
    require("gymnasium", "the Gymnasium adapter (richpref.domains.GymnasiumSource)")
    return importlib.import_module("gymnasium")


class GymnasiumSource:
    """A Gymnasium environment as a domain (module docstring).

    Args:
        env_id: a registered environment id, e.g. ``"Pendulum-v1"``.
        features: the feature function with its names and descriptions.
        horizon: actions per trajectory; at most the environment's episode limit.
        make_kwargs: further arguments of ``gymnasium.make``.

    Raises:
        MissingExtraError: when Gymnasium, or the package an environment needs (MuJoCo), is
            not installed (naming the extra).
        ValueError: for an unknown id, an action space that is not a bounded ``Box``, or a
            horizon beyond the episode limit.
    """

    def __init__(
        self,
        env_id: str,
        features: FeatureSet,
        *,
        horizon: int,
        make_kwargs: dict | None = None,
    ) -> None:
        gym = _gymnasium()
        self.env_id = env_id
        self.make_kwargs = dict(make_kwargs or {})
        try:
            self.env = gym.make(env_id, **self.make_kwargs)
        except gym.error.DependencyNotInstalled as error:
            raise MissingExtraError(
                f"{env_id} needs a package that is not installed ({error}); richpref's extras: "
                f"{EXTRA} (classic control), pip install 'richpref[mujoco]' (MuJoCo tasks)."
            ) from None
        except gym.error.Error as error:
            raise ValueError(f"gymnasium cannot make {env_id!r}: {error}") from None
        space = self.env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape is None or len(space.shape) != 1:
            raise ValueError(f"{env_id}: the action space must be a 1-D Box, got {space}.")
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"{env_id}: the action space must be bounded, got {space}.")
        limit = getattr(self.env.spec, "max_episode_steps", None)
        if int(horizon) != horizon or horizon < 1 or (limit is not None and horizon > limit):
            raise ValueError(
                f"horizon must be a positive integer up to {env_id}'s episode limit ({limit}), "
                f"got {horizon!r}."
            )
        self.name = f"gymnasium:{env_id}"
        self.feature_set = features
        self.feature_names = tuple(features.names)
        self.feature_descriptions = dict(features.descriptions)
        self.horizon = int(horizon)
        self.action_low = np.asarray(space.low, np.float64)
        self.action_high = np.asarray(space.high, np.float64)
        self._render_env = None

    def situations(self, num: int, seed: int) -> np.ndarray:
        """``num`` reset seeds drawn from ``seed``, ``(num,)`` int64."""
        return np.random.default_rng(seed).integers(0, 2**31 - 1, size=num, dtype=np.int64)

    def _run(self, env, situation: int, actions: np.ndarray, render: bool):
        actions = np.asarray(actions, np.float64)
        if actions.shape != (self.horizon, self.action_low.size):
            raise ValueError(
                f"actions must have shape ({self.horizon}, {self.action_low.size}), "
                f"got {actions.shape}."
            )
        observation, _ = env.reset(seed=int(situation))
        observations, rewards, infos = [np.asarray(observation, np.float64)], [], []
        frames = [env.render()] if render else []
        done = False
        applied = np.zeros_like(actions)
        for t, action in enumerate(actions):
            if not done:
                applied[t] = np.clip(action, self.action_low, self.action_high)
                step = env.step(applied[t].astype(env.action_space.dtype))
                observation, reward, terminated, truncated, info = step
                done = bool(terminated or truncated)
                infos.append(dict(info))
                rewards.append(float(reward))
                if render:
                    frames.append(env.render())
            else:
                infos.append({"terminated": True})
                rewards.append(0.0)
                if render:
                    frames.append(frames[-1])
            observations.append(np.asarray(observation, np.float64))
        trajectory = Trajectory(np.array(observations), applied, np.array(rewards), tuple(infos))
        return trajectory, frames

    def rollout(self, situation: int, actions: np.ndarray) -> Trajectory:
        """The recorded trajectory of ``actions`` ``(T, A)`` from the reset seed ``situation``."""
        return self._run(self.env, situation, actions, render=False)[0]

    def features(self, trajectory: Trajectory) -> np.ndarray:
        """Phi of a trajectory, ``(d,)``."""
        return self.feature_set(trajectory)

    def frames(self, situation: int, actions: np.ndarray) -> np.ndarray:
        """The environment's ``rgb_array`` frames of a trajectory, ``(T + 1, h, w, 3)`` uint8."""
        if self._render_env is None:
            gym = _gymnasium()
            kwargs = {k: v for k, v in self.make_kwargs.items() if k != "render_mode"}
            self._render_env = gym.make(self.env_id, render_mode="rgb_array", **kwargs)
        frames = self._run(self._render_env, situation, actions, render=True)[1]
        return np.asarray(np.stack(frames), dtype=np.uint8)

    def distance(self, a: Trajectory, b: Trajectory) -> float:
        """The largest Euclidean distance between the two observations at one time step."""
        return float(np.linalg.norm(a.observations - b.observations, axis=1).max())

    def __getstate__(self) -> dict:
        # Environments need not pickle (process executors send domains to workers): the
        # source is rebuilt from its id and arguments.
        return {
            "env_id": self.env_id,
            "features": self.feature_set,
            "horizon": self.horizon,
            "make_kwargs": self.make_kwargs,
        }

    def __setstate__(self, state: dict) -> None:
        self.__init__(
            state["env_id"],
            state["features"],
            horizon=state["horizon"],
            make_kwargs=state["make_kwargs"],
        )
