import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from richpref.driving.dynamics import rollout
from richpref.driving.features import trajectory_features
from richpref.driving.optimizer import converge, maneuvers, optimize_trajectories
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


def _scipy_bounded(theta, start, other, controls):
    """scipy's L-BFGS-B in the controls, with the box as bounds, run to convergence."""
    from scipy.optimize import minimize

    def fun(u):
        value, grad = _value_and_grad(
            jnp.asarray(u, jnp.float32), jnp.asarray(theta, jnp.float32), start, other
        )
        return float(value), np.asarray(grad, np.float64)

    high = np.tile([WORLD.steer_bound, WORLD.accel_bound], WORLD.horizon)
    result = minimize(
        fun,
        np.asarray(controls, np.float64).ravel(),
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(-high, high, strict=True)),
        options={"maxiter": 5000, "gtol": 1e-10, "ftol": 1e-15},
    )
    return -result.fun


@jax.jit
def _value_and_grad(u, theta, start, other):
    def loss(u):
        feats = trajectory_features(start, u.reshape(WORLD.horizon, 2), other, WORLD)
        return -jnp.dot(theta, feats)

    return jax.value_and_grad(loss)(u)


def test_converged_points_are_as_good_as_scipy_l_bfgs_b_from_them(problems, solution):
    """A bounded quasi-Newton solve to convergence, started at our answer, gains nothing."""
    theta, starts, others = problems
    for p in range(NUM):
        reference = _scipy_bounded(theta[p], starts[p], others[p], solution.controls[p])
        assert solution.reward[p] >= reference - 1e-5 * max(1.0, abs(reference)), p


def test_polishing_never_loses_and_converges(problems, solution):
    theta, starts, others = problems
    explored = optimize_trajectories(*problems, WORLD, seed=3, polish_steps=0)
    every = optimize_trajectories(*problems, WORLD, seed=3, polish_restarts=8)
    assert np.all(solution.reward >= explored.reward - 1e-5)
    assert np.all(every.reward >= solution.reward - 1e-5)  # polishing more starts never loses
    assert np.mean(solution.reward > explored.reward + 1e-6) > 0.5  # L-BFGS alone stops short
    _, loss, steps = converge(
        explored.controls, theta.astype(np.float32), starts.astype(np.float32), others, WORLD
    )
    # Nearly every problem met the tolerance; the rest creep along a plateau of the Gaussian
    # features (the scipy test above shows they lose nothing measurable).
    assert np.mean(steps < 30) >= 0.9, steps
    np.testing.assert_allclose(-loss, solution.reward, rtol=1e-4, atol=1e-4)


def test_converge_holds_controls_at_an_active_bound():
    """Reward for speed only, starting below the target speed: full throttle at every step.

    With ``dv = dt (u2 - v)`` and ``v < 1`` the speed never overshoots the target at
    ``u2 = accel_bound = 1``, so the optimum has every acceleration exactly at its bound, where
    the tanh parametrisation can only creep towards it.
    """
    theta = np.zeros((1, 7), np.float32)
    theta[0, 4] = 1.0
    start = np.array([[0.0, 0.0, math.pi / 2, 0.9]], np.float32)
    other = np.tile([[[0.26, 5.0, math.pi / 2, 0.0]]], (1, WORLD.horizon, 1)).astype(np.float32)
    controls, _, steps = converge(np.zeros((1, 5, 2)), theta, start, other, WORLD)
    assert steps[0] < 30
    np.testing.assert_array_equal(controls[0, :, 1], np.full(5, WORLD.accel_bound, np.float32))


def test_rejects_bad_polish_settings(problems):
    with pytest.raises(ValueError, match="polish_restarts"):
        optimize_trajectories(*problems, WORLD, num_restarts=2, polish_restarts=3)
    with pytest.raises(ValueError, match="tolerance"):
        optimize_trajectories(*problems, WORLD, tolerance=-1.0)
