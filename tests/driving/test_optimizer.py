import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from richpref.driving.dynamics import rollout
from richpref.driving.features import trajectory_features
from richpref.driving.optimizer import maneuvers, optimize_trajectories
from richpref.driving.world import World

WORLD = World()
NUM = 24


@pytest.fixture(scope="module")
def problems():
    rng = np.random.default_rng(0)
    theta = rng.normal(size=(NUM, 7))
    theta[:, 3] = -np.abs(theta[:, 3])  # avoid the other car, as plausible rewards do
    theta /= np.linalg.norm(theta, axis=1, keepdims=True)
    starts = np.stack(
        [
            rng.uniform(-0.15, 0.15, NUM),
            rng.uniform(-0.1, 0.2, NUM),
            rng.uniform(0.4 * math.pi, 0.6 * math.pi, NUM),
            rng.uniform(0, 1, NUM),
        ],
        axis=1,
    )
    other_start = np.stack(
        [
            rng.choice([-0.13, 0.0, 0.13], NUM),
            rng.uniform(0, 0.4, NUM),
            np.full(NUM, math.pi / 2),
            rng.uniform(0.3, 1, NUM),
        ],
        axis=1,
    )
    others = jax.vmap(rollout, in_axes=(0, 0, None))(
        jnp.asarray(other_start, jnp.float32), jnp.zeros((NUM, 5, 2)), WORLD
    )
    return theta, starts, np.asarray(others)


@pytest.fixture(scope="module")
def solution(problems):
    return optimize_trajectories(*problems, WORLD, seed=3)


def _rewards(theta, starts, others, controls):
    fn = jax.vmap(
        jax.vmap(trajectory_features, in_axes=(None, 0, None, None)), in_axes=(0, 0, 0, None)
    )
    feats = np.asarray(
        fn(
            jnp.asarray(starts, jnp.float32),
            jnp.asarray(controls, jnp.float32),
            jnp.asarray(others),
            WORLD,
        )
    )
    return np.einsum("pkd,pd->pk", feats, theta)


def test_respects_bounds_and_reports_consistent_features(problems, solution):
    theta, starts, others = problems
    assert solution.controls.shape == (NUM, 5, 2)
    assert np.all(np.abs(solution.controls[..., 0]) <= WORLD.steer_bound + 1e-6)
    assert np.all(np.abs(solution.controls[..., 1]) <= WORLD.accel_bound + 1e-6)
    again = _rewards(theta, starts, others, solution.controls[:, None])[:, 0]
    np.testing.assert_allclose(solution.reward, again, rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_beats_best_of_1000_random_control_sequences(problems, solution):
    theta, starts, others = problems
    rng = np.random.default_rng(99)
    random = rng.uniform(-1, 1, (NUM, 1000, 5, 2)) * [WORLD.steer_bound, WORLD.accel_bound]
    best_random = _rewards(theta, starts, others, random).max(axis=1)
    zero = _rewards(theta, starts, others, np.zeros((NUM, 1, 5, 2)))[:, 0]
    assert np.all(solution.reward >= best_random - 1e-5), solution.reward - best_random
    assert np.all(solution.reward >= zero - 1e-6)


def test_deterministic_for_a_seed(problems, solution):
    again = optimize_trajectories(*problems, WORLD, seed=3)
    np.testing.assert_array_equal(again.controls, solution.controls)


def test_maneuvers_span_the_bounds():
    m = maneuvers(5)
    assert m.shape[1:] == (5, 2)
    assert m.min() == -1.0 and m.max() == 1.0
    assert np.any(np.all(m[:, :, 0] == 0, axis=1))  # straight ahead is among them


def test_rejects_bad_shapes(problems):
    theta, starts, others = problems
    with pytest.raises(ValueError, match="others"):
        optimize_trajectories(theta, starts, others[:, :3], WORLD)
