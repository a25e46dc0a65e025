"""The seven driving features of the paper, per time step and summed over a trajectory.

With the user car's state ``(x, y, h, v)`` and the other car's ``(x_o, y_o, h_o, v_o)`` at the
same time step, and ``N(d) = exp(-d^2 / (2 sigma^2))`` with ``sigma`` a quarter lane width:

1. ``lanes``: ``sum over lane centres c of N(x - c)``: high on a lane centre.
2. ``fences``: ``sum over the two road edges e of N(x - e)``: high near the edge of the road.
3. ``road``: ``cos(h - pi/2) = sin h``: alignment of the heading with the road.
4. ``cars``: ``exp(-(d_h^2 / 0.07^2 + d_w^2 / 0.03^2) / 2)`` with ``(d_h, d_w)`` the offset to
   the other car in its own frame (along and across its heading): high when close to it.
5. ``speed``: ``exp(-((v - 1) / 0.1)^2 / 2)``: high at the target speed.
6. ``right_lane``: ``N(x - 0.13)``: high in the lane on the driver's right (x = +0.13).
7. ``reverse``: ``max(0, -(y_t - y_{t-1}))^2 / dt^2``: the squared backward speed along the road;
   zero when moving forward. (The authors' form was nearly constant; this one is clear, smooth
   and zero for forward motion.) With ``World.reverse_feature = "authors"`` it is instead the
   authors' code's ``exp(-min(y_t - y_{t-1}, 0)^2)`` (their ``world.py:205-207``): 1 per step
   when moving forward, slightly less when reversing; only for reproducing their reading.

All features are summed over the ``horizon`` states after the start.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from richpref.driving.dynamics import rollout
from richpref.driving.world import World


def _gaussian(d: jax.Array, sigma: float) -> jax.Array:
    return jnp.exp(-0.5 * (d / sigma) ** 2)


def state_features(
    state: jax.Array, previous: jax.Array, other: jax.Array, world: World
) -> jax.Array:
    """The seven features at one time step.

    Args:
        state: the user car's state ``(4,)``.
        previous: its state one step earlier ``(4,)`` (for ``reverse``).
        other: the other car's state at the same time ``(4,)``.
        world: the constants.

    Returns:
        ``(7,)`` in the order of :data:`~richpref.driving.world.FEATURE_NAMES`.
    """
    x, y, heading, speed = state[0], state[1], state[2], state[3]
    lanes = sum(_gaussian(x - c, world.lane_sigma) for c in world.lane_centers)
    fences = sum(_gaussian(x - e, world.lane_sigma) for e in world.fences)
    road = jnp.sin(heading)
    dx, dy = x - other[0], y - other[1]
    along = dx * jnp.cos(other[2]) + dy * jnp.sin(other[2])
    across = -dx * jnp.sin(other[2]) + dy * jnp.cos(other[2])
    cars = jnp.exp(
        -0.5 * ((along / world.car_length_scale) ** 2 + (across / world.car_width_scale) ** 2)
    )
    speed_feature = _gaussian(speed - world.target_speed, world.speed_scale)
    right = _gaussian(x - world.right_lane, world.lane_sigma)
    if world.reverse_feature == "authors":
        reverse = jnp.exp(-(jnp.minimum(y - previous[1], 0.0) ** 2))
    else:
        reverse = (jnp.maximum(0.0, previous[1] - y) / world.dt) ** 2
    return jnp.stack([lanes, fences, road, cars, speed_feature, right, reverse])


def trajectory_features(
    start: jax.Array, controls: jax.Array, other_states: jax.Array, world: World
) -> jax.Array:
    """Phi: the features summed over a trajectory.

    Args:
        start: the user car's start state ``(4,)``.
        controls: ``(horizon, 2)``.
        other_states: the other car's states at the same times ``(horizon, 4)``.
        world: the constants.

    Returns:
        ``(7,)``.
    """
    states = rollout(start, controls, world)
    previous = jnp.concatenate([start[None], states[:-1]], axis=0)
    per_step = jax.vmap(state_features, in_axes=(0, 0, 0, None))(
        states, previous, other_states, world
    )
    return per_step.sum(axis=0)
