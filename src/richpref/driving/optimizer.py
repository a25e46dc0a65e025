"""Trajectory optimisation: the controls that maximise theta . Phi within the control bounds.

Two stages, both ``vmap``-ed over many (theta, environment) problems and compiled once:

1. **Exploration.** From several starts (the best of structured maneuvers and random control
   sequences), L-BFGS with a zoom line search (optax) on the unconstrained problem in ``z``,
   where ``u = bound * tanh(z)`` enforces the bounds. A fixed, small number of iterations:
   this stage only has to find the basin. It cannot converge where the optimum has a control
   at its bound (``z`` then runs off to infinity and the objective creeps up forever).
2. **Convergence.** The best ``polish_restarts`` points of stage 1 are refined in ``u``
   itself by a projected Newton method for box constraints (Bertsekas 1982): coordinates at
   a bound whose gradient points outwards are held there, the Newton direction on the others
   uses the Hessian with its eigenvalues made positive, and the step is the best of a fixed
   ladder of step lengths along the projected Newton path and the projected gradient path.
   Each problem stops when an iteration improves its objective by at most
   ``tolerance * max(1, |objective|)``, or after ``polish_steps`` iterations; converged
   problems leave the batch.

The best point of each problem wins. ``benchmarks/bench_pool.py`` measures the optimality gap
against a long reference solve.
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


def _loss_u(u, theta, start, other, world):
    """The loss in the controls themselves, ``u`` ``(horizon * 2,)`` within the bounds."""
    return -jnp.dot(theta, trajectory_features(start, u.reshape(world.horizon, 2), other, world))


_STEP_LENGTHS = 2.0 ** -np.arange(8)
"""The ladder of step lengths tried along each path of a Newton iteration (1 down to 1/128)."""


def _newton_step(u, theta, start, other, world):
    """One projected Newton iteration on one problem: ``(u', loss(u'), loss(u))``.

    Args:
        u: the controls, ``(horizon * 2,)``, within the bounds.
        theta: the reward weights (in the units of the features), ``(num_features,)``.
        start: the user car's start state, ``(4,)``.
        other: the other car's states, ``(horizon, 4)``.
        world: the constants.

    Returns:
        The best point among ``u`` and the candidates of the step (so the loss never rises),
        its loss, and the loss at ``u``.
    """
    fun = partial(_loss_u, theta=theta, start=start, other=other, world=world)
    value, grad = jax.value_and_grad(fun)(u)
    hessian = jax.hessian(fun)(u)
    high = jnp.tile(_bounds(world), world.horizon)
    low = -high
    eps = 1e-6 * high
    held = ((u <= low + eps) & (grad > 0)) | ((u >= high - eps) & (grad < 0))
    free = ~held
    reduced = jnp.where(free[:, None] & free[None, :], hessian, jnp.eye(u.size))
    eigenvalues, vectors = jnp.linalg.eigh(reduced)
    floor = 1e-3 * jnp.maximum(1.0, jnp.abs(eigenvalues).max())
    eigenvalues = jnp.maximum(jnp.abs(eigenvalues), floor)
    free_grad = jnp.where(free, grad, 0.0)
    newton = jnp.where(free, -(vectors @ ((vectors.T @ free_grad) / eigenvalues)), 0.0)
    steepest = -grad / jnp.maximum(jnp.linalg.norm(grad / high), 1e-12)  # a full-box step
    lengths = jnp.asarray(_STEP_LENGTHS, u.dtype)[:, None]
    candidates = jnp.clip(
        jnp.concatenate([u + lengths * newton, u + lengths * steepest]), low, high
    )
    values = jax.vmap(fun)(candidates)
    values = jnp.where(jnp.isfinite(values), values, jnp.inf)
    best = jnp.argmin(values)
    better = values[best] < value
    return jnp.where(better, candidates[best], u), jnp.where(better, values[best], value), value


@partial(jax.jit, static_argnames=("world", "steps"))
def _newton(u, theta, start, other, *, world: World, steps: int):
    """``steps`` projected Newton iterations per problem, batched on axis 0.

    Returns:
        ``(u, loss, last_improvement)``, each with the batch axis first.
    """

    def one(u, theta, start, other):
        def body(_, carry):
            u, _, _ = carry
            u, value, before = _newton_step(u, theta, start, other, world)
            return u, value, before - value

        value = _loss_u(u, theta, start, other, world)
        return jax.lax.fori_loop(0, steps, body, (u, value, jnp.asarray(jnp.inf, u.dtype)))

    return jax.vmap(one)(u, theta, start, other)


_NEWTON_CHUNK = 3
"""Newton iterations between convergence checks (converged problems then leave the batch)."""


def converge(
    controls: np.ndarray,
    thetas: np.ndarray,
    starts: np.ndarray,
    others: np.ndarray,
    world: World,
    *,
    max_steps: int = 30,
    tolerance: float = 1e-6,
    batch_size: int = 4096,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projected Newton iterations on each problem until it converges (module docstring).

    Args:
        controls: starting controls, ``(N, horizon, 2)``; clipped to the bounds.
        thetas: the reward weights, ``(N, num_features)``.
        starts: the user car's start states, ``(N, 4)``.
        others: the other car's states, ``(N, horizon, 4)``.
        world: the constants.
        max_steps: most iterations per problem.
        tolerance: a problem has converged when an iteration improves its loss by at most
            ``tolerance * max(1, |loss|)``.
        batch_size: problems per compiled call.

    Returns:
        ``(controls (N, horizon, 2), loss (N,), steps (N,))``: the converged controls, their
        loss ``-theta . Phi`` and the iterations each problem took (``max_steps`` where it
        did not converge).
    """
    num = controls.shape[0]
    high = np.tile(np.array([world.steer_bound, world.accel_bound], np.float32), world.horizon)
    u = np.clip(np.asarray(controls, np.float32).reshape(num, -1), -high, high)
    loss = np.full(num, np.inf, np.float32)
    steps = np.zeros(num, np.int64)
    active = np.arange(num)
    size = min(batch_size, 1 << max(0, (num - 1).bit_length()))
    while active.size and steps[active[0]] < max_steps:
        chunk = min(_NEWTON_CHUNK, max_steps - int(steps[active[0]]))
        out_u, out_loss, gain = _batched(
            lambda *a, chunk=chunk: _newton(*a, world=world, steps=chunk),
            (u[active], thetas[active], starts[active], others[active]),
            size,
            fixed=True,
        )
        u[active], loss[active] = out_u, out_loss
        steps[active] += chunk
        done = gain <= tolerance * np.maximum(1.0, np.abs(out_loss))
        active = active[~done]
    return u.reshape(num, world.horizon, 2), loss, steps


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


def _batched(fn, arrays, batch_size: int, fixed: bool = False) -> tuple[np.ndarray, ...]:
    """Applies ``fn`` to fixed-size batches along axis 0 and concatenates the outputs.

    The last batch is padded (with copies of the first rows) and the batch size is rounded to
    a power of two, so a handful of compiled shapes serve every call; with ``fixed`` every
    batch has exactly ``batch_size`` rows (one compiled shape however the row count varies).
    """
    total = arrays[0].shape[0]
    size = batch_size if fixed else min(batch_size, 1 << max(0, (total - 1).bit_length()))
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
    num_restarts: int = 8,
    num_samples: int = 512,
    iterations: int = 10,
    linesearch_steps: int = 10,
    polish_restarts: int = 1,
    polish_steps: int = 30,
    tolerance: float = 1e-6,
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
        iterations: L-BFGS iterations per start (exploration only: convergence is the
            Newton stage's job).
        linesearch_steps: most zoom line-search steps per iteration (a vmapped line search
            waits for its slowest problem, so this bounds the cost of a batch).
        polish_restarts: how many of each problem's best L-BFGS results are converged by
            projected Newton (at most ``num_restarts``).
        polish_steps: most Newton iterations per polished point (0: no polishing, the
            L-BFGS results are returned as they are).
        tolerance: a polished point has converged when a Newton iteration improves its
            objective by at most ``tolerance * max(1, |theta . Phi|)``.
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
    if min(num_restarts, iterations, linesearch_steps, polish_restarts) < 1:
        raise ValueError(
            "num_restarts, iterations, linesearch_steps and polish_restarts must be >= 1."
        )
    if polish_restarts > num_restarts:
        raise ValueError(
            f"polish_restarts ({polish_restarts}) must not exceed num_restarts ({num_restarts})."
        )
    if polish_steps < 0 or not tolerance >= 0:
        raise ValueError("polish_steps and tolerance must be >= 0.")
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
    rows = np.arange(num_problems)[:, None]
    if polish_steps == 0:
        best = np.argmin(loss, axis=1)
        z_best = z[np.arange(num_problems), best]
        controls = np.asarray(jax.vmap(_controls, in_axes=(0, None))(jnp.asarray(z_best), world))
    else:
        order = np.argsort(loss, axis=1, kind="stable")[:, :polish_restarts]
        z_top = z[rows, order].reshape(-1, z.shape[-1])
        u_top = np.asarray(jax.vmap(_controls, in_axes=(0, None))(jnp.asarray(z_top), world))
        rep = partial(np.repeat, repeats=polish_restarts, axis=0)
        u_top, u_loss, _ = converge(
            u_top,
            rep(thetas),
            rep(starts),
            rep(others),
            world,
            max_steps=polish_steps,
            tolerance=tolerance,
            batch_size=batch_size,
        )
        u_loss = np.where(np.isfinite(u_loss), u_loss, np.inf).reshape(num_problems, -1)
        best = np.argmin(u_loss, axis=1)
        controls = u_top.reshape(num_problems, polish_restarts, world.horizon, 2)[
            np.arange(num_problems), best
        ]
    features = np.asarray(
        jax.vmap(trajectory_features, in_axes=(0, 0, 0, None))(
            jnp.asarray(starts), jnp.asarray(controls), jnp.asarray(others), world
        )
    )
    reward = np.einsum("pd,pd->p", thetas, features)
    return Solution(
        controls.astype(np.float64), features.astype(np.float64), reward.astype(np.float64)
    )
