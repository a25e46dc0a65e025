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
from dataclasses import asdict, dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from richpref.domains.domain import Domain
from richpref.driving.dynamics import rollout_batch
from richpref.driving.extension import driving_parts
from richpref.driving.perceptibility import PerceptibilityCriterion, visibility
from richpref.driving.synthesis_objective import (
    SynthesisSpec,
    ascend,
    belief_support,
    candidate_deltas,
    rolled_out,
    support_sizes,
    surrogate_model,
    to_s,
    to_z,
)
from richpref.driving.world import World
from richpref.learning.acquisition import Acquisition, get_acquisition, score_queries
from richpref.learning.observation import ObservationModel
from richpref.learning.scoring import PoolScorer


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
        self.spec = SynthesisSpec(
            world=domain.config.world,
            acquisition=self.acquisition,
            model=surrogate_model(model, self.config.surrogate_beta),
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
                to_z(
                    domain.train_actions[domain.query_env[warm][:, None], domain.query_pair[warm]],
                    world,
                ),
                to_z(unit * bounds, world),
            ]
        )
        starts = self.train.starts[envs]
        others = self.train.other_states[envs]
        support = belief_support(probs, config.mass_tol)
        weights = probs[support] / probs[support].sum()
        f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
        z, s, _ = ascend(
            f32(z0),
            f32(to_s(starts, world)),
            f32(starts),
            f32(others),
            f32(domain.hypotheses[support]),
            f32(weights),
            spec=self.spec,
        )
        controls, found_starts, phi = (
            np.asarray(a, np.float64)
            for a in candidate_deltas(z, s, f32(starts), f32(others), spec=self.spec)
        )
        raw = (phi[:, 0] - phi[:, 1]) / domain.delta_scale
        norms = np.linalg.norm(raw, axis=1)
        deltas = domain.query_delta(phi[:, 0], phi[:, 1])
        allowed = (norms > self.min_norm) & np.all(np.isfinite(deltas), axis=1)
        if self.criterion is not None:
            states = rolled_out(found_starts, controls, world)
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
