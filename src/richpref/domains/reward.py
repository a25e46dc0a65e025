"""The learned reward as a Gymnasium environment's reward: what a policy is trained on.

A richpref reward is ``theta . Phi(trajectory) / scale``: a function of a whole trajectory,
through the domain's :class:`~richpref.domains.gymnasium_source.FeatureSet`, which need not
be a sum over steps. :class:`LearnedReward` hands it to a reinforcement learner step by step
without changing it: the reward of step ``t`` is the change it makes to the reward of the
trajectory so far,

    r_t = theta . (Phi(tau_{<=t}) - Phi(tau_{<=t-1})) / scale,    Phi(tau_{<=0}) := 0,

so an episode's (undiscounted) return is exactly the reward of its trajectory, as the source
records it: with a horizon of ``source.horizon`` steps, and a trajectory that ends early
padded as :class:`~richpref.domains.gymnasium_source.GymnasiumSource` pads it (its last
observation kept, zero actions). Which ``theta``: :func:`reward_weights` gives a belief's
posterior mean, its MAP or a posterior sample.

Computing ``Phi`` of every prefix costs ``O(t)`` at step ``t`` (``O(T^2)`` per episode),
which for the horizons richpref's domains use (tens to a few hundred steps) is small next to
the environment's own step.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from richpref.domains.gymnasium_source import GymnasiumSource, _gymnasium
from richpref.domains.protocol import Trajectory
from richpref.learning import belief as belief_lib

Estimate = Literal["mean", "map", "sample"]
ESTIMATES = ("mean", "map", "sample")


def reward_weights(
    log_belief: np.ndarray,
    hypotheses: np.ndarray,
    estimate: Estimate = "mean",
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """One reward's weights from a belief over hypotheses.

    Args:
        log_belief: ``(H,)`` log-probabilities (a learner's ``log_belief`` for one run).
        hypotheses: ``(H, d)`` unit weight vectors.
        estimate: ``"mean"``: the posterior mean, scaled to unit norm (a reward's scale does
            not change which trajectory is best); ``"map"``: the most probable hypothesis;
            ``"sample"``: a hypothesis drawn from the belief with ``rng``.
        rng: the random stream of ``"sample"`` (required there).

    Returns:
        ``(d,)`` float64 weights of unit norm.

    Raises:
        ValueError: for shapes that do not match, an unknown ``estimate``, ``"sample"``
            without ``rng``, or a posterior mean of zero (a belief symmetric about the
            origin has no mean direction: take the MAP or a sample).
    """
    log_belief = np.asarray(log_belief, np.float64)
    hypotheses = np.asarray(hypotheses, np.float64)
    if log_belief.ndim != 1 or hypotheses.ndim != 2 or hypotheses.shape[0] != log_belief.size:
        raise ValueError(
            f"log_belief must be (H,) and hypotheses (H, d) for the same H, got "
            f"{log_belief.shape} and {hypotheses.shape}."
        )
    if estimate == "map":
        return hypotheses[int(belief_lib.map_index(log_belief))]
    if estimate == "sample":
        if rng is None:
            raise ValueError('estimate="sample" draws from the belief: pass rng.')
        probabilities = belief_lib.probabilities(log_belief)
        return hypotheses[int(rng.choice(hypotheses.shape[0], p=probabilities))]
    if estimate != "mean":
        raise ValueError(f"estimate must be one of {ESTIMATES}, got {estimate!r}.")
    mean = belief_lib.mean(log_belief, hypotheses)
    norm = float(np.linalg.norm(mean))
    if norm < 1e-12:
        raise ValueError(
            "the posterior mean is zero (a belief symmetric about the origin): take "
            'estimate="map" or "sample".'
        )
    return mean / norm


def _prefix(observations, actions, infos) -> Trajectory:
    """The trajectory recorded so far, as :class:`GymnasiumSource` records it."""
    return Trajectory(
        np.array(observations, np.float64),
        np.array(actions, np.float64).reshape(len(actions), -1),
        np.zeros(len(actions)),
        tuple(infos),
    )


def _padded(trajectory: Trajectory, horizon: int) -> Trajectory:
    """``trajectory`` padded to ``horizon`` steps as the source pads an early end."""
    missing = horizon - trajectory.actions.shape[0]
    if missing <= 0:
        return trajectory
    last = np.repeat(trajectory.observations[-1:], missing, axis=0)
    return Trajectory(
        np.concatenate([trajectory.observations, last]),
        np.concatenate([trajectory.actions, np.zeros((missing, trajectory.actions.shape[1]))]),
        np.concatenate([trajectory.rewards, np.zeros(missing)]),
        trajectory.infos + tuple({"terminated": True} for _ in range(missing)),
    )


def _wrapper_base():
    return _gymnasium().Wrapper


class LearnedReward(_wrapper_base()):
    """A Gymnasium environment whose reward is a richpref reward (module docstring).

    A :class:`gymnasium.Wrapper` rather than a ``RewardWrapper``: the reward depends on the
    trajectory so far, not on the environment's own reward, which each step's ``info``
    keeps as ``"env_reward"``. Episodes are truncated at ``source.horizon`` steps.

    Args:
        env: an environment made like ``source``'s (``source.env_id``, its arguments).
        source: the domain's source: its feature set, horizon and action bounds.
        theta: ``(d,)`` the reward's weights (:func:`reward_weights`).
        scale: ``(d,)`` the domain's feature scale (``Domain.scale``); rewards are
            ``theta . Phi / scale``.

    Raises:
        ValueError: when ``theta`` or ``scale`` does not have one finite value per feature,
            or a scale is not positive.
    """

    def __init__(self, env, source: GymnasiumSource, theta, scale) -> None:
        super().__init__(env)
        d = len(source.feature_names)
        theta, scale = np.asarray(theta, np.float64), np.asarray(scale, np.float64)
        for name, value in (("theta", theta), ("scale", scale)):
            if value.shape != (d,) or not np.all(np.isfinite(value)):
                raise ValueError(
                    f"{name} must hold {d} finite values, one per feature "
                    f"{list(source.feature_names)}, got {value!r}."
                )
        if np.any(scale <= 0):
            raise ValueError(f"scale must be positive, got {scale!r}.")
        self.source, self.theta, self.scale = source, theta, scale
        self._observations: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._infos: list[dict] = []
        self._so_far = 0.0

    def trajectory_reward(self, trajectory: Trajectory) -> float:
        """``theta . Phi(trajectory) / scale``."""
        return float(self.theta @ (self.source.features(trajectory) / self.scale))

    def reset(self, **kwargs):
        """Resets the environment and the trajectory so far."""
        observation, info = self.env.reset(**kwargs)
        self._observations = [np.asarray(observation, np.float64)]
        self._actions, self._infos, self._so_far = [], [], 0.0
        return observation, info

    def step(self, action):
        """One step; its reward is the change to the trajectory's reward (module docstring)."""
        low, high = self.source.action_low, self.source.action_high
        applied = np.clip(np.asarray(action, np.float64).reshape(low.shape), low, high)
        observation, env_reward, terminated, truncated, info = self.env.step(
            applied.astype(self.env.action_space.dtype)
        )
        self._observations.append(np.asarray(observation, np.float64))
        self._actions.append(applied)
        self._infos.append(dict(info))
        horizon = self.source.horizon
        truncated = bool(truncated) or len(self._actions) >= horizon
        trajectory = _prefix(self._observations, self._actions, self._infos)
        if terminated or truncated:  # the rest of the horizon, as the source records it
            trajectory = _padded(trajectory, horizon)
        total = self.trajectory_reward(trajectory)
        reward, self._so_far = total - self._so_far, total
        return observation, reward, terminated, truncated, {**info, "env_reward": env_reward}


def learned_reward_env(source: GymnasiumSource, theta, scale, **make_kwargs) -> LearnedReward:
    """A fresh environment of ``source``'s, with the reward ``theta . Phi / scale``.

    Args:
        source: a Gymnasium domain's source (``Domain.source``).
        theta: ``(d,)`` weights (:func:`reward_weights`).
        scale: ``(d,)`` the domain's scale (``Domain.scale``).
        make_kwargs: more arguments of ``gymnasium.make`` (``render_mode``, say), over the
            source's own.
    """
    env = _gymnasium().make(source.env_id, **(source.make_kwargs | make_kwargs))
    return LearnedReward(env, source, theta, scale)
