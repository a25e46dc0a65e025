import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from richpref.driving.dynamics import clip_controls, rollout, step
from richpref.driving.features import state_features, trajectory_features
from richpref.driving.world import FEATURE_NAMES, World

WORLD = World()
IDX = {name: i for i, name in enumerate(FEATURE_NAMES)}
FAR_AWAY = jnp.array([10.0, 10.0, math.pi / 2, 0.0])


def _hand_step(state, control, dt=0.2, friction=1.0):
    x, y, h, v = state
    return [
        x + dt * v * math.cos(h),
        y + dt * v * math.sin(h),
        h + dt * v * control[0],
        v + dt * (control[1] - friction * v),
    ]


def test_step_matches_hand_integration():
    state, control = [0.05, -0.02, 1.3, 0.7], [0.4, -0.3]
    got = step(jnp.array(state), jnp.array(control), WORLD)
    np.testing.assert_allclose(got, _hand_step(state, control), rtol=1e-6, atol=1e-7)


def test_rollout_matches_repeated_hand_steps():
    rng = np.random.default_rng(0)
    start = [0.0, 0.1, 1.5, 0.4]
    controls = rng.uniform(-1, 1, (5, 2)) * [2, 1]
    states, s = [], start
    for u in controls:
        s = _hand_step(s, u)
        states.append(s)
    got = rollout(jnp.array(start), jnp.array(controls, dtype=jnp.float32), WORLD)
    assert got.shape == (5, 4)
    np.testing.assert_allclose(got, states, rtol=1e-5, atol=1e-6)


def test_custom_dt_and_horizon():
    world = World(dt=0.1, horizon=3, friction=0.5)
    got = rollout(jnp.array([0.0, 0.0, 0.0, 1.0]), jnp.zeros((3, 2)), world)
    assert got.shape == (3, 4)
    np.testing.assert_allclose(got[0], _hand_step([0, 0, 0, 1], [0, 0], 0.1, 0.5), atol=1e-7)


def test_clip_controls():
    got = clip_controls(jnp.array([[3.0, -5.0], [-0.5, 0.5]]), WORLD)
    np.testing.assert_allclose(got, [[2.0, -1.0], [-0.5, 0.5]])


def _features(x=0.0, y=0.0, heading=math.pi / 2, speed=1.0, previous_y=None, other=FAR_AWAY):
    state = jnp.array([x, y, heading, speed])
    previous = jnp.array([x, y if previous_y is None else previous_y, heading, speed])
    return np.asarray(state_features(state, previous, other, WORLD))


def test_lane_centre_and_edge():
    on_centre = _features(x=0.0)
    between = _features(x=0.065)
    at_edge = _features(x=0.26)
    sigma = WORLD.lane_sigma

    def gauss(d):
        return math.exp(-0.5 * (d / sigma) ** 2)

    # On the centre lane: 1 from it, plus the far tails of the two neighbours (4 sigma away).
    assert on_centre[IDX["lanes"]] == pytest.approx(1 + 2 * gauss(0.13), rel=1e-6)
    assert between[IDX["lanes"]] == pytest.approx(2 * gauss(0.065) + gauss(0.195), rel=1e-5)
    assert between[IDX["lanes"]] < 0.3 * on_centre[IDX["lanes"]]
    assert on_centre[IDX["fences"]] < 1e-6
    assert at_edge[IDX["fences"]] == pytest.approx(1.0 + gauss(0.52), rel=1e-6)


def test_right_lane_is_positive_x():
    assert _features(x=0.13)[IDX["right_lane"]] == pytest.approx(1.0, abs=1e-6)
    assert _features(x=-0.13)[IDX["right_lane"]] < 1e-6


def test_road_alignment_and_speed():
    assert _features(heading=math.pi / 2)[IDX["road"]] == pytest.approx(1.0)
    assert _features(heading=0.0)[IDX["road"]] == pytest.approx(0.0, abs=1e-7)
    assert _features(heading=-math.pi / 2)[IDX["road"]] == pytest.approx(-1.0)
    assert _features(speed=1.0)[IDX["speed"]] == pytest.approx(1.0)
    assert _features(speed=0.9)[IDX["speed"]] == pytest.approx(math.exp(-0.5), rel=1e-5)


def test_other_car_in_its_own_frame():
    other = jnp.array([0.0, 0.0, math.pi / 2, 1.0])  # heading along +y
    assert _features(other=other)[IDX["cars"]] == pytest.approx(1.0)
    behind = _features(y=-0.07, other=other)[IDX["cars"]]  # one length scale along its heading
    beside = _features(x=0.03, other=other)[IDX["cars"]]  # one width scale across it
    assert behind == pytest.approx(math.exp(-0.5), rel=1e-5)
    assert beside == pytest.approx(math.exp(-0.5), rel=1e-5)
    assert _features(x=0.13, other=other)[IDX["cars"]] < 1e-4  # in the next lane


def test_reverse_is_zero_forward_and_positive_backward():
    assert _features(y=0.1, previous_y=0.0)[IDX["reverse"]] == 0.0
    backward = _features(y=0.0, previous_y=0.04)[IDX["reverse"]]
    assert backward == pytest.approx((0.04 / WORLD.dt) ** 2, rel=1e-5)


def test_reversing_trajectory_has_reverse_feature():
    start = jnp.array([0.0, 0.0, math.pi / 2, 0.0])
    other = jnp.tile(FAR_AWAY, (5, 1))
    back = trajectory_features(start, jnp.tile(jnp.array([0.0, -1.0]), (5, 1)), other, WORLD)
    forward = trajectory_features(start, jnp.tile(jnp.array([0.0, 1.0]), (5, 1)), other, WORLD)
    assert back[IDX["reverse"]] > 0.1
    assert forward[IDX["reverse"]] == 0.0


def test_features_sum_over_horizon():
    start = jnp.array([0.0, 0.0, math.pi / 2, 1.0])
    controls = jnp.zeros((5, 2))
    other = jnp.tile(FAR_AWAY, (5, 1))
    states = rollout(start, controls, WORLD)
    previous = jnp.concatenate([start[None], states[:-1]])
    manual = sum(state_features(states[t], previous[t], other[t], WORLD) for t in range(5))
    np.testing.assert_allclose(
        trajectory_features(start, controls, other, WORLD), manual, rtol=1e-6
    )


@pytest.mark.slow
def test_gradients_match_finite_differences():
    with jax.enable_x64(True):
        rng = np.random.default_rng(1)
        start = jnp.array([0.02, 0.0, 1.4, 0.6], dtype=jnp.float64)
        other = rollout(
            jnp.array([0.05, 0.1, 1.6, 0.5], dtype=jnp.float64), jnp.zeros((5, 2)), WORLD
        )
        theta = jnp.asarray(rng.normal(size=7))
        controls = jnp.asarray(rng.uniform(-0.5, 0.5, (5, 2)))

        def reward(u):
            return jnp.dot(theta, trajectory_features(start, u, other, WORLD))

        grad = np.asarray(jax.grad(reward)(controls))
        eps = 1e-6
        numeric = np.zeros_like(grad)
        for t in range(5):
            for k in range(2):
                bump = np.zeros((5, 2))
                bump[t, k] = eps
                numeric[t, k] = (reward(controls + bump) - reward(controls - bump)) / (2 * eps)
        np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)


def test_vmap_and_jit_over_trajectories():
    fn = jax.jit(jax.vmap(trajectory_features, in_axes=(0, 0, 0, None)), static_argnums=3)
    rng = np.random.default_rng(2)
    starts = jnp.asarray(
        rng.uniform(-0.1, 0.1, (8, 4)) + np.array([0, 0, math.pi / 2, 0.5]), jnp.float32
    )
    controls = jnp.asarray(rng.uniform(-1, 1, (8, 5, 2)), jnp.float32)
    others = jnp.tile(FAR_AWAY, (8, 5, 1))
    batched = fn(starts, controls, others, WORLD)
    assert batched.shape == (8, 7)
    single = trajectory_features(starts[3], controls[3], others[3], WORLD)
    np.testing.assert_allclose(batched[3], single, rtol=1e-5)


def test_world_validates():
    with pytest.raises(ValueError, match="horizon"):
        World(horizon=0)
    with pytest.raises(ValueError, match="dt"):
        World(dt=-0.1)


def test_authors_reverse_feature_is_their_exp_of_the_backward_step():
    """exp(-min(dy, 0)^2) per step (their world.py:205-207): 1 forward, less backwards."""
    world = World(reverse_feature="authors")
    state = jnp.array([0.0, 0.1, math.pi / 2, 1.0])
    forward = state_features(state, jnp.array([0.0, 0.0, math.pi / 2, 1.0]), FAR_AWAY, world)
    assert forward[IDX["reverse"]] == pytest.approx(1.0)
    back = state_features(state, jnp.array([0.0, 0.4, math.pi / 2, 1.0]), FAR_AWAY, world)
    assert back[IDX["reverse"]] == pytest.approx(math.exp(-(0.3**2)), rel=1e-5)
    ours = state_features(state, jnp.array([0.0, 0.4, math.pi / 2, 1.0]), FAR_AWAY, WORLD)
    np.testing.assert_allclose(np.delete(back, IDX["reverse"]), np.delete(ours, IDX["reverse"]))
    with pytest.raises(ValueError, match="reverse_feature"):
        World(reverse_feature="squared")
