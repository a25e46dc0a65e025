"""Trajectory optimisation: the controls that maximise theta . Phi within the control bounds.

Bounds are enforced exactly by the change of variables ``u = bound * tanh(z)``; the
unconstrained problem in ``z`` is solved by L-BFGS with a zoom line search (optax), from
several starts (the zero control and random controls), ``vmap``-ed over many (theta,
environment) problems and compiled once. The best start of each problem wins.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from richpref.driving.features import trajectory_features
from richpref.driving.world import World


@dataclass(frozen=True)
class Solution:
    """Optimised trajectories for a batch of problems.

    Attributes:
        controls: ``(num_problems, horizon, 2)``, within bounds.
        features: Phi of each trajectory, ``(num_problems, num_features)``.
        reward: ``theta . Phi``, ``(num_problems,)``.
    """

    controls: np.ndarray
    features: np.ndarray
    reward: np.ndarray


def _bounds(world: World) -> jax.Array:
    return jnp.array([world.steer_bound, world.accel_bound])


def _controls(z: jax.Array, world: World) -> jax.Array:
    return _bounds(world) * jnp.tanh(z.reshape(world.horizon, 2))


def _loss(z, theta, start, other, world):
    return -jnp.dot(theta, trajectory_features(start, _controls(z, world), other, world))


@partial(jax.jit, static_argnames=("world", "iterations", "linesearch_steps"))
def _solve(z0, theta, start, other, *, world: World, iterations: int, linesearch_steps: int):
    """L-BFGS from ``z0`` for each problem; all arguments batched on axis 0."""

    def one(z0, theta, start, other):
        fun = partial(_loss, theta=theta, start=start, other=other, world=world)
        solver = optax.lbfgs(
            linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=linesearch_steps)
        )
        value_and_grad = optax.value_and_grad_from_state(fun)

        def body(_, carry):
            z, state, best_z, best = carry
            value, grad = value_and_grad(z, state=state)
            better = value < best  # keep the best iterate: a line search can fail
            best_z, best = jnp.where(better, z, best_z), jnp.where(better, value, best)
            updates, state = solver.update(grad, state, z, value=value, grad=grad, value_fn=fun)
            return optax.apply_updates(z, updates), state, best_z, best

        init = (z0, solver.init(z0), z0, jnp.asarray(jnp.inf, z0.dtype))
        z, _, best_z, best = jax.lax.fori_loop(0, iterations, body, init)
        last = fun(z)
        better = jnp.isfinite(last) & (last < best)
        return jnp.where(better, z, best_z), jnp.where(better, last, best)

    return jax.vmap(one)(z0, theta, start, other)


_SAMPLE_BATCH = 1024


def _batched(fn, arrays, batch_size: int) -> tuple[np.ndarray, ...]:
    """Applies ``fn`` to fixed-size batches along axis 0 and concatenates the outputs.

    The last batch is padded (with copies of the first rows) and the batch size is rounded to
    a power of two, so a handful of compiled shapes serve every call.
    """
    total = arrays[0].shape[0]
    size = min(batch_size, 1 << max(0, (total - 1).bit_length()))
    pad = (-total) % size
    if pad:
        arrays = [np.concatenate([a, np.resize(a, (pad, *a.shape[1:]))]) for a in arrays]
    outputs = []
    for start in range(0, total + pad, size):
        out = fn(*(jnp.asarray(a[start : start + size]) for a in arrays))
        outputs.append(out if isinstance(out, tuple) else (out,))
    return tuple(
        np.concatenate([np.asarray(o[i]) for o in outputs])[:total] for i in range(len(outputs[0]))
    )


@partial(jax.jit, static_argnames=("world",))
def _sample_rewards(z, theta, start, other, *, world: World):
    """Rewards of candidate points ``z`` ``(P, K, num_controls)`` for each problem."""
    per_problem = jax.vmap(
        lambda z, t, s, o: -_loss(z, t, s, o, world), in_axes=(0, None, None, None)
    )
    return jax.vmap(per_problem)(z, theta, start, other)


def maneuvers(horizon: int) -> np.ndarray:
    """Structured control sequences in units of the bounds, ``(num_maneuvers, horizon, 2)``.

    Constant steering at seven levels times constant acceleration at three levels, and the
    same steering held for the first half of the horizon and reversed for the second (lane
    changes). Narrow features (lane and fence Gaussians) make the reward flat far from them;
    these starts reach every lane and both fences, which random sequences rarely do.
    """
    steer = np.array([-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0])
    accel = np.array([-1.0, 0.0, 1.0])
    half = np.where(np.arange(horizon) < horizon / 2, 1.0, -1.0)
    out = []
    for s in steer:
        for a in accel:
            out.append(np.stack([np.full(horizon, s), np.full(horizon, a)], axis=1))
            if s != 0:
                out.append(np.stack([s * half, np.full(horizon, a)], axis=1))
    return np.array(out)


def _initial_points(thetas, starts, others, world, num_restarts, num_samples, seed):
    """The best ``num_restarts`` of the :func:`maneuvers` and ``num_samples`` random sequences."""
    rng = np.random.default_rng(seed)
    num_problems = thetas.shape[0]
    structured = maneuvers(world.horizon).reshape(1, -1, world.num_controls)
    unit = rng.uniform(-1, 1, size=(num_problems, num_samples, world.num_controls))
    unit = np.concatenate(
        [np.broadcast_to(structured, (num_problems, *structured.shape[1:])), unit], 1
    )
    z = np.arctanh(0.98 * unit).astype(np.float32)
    rewards = _batched(
        lambda *a: _sample_rewards(*a, world=world), (z, thetas, starts, others), _SAMPLE_BATCH
    )[0]
    order = np.argsort(-rewards, axis=1, kind="stable")[:, :num_restarts]
    return z[np.arange(num_problems)[:, None], order].reshape(-1, world.num_controls)


def optimize_trajectories(
    thetas: np.ndarray,
    starts: np.ndarray,
    others: np.ndarray,
    world: World | None = None,
    *,
    num_restarts: int = 4,
    num_samples: int = 256,
    iterations: int = 20,
    linesearch_steps: int = 10,
    seed: int = 0,
    batch_size: int = 4096,
) -> Solution:
    """Maximises ``theta . Phi`` for many (theta, environment) problems at once.

    Args:
        thetas: reward weights, ``(num_problems, num_features)``.
        starts: the user car's start states, ``(num_problems, 4)``.
        others: the other car's states over the horizon, ``(num_problems, horizon, 4)``.
        world: the constants (the default :class:`World` if omitted).
        num_restarts: L-BFGS starts per problem: the best ``num_restarts`` of the
            :func:`maneuvers` and ``num_samples`` random control sequences (uniform within
            the bounds).
        num_samples: random control sequences evaluated per problem to choose the starts.
        iterations: L-BFGS iterations per start.
        linesearch_steps: most zoom line-search steps per iteration (a vmapped line search
            waits for its slowest problem, so this bounds the cost of a batch).
        seed: seeds the random starts.
        batch_size: problems x restarts solved per compiled call (bounds memory).

    Returns:
        The best trajectory found for each problem.
    """
    world = world or World()
    thetas = np.asarray(thetas, dtype=np.float32)
    starts = np.asarray(starts, dtype=np.float32)
    others = np.asarray(others, dtype=np.float32)
    num_problems = thetas.shape[0]
    if starts.shape != (num_problems, 4) or others.shape != (num_problems, world.horizon, 4):
        raise ValueError(
            f"expected starts ({num_problems}, 4) and others ({num_problems}, {world.horizon}, 4);"
            f" got {starts.shape} and {others.shape}."
        )
    if min(num_restarts, iterations, linesearch_steps) < 1:
        raise ValueError("num_restarts, iterations and linesearch_steps must be >= 1.")
    z0 = _initial_points(thetas, starts, others, world, num_restarts, num_samples, seed)
    rep = partial(np.repeat, repeats=num_restarts, axis=0)
    args = (rep(thetas), rep(starts), rep(others))
    z, loss = _batched(
        lambda *a: _solve(
            *a, world=world, iterations=iterations, linesearch_steps=linesearch_steps
        ),
        (z0, *args),
        batch_size,
    )
    z = z.reshape(num_problems, num_restarts, -1)
    loss = loss.reshape(num_problems, num_restarts)
    loss = np.where(np.isfinite(loss), loss, np.inf)
    best = np.argmin(loss, axis=1)
    z_best = z[np.arange(num_problems), best]
    controls = np.asarray(jax.vmap(_controls, in_axes=(0, None))(jnp.asarray(z_best), world))
    features = np.asarray(
        jax.vmap(trajectory_features, in_axes=(0, 0, 0, None))(
            jnp.asarray(starts), jnp.asarray(controls), jnp.asarray(others), world
        )
    )
    reward = np.einsum("pd,pd->p", thetas, features)
    return Solution(
        controls.astype(np.float64), features.astype(np.float64), reward.astype(np.float64)
    )
