"""The learned reward as an environment's reward: each step's reward against theta . Phi."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from richpref.domains.classic_control import PENDULUM  # noqa: E402
from richpref.domains.gymnasium_source import FeatureSet, GymnasiumSource  # noqa: E402
from richpref.domains.protocol import Trajectory  # noqa: E402
from richpref.domains.reward import (  # noqa: E402
    LearnedReward,
    learned_reward_env,
    reward_weights,
)
from richpref.learning import belief as belief_lib  # noqa: E402

THETA = np.array([0.6, -0.3, -0.5, -0.2, 0.5])
SCALE = np.array([0.5, 0.2, 0.3, 0.1, 0.4])


def _episode(env, situation: int, actions: np.ndarray) -> tuple[list[float], list[bool]]:
    """Each step's reward and whether the episode ended there."""
    env.reset(seed=situation)
    rewards, ends = [], []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        assert "env_reward" in info
        rewards.append(reward)
        ends.append(terminated or truncated)
        if terminated or truncated:
            break
    return rewards, ends


def test_each_steps_reward_is_the_change_to_the_recorded_trajectorys_reward():
    """Against the source's own recording: step t's reward is theta . (Phi of the first t
    steps - Phi of the first t - 1) / scale, and the return is the trajectory's reward."""
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=12)
    actions = np.random.default_rng(3).uniform(-3.0, 3.0, size=(12, 1))  # beyond the bounds
    situation = 17
    rewards, ends = _episode(learned_reward_env(source, THETA, SCALE), situation, actions)
    recorded = source.rollout(situation, actions)  # clips to [-2, 2], as the wrapper does

    def reward_of(t: int) -> float:
        if t == 0:
            return 0.0
        prefix = Trajectory(
            recorded.observations[: t + 1], recorded.actions[:t], recorded.rewards[:t]
        )
        return float(THETA @ (PENDULUM(prefix) / SCALE))

    expected = [reward_of(t) - reward_of(t - 1) for t in range(1, 13)]
    np.testing.assert_allclose(rewards, expected, rtol=1e-9, atol=1e-12)
    assert sum(rewards) == pytest.approx(float(THETA @ (PENDULUM(recorded) / SCALE)), abs=1e-9)
    assert ends == [False] * 11 + [True]  # truncated at the source's horizon


class _StopsEarly(gymnasium.Env):
    """Moves a point by each action; terminates after three steps."""

    observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,), np.float64)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return np.array([self.x]), {}

    def step(self, action):
        self.x += float(action[0])
        self.t += 1
        return np.array([self.x]), 1.0, self.t >= 3, False, {}


POSITION = FeatureSet(
    names=("position", "push"),
    descriptions={"position": "where the point is", "push": "how hard it is pushed"},
    function=lambda tr: np.array([tr.observations[1:, 0].mean(), np.abs(tr.actions).mean()]),
)


def test_an_early_end_is_padded_as_the_source_pads_it():
    gymnasium.register("richpref-test/StopsEarly-v0", entry_point=_StopsEarly)
    source = GymnasiumSource("richpref-test/StopsEarly-v0", POSITION, horizon=6)
    actions = np.full((6, 1), 0.5)
    theta, scale = np.array([0.8, -0.6]), np.array([1.0, 0.5])
    rewards, ends = _episode(learned_reward_env(source, theta, scale), 5, actions)
    assert len(rewards) == 3 and ends == [False, False, True]
    recorded = source.rollout(5, actions)  # three steps, then padded to six
    assert recorded.actions[3:].tolist() == [[0.0]] * 3
    assert sum(rewards) == pytest.approx(float(theta @ (POSITION(recorded) / scale)), abs=1e-12)


def test_the_wrapper_checks_its_weights_and_scale():
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=5)
    for theta, scale, words in (
        (THETA[:3], SCALE, "theta must hold 5"),
        (THETA, np.append(SCALE[:4], np.nan), "scale must hold 5 finite"),
        (THETA, -SCALE, "scale must be positive"),
    ):
        with pytest.raises(ValueError, match=words):
            LearnedReward(gymnasium.make("Pendulum-v1"), source, theta, scale)


def test_reward_weights_from_a_belief():
    hypotheses = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    probabilities = np.array([0.5, 0.3, 0.15, 0.05])
    log_belief = belief_lib.from_probabilities(probabilities)
    assert reward_weights(log_belief, hypotheses, "map").tolist() == [1.0, 0.0]
    mean = probabilities @ hypotheses  # (0.35, 0.25), brute force
    np.testing.assert_allclose(reward_weights(log_belief, hypotheses), mean / np.hypot(*mean))
    draws = [
        tuple(reward_weights(log_belief, hypotheses, "sample", np.random.default_rng(k)))
        for k in range(400)
    ]
    shares = [draws.count(tuple(h)) / len(draws) for h in hypotheses]
    np.testing.assert_allclose(shares, probabilities, atol=0.06)
    again = reward_weights(log_belief, hypotheses, "sample", np.random.default_rng(7))
    assert tuple(again) == draws[7]  # the same seed, the same draw
    symmetric = belief_lib.from_probabilities(np.array([0.5, 0.0, 0.5, 0.0]))
    for estimate, rng, words in (
        ("mean", None, "posterior mean is zero"),
        ("sample", None, "pass rng"),
        ("median", None, "estimate must be one of"),
    ):
        with pytest.raises(ValueError, match=words):
            reward_weights(symmetric, hypotheses, estimate, rng)
    with pytest.raises(ValueError, match="for the same H"):
        reward_weights(log_belief[:3], hypotheses)


def test_a_learners_belief_drives_an_environment():
    """The documented use: a learner's posterior mean as the reward of a fresh environment."""
    from richpref.learning import Learner, ObservationModel

    rng = np.random.default_rng(0)
    hypotheses = rng.normal(size=(50, 5))
    hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    learner = Learner(hypotheses, rng.normal(size=(30, 5)), ObservationModel("rich"), "random")
    for _ in range(4):
        learner.select()
        learner.observe(0, None)
    theta = reward_weights(learner.log_belief[0], hypotheses, "mean")
    assert np.linalg.norm(theta) == pytest.approx(1.0)
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=8)
    rewards, ends = _episode(learned_reward_env(source, theta, SCALE), 1, np.zeros((8, 1)))
    assert len(rewards) == 8 and ends[-1] and np.all(np.isfinite(rewards))
