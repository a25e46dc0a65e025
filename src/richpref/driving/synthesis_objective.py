"""The differentiable pipeline of query synthesis: controls to ``delta_phi`` to the objective.

:func:`query_delta` rolls a candidate query's two control sequences out (from a start state
that may itself be optimised), computes both drives' features and the learner's
``delta_phi`` by the pool's recipe; :func:`surrogate_objective` scores it with the
acquisition over the belief's support, smoothly penalising differences too small to be
pool queries; :func:`ascend` climbs it with Adam from many restarts at once (compiled once
per :class:`SynthesisSpec`); :func:`belief_support` and :func:`support_sizes` pick the
hypotheses it averages over.
:class:`~richpref.driving.synthesis.QuerySynthesizer` drives it (module
:mod:`richpref.driving.synthesis`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax

from richpref.driving.dynamics import rollout_batch
from richpref.driving.features import trajectory_features
from richpref.driving.world import World
from richpref.learning.acquisition import Acquisition, score_queries
from richpref.learning.observation import ObservationModel

Z_LIMIT = 0.999
"""Warm starts' controls at a bound enter ``z = arctanh(u / bound)`` at this fraction of it."""


@dataclass(frozen=True)
class SynthesisSpec:
    """Everything static about one compiled ascent (hashable: a ``jit`` static argument)."""

    world: World
    acquisition: Acquisition
    model: ObservationModel
    delta_scale: tuple[float, ...]
    normalization: str
    pool_norm: float
    min_norm: float
    margin: float
    penalty: float
    optimize_start: bool
    steps: int
    learning_rate: float


def _start_ranges(world: World) -> tuple[jax.Array, jax.Array]:
    ranges = (world.start_x, world.start_y, world.start_heading, world.start_speed)
    low = jnp.array([r[0] for r in ranges])
    return low, jnp.array([r[1] for r in ranges]) - low


def _unpack(params, base_start, spec: SynthesisSpec):
    """Controls ``(2, T, 2)`` and the start ``(4,)`` of a parameter pair ``(z, s)``."""
    z, s = params
    bounds = jnp.array([spec.world.steer_bound, spec.world.accel_bound])
    controls = bounds * jnp.tanh(z)
    if not spec.optimize_start:
        return controls, base_start
    low, width = _start_ranges(spec.world)
    return controls, low + width * jax.nn.sigmoid(s)


def query_delta(params, base_start, other, spec: SynthesisSpec):
    """The learner's ``delta_phi`` ``(d,)`` and the scaled norm of a parameter pair."""
    controls, start = _unpack(params, base_start, spec)
    phi_a = trajectory_features(start, controls[0], other, spec.world)
    phi_b = trajectory_features(start, controls[1], other, spec.world)
    raw = (phi_a - phi_b) / jnp.asarray(spec.delta_scale, phi_a.dtype)
    norm = jnp.sqrt(jnp.sum(raw * raw) + 1e-30)
    if spec.normalization == "unit":
        divisor = norm
    elif spec.normalization == "clip":
        divisor = jnp.maximum(1.0, norm)
    else:
        divisor = spec.pool_norm
    return raw / divisor, norm


def surrogate_objective(params, base_start, other, hypotheses, weights, spec: SynthesisSpec):
    """The penalised objective one restart ascends, and its unpenalised part.

    Args:
        params: ``(z (2, T, 2), s (4,))``.
        base_start: the environment's start state, ``(4,)``.
        other: the other car's states, ``(T, 4)``.
        hypotheses: ``(M, d)``.
        weights: the belief over them, ``(M,)``.
        spec: the static settings.

    Returns:
        ``(penalised, (objective, norm))``, scalars.
    """
    delta, norm = query_delta(params, base_start, other, spec)
    value = score_queries(spec.acquisition, spec.model, hypotheses, delta[None], weights, xp=jnp)[0]
    shortfall = 0.0
    if spec.min_norm > 0:
        shortfall = jnp.maximum(0.0, 1.0 - norm / (spec.margin * spec.min_norm)) ** 2
    return value - spec.penalty * shortfall, (value, norm)


@functools.partial(jax.jit, static_argnames=("spec",))
def ascend(z0, s0, starts, others, hypotheses, weights, *, spec: SynthesisSpec):
    """Adam on every restart at once; each restart's best point by the penalised objective.

    Args:
        z0: the restarts' unconstrained controls, ``(k, 2, T, 2)``.
        s0: their unconstrained start states, ``(k, 4)`` (unused unless optimised).
        starts: their environments' start states, ``(k, 4)``.
        others: their environments' other-car states, ``(k, T, 4)``.
        hypotheses: ``(M, d)``.
        weights: one run's belief over them, ``(M,)``.
        spec: the static settings.

    Returns:
        ``(z (k, 2, T, 2), s (k, 4), penalised (k,))`` at each restart's best iterate.
    """
    optimizer = optax.adam(spec.learning_rate)

    def one(z, s, start, other):
        def loss(params):
            penalised, _ = surrogate_objective(params, start, other, hypotheses, weights, spec)
            return -penalised

        grad_fn = jax.value_and_grad(loss)

        def body(_, carry):
            params, state, best_params, best = carry
            value, grad = grad_fn(params)
            better = value < best
            best_params = jax.tree.map(lambda b, p: jnp.where(better, p, b), best_params, params)
            best = jnp.where(better, value, best)
            updates, state = optimizer.update(grad, state, params)
            return optax.apply_updates(params, updates), state, best_params, best

        params = (z, s)
        init = (params, optimizer.init(params), params, jnp.asarray(jnp.inf, z.dtype))
        params, _, best_params, best = jax.lax.fori_loop(0, spec.steps, body, init)
        last = loss(params)
        better = last < best
        best_params = jax.tree.map(lambda b, p: jnp.where(better, p, b), best_params, params)
        return best_params[0], best_params[1], -jnp.minimum(last, best)

    return jax.vmap(one)(z0, s0, starts, others)


@functools.partial(jax.jit, static_argnames=("spec",))
def candidate_deltas(z, s, starts, others, *, spec: SynthesisSpec):
    """Controls ``(k, 2, T, 2)``, starts ``(k, 4)`` and raw Phi ``(k, 2, d)`` of restarts."""

    def one(z, s, start, other):
        controls, start = _unpack((z, s), start, spec)
        phi = jax.vmap(trajectory_features, in_axes=(None, 0, None, None))(
            start, controls, other, spec.world
        )
        return controls, start, phi

    return jax.vmap(one)(z, s, starts, others)


def surrogate_model(model: ObservationModel, beta: float) -> ObservationModel:
    """``model`` with infinite betas replaced by ``beta`` (the oracle's gradient is zero)."""
    import dataclasses

    beta_c = beta if math.isinf(model.beta_c) else model.beta_c
    beta_f = beta if math.isinf(model.beta_f) else model.beta_f
    return dataclasses.replace(model, beta_c=beta_c, beta_f=beta_f)


def to_z(controls: np.ndarray, world: World) -> np.ndarray:
    """Controls ``(..., 2)`` as the ascent's unconstrained ``z = arctanh(u / bound)``."""
    bounds = np.array([world.steer_bound, world.accel_bound])
    return np.arctanh(np.clip(controls / bounds, -Z_LIMIT, Z_LIMIT))


def to_s(starts: np.ndarray, world: World) -> np.ndarray:
    """Start states ``(k, 4)`` as the ascent's unconstrained logits within the start ranges."""
    low, width = (np.asarray(a, np.float64) for a in _start_ranges(world))
    unit = np.clip((starts - low) / width, 1e-3, 1 - 1e-3)
    return np.log(unit) - np.log1p(-unit)


def support_sizes(num_hypotheses: int, mass_tol: float) -> tuple[int, ...]:
    """Every number of hypotheses :func:`belief_support` can hand the ascent, ascending.

    Powers of four from 64 while twice one is below ``num_hypotheses``, then all of them;
    only all of them when ``mass_tol`` is 0. Each is one compilation of the ascent.
    """
    if mass_tol <= 0:
        return (num_hypotheses,)
    sizes, size = [], 64
    while 2 * size < num_hypotheses:
        sizes.append(size)
        size *= 4
    return (*sizes, num_hypotheses)


def belief_support(probs: np.ndarray, mass_tol: float) -> np.ndarray:
    """The most probable hypotheses holding all but ``mass_tol`` of ``probs`` ``(H,)``.

    Their count is rounded up to the next of :func:`support_sizes` (powers of four of at least
    64, or all ``H`` when that is no more than twice as many): each size is a compilation
    (seconds), so a run meets only a few. Returns indices, most probable first.
    """
    order = np.argsort(-probs, kind="stable")
    if mass_tol <= 0:
        return order
    kept = int(np.searchsorted(np.cumsum(probs[order]), 1.0 - mass_tol)) + 1
    size = next(s for s in support_sizes(probs.size, mass_tol) if s >= min(kept, probs.size))
    return order[:size]


def rolled_out(starts: np.ndarray, controls: np.ndarray, world: World) -> np.ndarray:
    """States with the start first of ``controls`` ``(k, 2, T, 2)`` from ``starts`` ``(k, 4)``."""
    k, _, horizon, _ = controls.shape
    rep = np.repeat(np.asarray(starts, np.float32), 2, axis=0)
    states = np.asarray(
        rollout_batch(
            jnp.asarray(rep), jnp.asarray(controls.reshape(-1, horizon, 2), jnp.float32), world
        )
    )
    states = np.concatenate([rep[:, None], states], axis=1)
    return states.reshape(k, 2, horizon + 1, 4)
