"""Car kinematics, written in JAX: differentiable, ``jit``-able and ``vmap``-able.

State ``(x, y, heading, speed)``, control ``(steer, acceleration)``:

    dx/dt = v cos h,   dy/dt = v sin h,   dh/dt = v u1,   dv/dt = u2 - alpha v,

integrated with explicit Euler steps of ``dt``. A trajectory of ``horizon`` controls visits
``horizon`` states after the start; features are summed over those.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from richpref.driving.world import World


def step(state: jax.Array, control: jax.Array, world: World) -> jax.Array:
    """One Euler step.

    Args:
        state: ``(4,)`` = ``(x, y, heading, speed)``.
        control: ``(2,)`` = ``(steer, acceleration)``.
        world: the constants (``dt``, ``friction``).

    Returns:
        The next state, ``(4,)``.
    """
    heading, speed = state[2], state[3]
    derivative = jnp.stack(
        [
            speed * jnp.cos(heading),
            speed * jnp.sin(heading),
            speed * control[0],
            control[1] - world.friction * speed,
        ]
    )
    return state + world.dt * derivative


def rollout(start: jax.Array, controls: jax.Array, world: World) -> jax.Array:
    """States visited by applying ``controls`` from ``start``.

    Args:
        start: ``(4,)``.
        controls: ``(horizon, 2)``.
        world: the constants.

    Returns:
        ``(horizon, 4)``: the state after each control (the start excluded).
    """

    def body(state, control):
        nxt = step(state, control, world)
        return nxt, nxt

    _, states = jax.lax.scan(body, start, controls, unroll=True)
    return states


def clip_controls(controls: jax.Array, world: World) -> jax.Array:
    """Clips controls ``(..., 2)`` to the world's bounds."""
    bounds = jnp.array([world.steer_bound, world.accel_bound])
    return jnp.clip(controls, -bounds, bounds)


rollout_batch = jax.jit(jax.vmap(rollout, in_axes=(0, 0, None)), static_argnums=2)
"""``rollout`` over a batch: starts ``(N, 4)``, controls ``(N, T, 2)``, world -> ``(N, T, 4)``."""
