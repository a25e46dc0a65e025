r"""Queries beyond the pool: comparison and rich queries synthesised through the simulator.

Sadigh et al. (RSS 2017) synthesised comparison queries by optimising both trajectories'
controls against volume removal through a differentiable simulator. Here the same is done for
any acquisition of :mod:`richpref.learning.acquisition` whose scores depend smoothly on the
query (volume removal, information gain, the disagreement part; skip-aware volume removal
too, though its skip indicator contributes no gradient), for comparison and rich queries:

.. math::

    (u_A, u_B, s) \;\mapsto\; \text{dynamics} \;\to\; \Phi(A), \Phi(B) \;\to\;
    \Delta\Phi = \frac{(\Phi(A) - \Phi(B)) / \text{delta\_scale}}{\text{divisor}}
    \;\to\; P(a \mid \theta, \Delta\Phi) \;\to\; \text{score}(\mathbb{E}_b[\ldots])

is one JAX function, whose objective is :func:`~richpref.learning.acquisition.score_queries`
itself traced with ``jax.numpy`` (the learner's kernel, not a copy). Controls stay within
their bounds through ``u = bound * tanh(z)``; the start state, when optimised, through
``lo + (hi - lo) * sigmoid(s)`` within the world's ranges. Several restarts ascend at once
(``vmap``): the best unasked pool queries at the current belief (warm starts) and random
controls in random training environments, each run's from its own random stream.

**Never worse than the pool.** Every restart's best point and the best pool query are scored
by the learner's own float64 objective (its real model, oracles included); the winner is the
highest. A synthesised query therefore never scores below its warm start.

**Oracles.** An oracle's objective (``beta = inf``) is piecewise constant: its gradient is zero.
Synthesis then ascends a surrogate whose infinite betas are replaced by
:attr:`SynthesisConfig.surrogate_beta`, and the exact objective decides as above.

**Normalisation.** The learner divides each query's scaled difference by its norm (``"unit"``,
the default reading) or by ``max(1, norm)`` (``"clip"``). Under ``"unit"`` a pair of nearly
identical drives is a full-strength query; under ``"clip"`` it is a weak one, every hypothesis
then predicts ~50/50 and volume removal, which rewards answer noise, prefers it. Synthesis
therefore keeps the pool's own criterion: the scaled difference's norm must exceed the
domain's ``min_delta_norm`` (0.1, a tenth of one feature's spread). The ascent is penalised
smoothly below ``margin * min_delta_norm`` and a final point at or below ``min_delta_norm`` is
refused (the pool query stays). Measured (``benchmarks/bench_synthesis.py --case
normalisation``, paper domain, 12 beliefs, rich queries): without the criterion, under
``"clip"`` volume removal synthesises a negligible difference every time (median norm 0.006;
8 % of them a person can tell apart), with it none; under ``"unit"`` neither objective goes
below 0.1 with or without it, and the criterion changes no number. The study's
perceptibility criterion (world units, :mod:`richpref.driving.perceptibility`) can be
required on top (``criterion=``); 92 % of the synthesised queries pass it unasked (the pool:
65 %).

**Batch independence.** Each run is synthesised by its own compiled call, over the hypotheses
that hold all but :attr:`SynthesisConfig.mass_tol` of its belief (the exact choice still uses
all of them), so a run's query does not depend on the batch it is in.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from richpref.domains.domain import Domain
from richpref.driving.dynamics import rollout_batch
from richpref.driving.extension import driving_parts
from richpref.driving.features import trajectory_features
from richpref.driving.perceptibility import PerceptibilityCriterion, visibility
from richpref.driving.world import World
from richpref.learning import belief as belief_lib
from richpref.learning.acquisition import Acquisition, get_acquisition, score_queries
from richpref.learning.learner import RunCounts, run_seeds
from richpref.learning.observation import ObservationModel, check_answers
from richpref.learning.scoring import PoolScorer

Z_LIMIT = 0.999
"""Warm starts' controls at a bound enter ``z = arctanh(u / bound)`` at this fraction of it."""


@dataclass(frozen=True)
class SynthesisConfig:
    """How queries are synthesised (see the module docstring).

    Attributes:
        steps: Adam iterations per restart.
        learning_rate: Adam's step size, in the unconstrained ``z`` of the controls.
        pool_starts: restarts from the best unasked pool queries at the belief.
        random_starts: restarts from uniform random controls, each in a random training
            environment.
        optimize_start: also optimise the user car's start state within the world's ranges
            (both drives share it); otherwise each restart keeps its environment's.
        min_delta_norm: a synthesised query's scaled difference must have a norm above this;
            ``None``: the domain's own ``min_delta_norm`` (the pool's criterion). 0 turns
            the criterion and its penalty off (to measure what it prevents).
        margin: the smooth penalty ``penalty * max(0, 1 - norm / (margin * min_delta_norm))^2``
            starts below ``margin`` times the threshold.
        penalty: the penalty's weight.
        surrogate_beta: replaces infinite betas in the model the gradient follows.
        mass_tol: the ascent uses the most probable hypotheses that hold all but this much of
            the belief (0: all of them); the exact final choice always uses all.
    """

    steps: int = 60
    learning_rate: float = 0.1
    pool_starts: int = 4
    random_starts: int = 4
    optimize_start: bool = False
    min_delta_norm: float | None = None
    margin: float = 1.5
    penalty: float = 1.0
    surrogate_beta: float = 20.0
    mass_tol: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("steps", "pool_starts", "random_starts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}.")
        if self.pool_starts + self.random_starts < 1:
            raise ValueError("pool_starts + random_starts must be at least 1.")
        positive = ("learning_rate", "margin", "surrogate_beta")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
        if self.margin < 1:
            raise ValueError(f"margin must be >= 1, got {self.margin!r}.")
        if not (math.isfinite(self.penalty) and self.penalty >= 0):
            raise ValueError(f"penalty must be a finite number >= 0, got {self.penalty!r}.")
        if self.min_delta_norm is not None and not self.min_delta_norm >= 0:
            raise ValueError(f"min_delta_norm must be >= 0 or None, got {self.min_delta_norm!r}.")
        if not 0 <= self.mass_tol < 1:
            raise ValueError(f"mass_tol must be in [0, 1), got {self.mass_tol!r}.")


@dataclass(frozen=True)
class SynthesizedQuery:
    """A query a learner can ask and the study can show: two drives in one environment.

    Attributes:
        delta_phi: the learner's feature difference, ``(d,)``.
        controls: the controls of trajectories A and B, ``(2, T, 2)``, within the bounds.
        start: the user car's start state, ``(4,)``.
        env: the training environment whose other car the query uses.
        objective: the learner's exact objective of the query at the belief.
        pool_query: the best unasked pool query at the belief (the warm start).
        pool_objective: its exact objective.
        synthesised: ``False`` when no synthesised point beat ``pool_query`` (this query is
            then that pool query, its numbers exactly the pool's).
        delta_norm: the norm of the scaled difference before normalisation.
        seconds: the wall time this query took (synthesis and scoring).
    """

    delta_phi: np.ndarray
    controls: np.ndarray
    start: np.ndarray
    env: int
    objective: float
    pool_query: int
    pool_objective: float
    synthesised: bool
    delta_norm: float
    seconds: float = 0.0

    def states(self, world: World) -> np.ndarray:
        """The two drives' states with the start first, ``(2, T + 1, 4)``."""
        starts = np.repeat(np.asarray(self.start, np.float32)[None], 2, axis=0)
        states = np.asarray(
            rollout_batch(jnp.asarray(starts), jnp.asarray(self.controls, jnp.float32), world)
        )
        return np.concatenate([starts[:, None], states], axis=1)

    def to_json(self) -> dict:
        """JSON-able fields (arrays as nested lists)."""
        out = asdict(self)
        for name in ("delta_phi", "controls", "start"):
            out[name] = np.asarray(out[name]).tolist()
        return out

    @classmethod
    def from_json(cls, data: dict) -> SynthesizedQuery:
        """The query :meth:`to_json` wrote.

        Raises:
            ValueError: for a missing field or an array of the wrong rank.
        """
        names = [f for f in cls.__dataclass_fields__ if f != "seconds"]
        missing = [name for name in names if name not in data]
        if missing:
            raise ValueError(f"a synthesised query needs the fields {', '.join(missing)}.")
        arrays = {name: np.asarray(data[name], np.float64) for name in ("delta_phi", "controls")}
        arrays["start"] = np.asarray(data["start"], np.float64)
        for name, ndim in (("delta_phi", 1), ("controls", 3), ("start", 1)):
            if arrays[name].ndim != ndim:
                raise ValueError(f"{name} must have {ndim} dimension(s).")
            if not np.all(np.isfinite(arrays[name])):
                raise ValueError(f"{name} must be finite.")
        if arrays["controls"].shape[0] != 2 or arrays["controls"].shape[2] != 2:
            raise ValueError("controls must have shape (2, horizon, 2).")
        if arrays["start"].shape != (4,):
            raise ValueError("start must have shape (4,): x, y, heading, speed.")
        if not isinstance(data["synthesised"], bool):
            raise ValueError(f"synthesised must be true or false, got {data['synthesised']!r}.")
        if isinstance(data["env"], bool) or int(data["env"]) != data["env"] or data["env"] < 0:
            raise ValueError(f"env must be an environment index, got {data['env']!r}.")
        return cls(
            **arrays,
            env=int(data["env"]),
            objective=float(data["objective"]),
            pool_query=int(data["pool_query"]),
            pool_objective=float(data["pool_objective"]),
            synthesised=bool(data["synthesised"]),
            delta_norm=float(data["delta_norm"]),
            seconds=float(data.get("seconds", 0.0)),
        )

    def save(self, path: str | Path) -> Path:
        """Writes the query as JSON."""
        Path(path).write_text(json.dumps(self.to_json(), indent=2) + "\n")
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> SynthesizedQuery:
        """Reads a query :meth:`save` wrote.

        Raises:
            ValueError: for a file that is not such a query.
        """
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is not JSON: {error}.") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path} does not hold a synthesised query.")
        return cls.from_json(data)


# ---------------------------------------------------------------- the differentiable pipeline


@dataclass(frozen=True)
class _Spec:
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


def _unpack(params, base_start, spec: _Spec):
    """Controls ``(2, T, 2)`` and the start ``(4,)`` of a parameter pair ``(z, s)``."""
    z, s = params
    bounds = jnp.array([spec.world.steer_bound, spec.world.accel_bound])
    controls = bounds * jnp.tanh(z)
    if not spec.optimize_start:
        return controls, base_start
    low, width = _start_ranges(spec.world)
    return controls, low + width * jax.nn.sigmoid(s)


def query_delta(params, base_start, other, spec: _Spec):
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


def surrogate_objective(params, base_start, other, hypotheses, weights, spec: _Spec):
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
def _ascend(z0, s0, starts, others, hypotheses, weights, *, spec: _Spec):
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
def _deltas(z, s, starts, others, *, spec: _Spec):
    """Controls ``(k, 2, T, 2)``, starts ``(k, 4)`` and raw Phi ``(k, 2, d)`` of restarts."""

    def one(z, s, start, other):
        controls, start = _unpack((z, s), start, spec)
        phi = jax.vmap(trajectory_features, in_axes=(None, 0, None, None))(
            start, controls, other, spec.world
        )
        return controls, start, phi

    return jax.vmap(one)(z, s, starts, others)


def _surrogate_model(model: ObservationModel, beta: float) -> ObservationModel:
    """``model`` with infinite betas replaced by ``beta`` (the oracle's gradient is zero)."""
    import dataclasses

    beta_c = beta if math.isinf(model.beta_c) else model.beta_c
    beta_f = beta if math.isinf(model.beta_f) else model.beta_f
    return dataclasses.replace(model, beta_c=beta_c, beta_f=beta_f)


def _to_z(controls: np.ndarray, world: World) -> np.ndarray:
    bounds = np.array([world.steer_bound, world.accel_bound])
    return np.arctanh(np.clip(controls / bounds, -Z_LIMIT, Z_LIMIT))


def _to_s(starts: np.ndarray, world: World) -> np.ndarray:
    low, width = (np.asarray(a, np.float64) for a in _start_ranges(world))
    unit = np.clip((starts - low) / width, 1e-3, 1 - 1e-3)
    return np.log(unit) - np.log1p(-unit)


def support_sizes(num_hypotheses: int, mass_tol: float) -> tuple[int, ...]:
    """Every number of hypotheses :func:`_support` can hand the ascent, ascending.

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


def _support(probs: np.ndarray, mass_tol: float) -> np.ndarray:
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


class QuerySynthesizer:
    """Synthesises the next query for a belief over a driving domain's hypotheses.

    Args:
        domain: the built domain (its simulator, scales, normalisation and pool).
        model: the learner's model of the user.
        acquisition: the objective (any with scores: not ``"random"``).
        config: the synthesis settings.
        scorer: the pool's :class:`~richpref.learning.PoolScorer` for ``model`` and
            ``acquisition`` (built when omitted), for the warm starts.
        criterion: when given, a synthesised query must also pass this perceptibility
            criterion (world units) to be chosen.
        pool: the domain's queries that serve as warm starts (and may be asked), as indices
            ``(Q,)``; all of them by default. The study passes its perceptible ones. A
            ``scorer`` must then score exactly ``domain.delta_phi[pool]``, and ``asked``
            masks are over these ``Q`` queries.

    Raises:
        ValueError: for ``"random"``, an acquisition that cannot use ``model``, or a scorer
            or pool that does not fit the domain.
    """

    def __init__(
        self,
        domain: Domain,
        model: ObservationModel,
        acquisition: str | Acquisition = "information_gain",
        *,
        config: SynthesisConfig | None = None,
        scorer: PoolScorer | None = None,
        criterion: PerceptibilityCriterion | None = None,
        pool: np.ndarray | None = None,
    ) -> None:
        self.domain = domain
        self.train = driving_parts(domain).train
        self.model = model
        num_queries = domain.delta_phi.shape[0]
        self.pool = np.arange(num_queries) if pool is None else np.asarray(pool, dtype=np.int64)
        if (
            self.pool.ndim != 1
            or self.pool.size == 0
            or not (np.all(self.pool >= 0) and np.all(self.pool < num_queries))
        ):
            raise ValueError(f"pool must be a non-empty 1-D array of indices into {num_queries}.")
        self.acquisition = get_acquisition(acquisition)
        if not self.acquisition.uses_scores:
            raise ValueError(
                f"{self.acquisition.name} selection has no objective to synthesise for; "
                "choose volume_removal, information_gain, skip_volume_removal or disagreement."
            )
        self.acquisition.check(model)
        self.config = config or SynthesisConfig()
        self.criterion = criterion
        delta_phi = domain.delta_phi[self.pool]
        if scorer is None:
            scorer = PoolScorer(domain.hypotheses, delta_phi, model, self.acquisition)
        elif scorer.model != model or scorer.acquisition.name != self.acquisition.name:
            raise ValueError("the scorer must be for the same model and acquisition.")
        elif not np.array_equal(scorer.delta_phi, delta_phi):
            raise ValueError("the scorer must score the domain's pool (or the given pool) itself.")
        self.scorer = scorer
        min_norm = self.config.min_delta_norm
        if min_norm is None:
            min_norm = domain.config.min_delta_norm
        self.min_norm = float(min_norm)
        self.spec = _Spec(
            world=domain.config.world,
            acquisition=self.acquisition,
            model=_surrogate_model(model, self.config.surrogate_beta),
            delta_scale=tuple(float(x) for x in domain.delta_scale),
            normalization=domain.normalization,
            pool_norm=float(domain.norm),
            min_norm=self.min_norm,
            margin=float(self.config.margin),
            penalty=float(self.config.penalty),
            optimize_start=bool(self.config.optimize_start),
            steps=int(self.config.steps),
            learning_rate=float(self.config.learning_rate),
        )

    def warm_up(self) -> None:
        """Compiles the ascent for every hypothesis count it can meet (:func:`support_sizes`).

        A server calls it at start-up, so that no participant waits for a compilation (a few
        seconds each) when their belief first narrows to 256 or 64 hypotheses.
        """
        num = self.domain.hypotheses.shape[0]
        for size in support_sizes(num, self.config.mass_tol):
            probs = np.zeros(num)
            probs[:size] = 1.0 / size
            self.synthesize(probs, None, np.random.default_rng(0))

    def exact_objective(self, belief_probs: np.ndarray, delta_phi: np.ndarray) -> np.ndarray:
        """The learner's float64 objective of queries ``(n, d)`` at a belief ``(H,)``: ``(n,)``."""
        return score_queries(
            self.acquisition, self.model, self.domain.hypotheses, delta_phi, belief_probs
        )

    def pool_candidates(self, belief_probs: np.ndarray, asked: np.ndarray | None) -> np.ndarray:
        """The pool queries worth starting from, best first, by the exact objective.

        The ``pool_starts`` best unasked queries by the scorer's float32 scores and every one
        within its near-tie window of the best, ordered by the exact objective (the lowest
        index first among equals); at least one.

        Args:
            belief_probs: ``(H,)``.
            asked: boolean ``(Q,)`` over :attr:`pool`, or None.

        Returns:
            Indices into the domain's pool.
        """
        scores = self.scorer.scores(belief_probs[None])[0]
        if asked is not None:
            scores = np.where(asked, -np.inf, scores)
        if not np.isfinite(scores).any():
            raise RuntimeError("the query pool is exhausted: every query has been asked.")
        top = float(scores.max())
        window = self.scorer.near_tie * max(1.0, abs(top))
        count = max(1, self.config.pool_starts)
        order = np.argsort(-scores, kind="stable")[:count]
        near = np.flatnonzero(scores >= top - window)
        candidates = self.pool[np.union1d(order, near)]
        exact = self.exact_objective(belief_probs, self.domain.delta_phi[candidates])
        ranked = np.lexsort((candidates, -exact))
        return candidates[ranked]

    def synthesize(
        self,
        belief_probs: np.ndarray,
        asked: np.ndarray | None = None,
        rng: np.random.Generator | int | None = 0,
    ) -> SynthesizedQuery:
        """The best query found for one belief (module docstring).

        Args:
            belief_probs: the belief over the domain's hypotheses, ``(H,)``.
            asked: pool queries already asked, boolean over :attr:`pool` (never warm
                starts or the answer).
            rng: the random restarts' stream (or a seed).

        Returns:
            The query; its ``objective`` is at least ``pool_objective``.
        """
        began = time.perf_counter()
        domain, config, world = self.domain, self.config, self.domain.config.world
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        probs = np.asarray(belief_probs, np.float64)
        pool = self.pool_candidates(probs, asked)
        best_pool = int(pool[0])
        warm = pool[: config.pool_starts]
        envs = np.concatenate(
            [domain.query_env[warm], rng.integers(0, len(self.train), config.random_starts)]
        )
        unit = rng.uniform(-1.0, 1.0, (config.random_starts, 2, world.horizon, 2))
        bounds = np.array([world.steer_bound, world.accel_bound])
        z0 = np.concatenate(
            [
                _to_z(
                    domain.train_actions[domain.query_env[warm][:, None], domain.query_pair[warm]],
                    world,
                ),
                _to_z(unit * bounds, world),
            ]
        )
        starts = self.train.starts[envs]
        others = self.train.other_states[envs]
        support = _support(probs, config.mass_tol)
        weights = probs[support] / probs[support].sum()
        f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
        z, s, _ = _ascend(
            f32(z0),
            f32(_to_s(starts, world)),
            f32(starts),
            f32(others),
            f32(domain.hypotheses[support]),
            f32(weights),
            spec=self.spec,
        )
        controls, found_starts, phi = (
            np.asarray(a, np.float64)
            for a in _deltas(z, s, f32(starts), f32(others), spec=self.spec)
        )
        raw = (phi[:, 0] - phi[:, 1]) / domain.delta_scale
        norms = np.linalg.norm(raw, axis=1)
        deltas = domain.query_delta(phi[:, 0], phi[:, 1])
        allowed = (norms > self.min_norm) & np.all(np.isfinite(deltas), axis=1)
        if self.criterion is not None:
            states = _states(found_starts, controls, world)
            allowed &= self.criterion.passes(visibility(states[:, 0], states[:, 1]))
        candidates = np.concatenate([domain.delta_phi[best_pool][None], deltas])
        exact = self.exact_objective(probs, candidates)
        pool_value = float(exact[0])
        exact = np.where(np.concatenate([[True], allowed]), exact, -np.inf)
        winner = int(np.argmax(exact))  # the pool query wins ties (index 0)
        if winner == 0:
            env = int(domain.query_env[best_pool])
            pair = domain.query_pair[best_pool]
            return SynthesizedQuery(
                delta_phi=domain.delta_phi[best_pool].copy(),
                controls=domain.train_actions[env, pair].copy(),
                start=self.train.starts[env].copy(),
                env=env,
                objective=pool_value,
                pool_query=best_pool,
                pool_objective=pool_value,
                synthesised=False,
                delta_norm=float(domain.delta_norm[best_pool]),
                seconds=time.perf_counter() - began,
            )
        k = winner - 1
        return SynthesizedQuery(
            delta_phi=deltas[k],
            controls=controls[k],
            start=found_starts[k],
            env=int(envs[k]),
            objective=float(exact[winner]),
            pool_query=best_pool,
            pool_objective=pool_value,
            synthesised=True,
            delta_norm=float(norms[k]),
            seconds=time.perf_counter() - began,
        )


def _states(starts: np.ndarray, controls: np.ndarray, world: World) -> np.ndarray:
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


@dataclass(frozen=True)
class SynthesisStep:
    """One step of a batch of runs of a :class:`SynthesisLearner`.

    Attributes:
        queries: the query each run asked.
        choices: ``(num_runs,)``; features: ``(num_runs,)``
            (:data:`~richpref.learning.observation.NO_FEATURE` for none).
    """

    queries: tuple[SynthesizedQuery, ...]
    choices: np.ndarray
    features: np.ndarray


class SynthesisLearner(RunCounts):
    """An active learner that asks synthesised queries instead of pool queries.

    The belief is the exact one over the domain's hypotheses (eq. 2), updated with each asked
    query's own ``delta_phi``; the pool serves as warm starts, and a pool query that wins a
    step is not offered again in that run. Otherwise as :class:`~richpref.learning.Learner`:
    one run or a batch (``num_runs``), each run with its own random stream.

    Args:
        domain: the built domain.
        model: the learner's model of the user.
        acquisition: the objective (not ``"random"``).
        num_runs: ``None`` for one run, or the size of a batch.
        prior: ``(H,)`` or ``(num_runs, H)``; uniform by default.
        seed: one seed, or one per run (as :class:`~richpref.learning.Learner` takes them).
        config: the synthesis settings.
        scorer: the pool's scorer for ``model`` and ``acquisition``, to share.
        criterion: a perceptibility criterion synthesised queries must pass (the study's).
    """

    def __init__(
        self,
        domain: Domain,
        model: ObservationModel,
        acquisition: str | Acquisition = "information_gain",
        *,
        num_runs: int | None = None,
        prior: np.ndarray | None = None,
        seed: int | np.random.SeedSequence | Sequence | None = 0,
        config: SynthesisConfig | None = None,
        scorer: PoolScorer | None = None,
        criterion: PerceptibilityCriterion | None = None,
    ) -> None:
        if num_runs is not None and (int(num_runs) != num_runs or num_runs < 1):
            raise ValueError(f"num_runs must be a positive integer or None, got {num_runs!r}.")
        self.synthesizer = QuerySynthesizer(
            domain, model, acquisition, config=config, scorer=scorer, criterion=criterion
        )
        self.domain, self.model = domain, model
        self.hypotheses = domain.hypotheses
        self._batched = num_runs is not None
        runs = 1 if num_runs is None else int(num_runs)
        self._rngs = [np.random.default_rng(s) for s in run_seeds(seed, runs)]
        self.log_belief = belief_lib.initial(self.hypotheses.shape[0], runs, prior)
        self.asked = np.zeros((runs, domain.delta_phi.shape[0]), dtype=bool)
        self.history: list[SynthesisStep] = []
        self._pending: tuple[SynthesizedQuery, ...] | None = None

    @property
    def probabilities(self) -> np.ndarray:
        """The belief, ``(H,)`` or ``(num_runs, H)``."""
        return self._out(belief_lib.probabilities(self.log_belief))

    def select(self) -> SynthesizedQuery | list[SynthesizedQuery]:
        """Synthesises each run's next query; :meth:`observe` expects its answer next."""
        probs = belief_lib.probabilities(self.log_belief)
        queries = tuple(
            self.synthesizer.synthesize(probs[run], self.asked[run], self._rngs[run])
            for run in range(self.num_runs)
        )
        self._pending = queries
        return list(queries) if self._batched else queries[0]

    def observe(self, choice, feature=None, query_index=None) -> None:
        """Updates the belief with the answers to the pending queries (eq. 2).

        Args:
            choice: 0 (A) or 1 (B); ``(num_runs,)`` when batched.
            feature: a feature index, or ``None`` /
                :data:`~richpref.learning.observation.NO_FEATURE` for none.
            query_index: must be None: the answered queries are the ones :meth:`select`
                synthesised (the :class:`~richpref.learning.ActiveLearner` signature).

        Raises:
            ValueError: for no pending query, a ``query_index``, or answers of the wrong
                shape or range.
            ImpossibleObservationError: when an answer has zero likelihood everywhere.
        """
        if query_index is not None:
            raise ValueError(
                "a synthesising learner observes the answers to the queries it synthesised; "
                "it takes no query_index."
            )
        if self._pending is None:
            raise ValueError("no query is pending: call select() first.")
        runs = self.num_runs
        if feature is not None:
            feature = np.reshape(np.asarray(feature, dtype=object), -1)
        choices, features = check_answers(
            self.model, np.reshape(choice, -1), feature, self.hypotheses.shape[1], (runs,)
        )
        delta = np.stack([q.delta_phi for q in self._pending])
        self.log_belief = belief_lib.replay(
            self.model,
            self.hypotheses,
            delta,
            np.arange(runs)[:, None],
            choices[:, None],
            features[:, None],
            log_prior=self.log_belief,
        )
        for run, query in enumerate(self._pending):
            if not query.synthesised:
                self.asked[run, query.pool_query] = True
        self.history.append(SynthesisStep(self._pending, choices, features))
        self._pending = None
