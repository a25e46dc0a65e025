"""Building the driving domain's arrays: scales, plausible rewards, the query pool, regret tables.

Units. Raw feature counts differ by orders of magnitude (``reverse`` is tiny, ``road`` is
about 5), so every reward is computed on scaled features ``Phi / scale``, where ``scale`` is
the per-feature standard deviation of Phi over random control sequences (uniform within the
bounds) in the training environments: derived from the data, independent of any reward.
The authors then "scaled delta_phi to norm <= 1", which admits several readings, chosen by
``delta_normalization``:

* ``"unit"`` (default): each query's scaled difference is divided by its norm. ``theta .
  delta_phi`` is then of order one and the paper's betas (estimated in such units) keep their
  meaning.
* ``"clip"``: divided by ``max(1, |delta_phi|)``. A quarter of the default pool then has
  ``|delta_phi| < 0.13`` (near-identical trajectory pairs); with noisy users, expected volume
  removal prefers exactly those (every hypothesis predicts ~50/50 on them, which maximises
  ``sum p̄ (1 - p̄)``) and learns nothing, unlike in the paper; information gain is unaffected.
* ``"max"``: every difference divided by the pool's largest norm: rewards stay exactly linear
  across queries, but the median difference is ~0.1 and beta_c = 1.6 answers are nearly
  random.

The authors' own reading (``units="authors"``, for reproducing their code, not the default):
trajectories are optimised on the raw features (``scale`` is all ones, so regret tables are in
raw units, as in their test sets) and each query's raw difference is divided by their fixed
per-feature scales :data:`~richpref.authors.AUTHORS_DELTA_SCALES` before normalisation; with
``delta_normalization="clip"``, ``min_delta_norm=0`` and ``World(reverse_feature="authors")``
this is their ``k / max(1, |k|)`` (:data:`AUTHORS_DOMAIN` in ``experiments.presets``).

Regret tables are in ``Phi / scale / norm`` units (``norm`` = 1 except for ``"max"``, where it
is the largest norm). ``scale``, ``norm`` and each query's scaled norm ``delta_norm`` are
stored with the artifact.

Steps (:func:`build_domain`):

1. training environments (default 40) and test situations (10 environments x 4 starts);
2. scales from random controls;
3. "plausible" rewards (default 19), rejection-sampled from the hypotheses: in (nearly) every
   training environment their optimal trajectory does not hit the other car, stays on the
   road and moves forward;
4. the pool: in each training environment, every pair of the distinct optimal trajectories of
   the plausible rewards, minus pairs whose difference is negligible;
5. regret tables: every hypothesis' optimal trajectory in every test situation.

After step 5 each hypothesis' trajectory is replaced by the best one found for any hypothesis
(:func:`best_known`), which repairs the optimiser's local optima where regret depends on them.
The pool's trajectories are left as optimised: polishing them too would make many rewards
share a trajectory and collapse the pool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import numpy as np

from richpref.authors import AUTHORS_DELTA_SCALES
from richpref.domains.build import best_known, pool_pairs
from richpref.domains.domain import Domain
from richpref.domains.seeds import SeedStreams
from richpref.driving.dynamics import rollout_batch
from richpref.driving.extension import DrivingExtension, assemble, solve
from richpref.driving.features import trajectory_features
from richpref.driving.hypotheses import HYPOTHESIS_SETS, HypothesisSet, choose_ground_truths
from richpref.driving.scenarios import Environments, generate_environments, with_start_states
from richpref.driving.world import World

FORWARD_TOL = 1e-3
"""A step moving back along the road by more than this is not "moving forward"."""

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: called as work completes."""

Units = Literal["random-controls", "authors"]
"""Which scales rewards and query differences use (module docstring)."""

DeltaNormalization = Literal["unit", "clip", "max"]
"""How each query's scaled difference is brought to norm at most one (module docstring)."""

_NORMALIZATIONS = {  # norms (P,) -> (each query's divisor (P,), the regret tables' norm)
    "unit": lambda norms: (norms, 1.0),
    "clip": lambda norms: (np.maximum(1, norms), 1.0),
    "max": lambda norms: (np.full_like(norms, norms.max()), float(norms.max())),
}


@dataclass(frozen=True)
class OptimizerConfig:
    """Settings of :func:`~richpref.driving.optimizer.optimize_trajectories` (see there).

    The defaults: the best 8 of the maneuvers and 512 random sequences explored by 10 L-BFGS
    iterations each, the best of them converged by projected Newton to a relative tolerance
    of 1e-6 (at most 30 iterations). ``benchmarks/bench_pool.py`` measures the optimality gap.
    """

    num_restarts: int = 8
    num_samples: int = 512
    iterations: int = 10
    linesearch_steps: int = 10
    polish_restarts: int = 1
    polish_steps: int = 30
    tolerance: float = 1e-6


@dataclass(frozen=True)
class DomainConfig:
    """Everything that determines a built driving domain (and its artifact's hash).

    Attributes:
        num_train_envs: environments whose pairs form the query pool.
        num_test_envs: test environments for regret.
        test_starts_per_env: user start states per test environment.
        num_hypotheses: size of the hypothesis set.
        hypotheses: ``"grid"`` (the authors' plausible grid) or ``"sphere"`` (uniform).
        num_plausible: reward functions whose optimal trajectories make up the queries.
        min_plausible_fraction: a candidate reward is plausible when its optimal trajectory
            is plausible (:func:`trajectory_is_plausible`) in at least this fraction of the
            training environments.
        num_truths: ground truths drawn from the hypotheses.
        min_delta_norm: pairs whose scaled difference ``|(Phi_A - Phi_B) / scale|`` is at most
            this are dropped as negligible (0.1: a tenth of one feature's spread). Without
            it, near-identical pairs would become full-strength queries once normalised.
            0 keeps every pair of distinct trajectories (the authors' learning scripts).
        units: ``"random-controls"`` (rewards and differences in units of each feature's
            spread over random controls; ours) or ``"authors"`` (rewards on raw features,
            differences divided by :data:`~richpref.authors.AUTHORS_DELTA_SCALES`); see the
            module docstring.
        delta_normalization: ``"unit"`` (each query's difference divided by its norm),
            ``"clip"`` (by ``max(1, norm)``) or ``"max"`` (all by the largest norm); see the
            module docstring.
        scale_samples: random control sequences per training environment for the scales.
        max_plausible_candidates: give up after testing this many candidate rewards.
        seed: the seed of every random choice.
        world: the simulator's constants.
        optimizer: trajectory optimiser settings.
    """

    num_train_envs: int = 40
    num_test_envs: int = 10
    test_starts_per_env: int = 4
    num_hypotheses: int = 2000
    hypotheses: HypothesisSet = "grid"
    num_plausible: int = 19
    min_plausible_fraction: float = 0.9
    num_truths: int = 20
    min_delta_norm: float = 0.1
    units: Units = "random-controls"
    delta_normalization: DeltaNormalization = "unit"
    scale_samples: int = 1000
    max_plausible_candidates: int = 2000
    seed: int = 0
    world: World = field(default_factory=World)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)

    def __post_init__(self) -> None:
        positive = (
            "num_train_envs",
            "num_test_envs",
            "test_starts_per_env",
            "num_hypotheses",
            "num_truths",
            "scale_samples",
            "max_plausible_candidates",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")
        if not isinstance(self.num_plausible, int) or self.num_plausible < 2:
            raise ValueError(f"num_plausible must be an integer >= 2, got {self.num_plausible!r}.")
        if not 0 < self.min_plausible_fraction <= 1:
            raise ValueError("min_plausible_fraction must be in (0, 1].")
        if not self.min_delta_norm >= 0:
            raise ValueError(f"min_delta_norm must be >= 0, got {self.min_delta_norm!r}.")
        choices = {
            "delta_normalization": DeltaNormalization,
            "hypotheses": HypothesisSet,
            "units": Units,
        }
        for name, kind in choices.items():
            allowed, value = get_args(kind), getattr(self, name)
            if value not in allowed:
                listed = ", ".join(map(repr, allowed[:-1])) + f" or {allowed[-1]!r}"
                raise ValueError(f"{name} must be {listed}, got {value!r}.")
        if self.num_truths > self.num_hypotheses:
            raise ValueError("num_truths must not exceed num_hypotheses.")


_features_batch = jax.jit(jax.vmap(trajectory_features, in_axes=(0, 0, 0, None)), static_argnums=3)


def feature_scales(envs: Environments, world: World, num_samples: int, seed: int) -> np.ndarray:
    """Per-feature standard deviation of Phi over random controls in ``envs``, ``(7,)``.

    Raises:
        ValueError: if a feature never varies (its scale would be zero).
    """
    rng = np.random.default_rng(seed)
    bounds = np.array([world.steer_bound, world.accel_bound])
    n = len(envs) * num_samples
    controls = rng.uniform(-1, 1, (n, world.horizon, 2)) * bounds
    index = np.repeat(np.arange(len(envs)), num_samples)
    features = np.asarray(
        _features_batch(
            jnp.asarray(envs.starts[index], jnp.float32),
            jnp.asarray(controls, jnp.float32),
            jnp.asarray(envs.other_states[index], jnp.float32),
            world,
        ),
        dtype=np.float64,
    )
    scale = features.std(axis=0)
    if np.any(scale <= 0):
        raise ValueError(f"a feature does not vary over random controls: scales {scale}.")
    return scale


def trajectory_is_plausible(
    start: np.ndarray, controls: np.ndarray, other_states: np.ndarray, world: World
) -> np.ndarray:
    """Whether trajectories avoid the other car, stay on the road and move forward.

    Args:
        start: the user car's start states, ``(N, 4)``.
        controls: ``(N, T, 2)``.
        other_states: the other car's states, ``(N, T, 4)``.
        world: the constants.

    Returns:
        Boolean ``(N,)``. "Hits the other car" means entering the ellipse with semi-axes
        ``car_length_scale`` (along its heading) and ``car_width_scale`` (across it); "on the
        road" means ``|x| <= road_half_width`` at every step; "forward" means net progress
        along the road and no step back by more than :data:`FORWARD_TOL`.
    """
    states = np.asarray(
        rollout_batch(jnp.asarray(start, jnp.float32), jnp.asarray(controls, jnp.float32), world)
    )
    dx = states[..., 0] - other_states[..., 0]
    dy = states[..., 1] - other_states[..., 1]
    h = other_states[..., 2]
    along = dx * np.cos(h) + dy * np.sin(h)
    across = -dx * np.sin(h) + dy * np.cos(h)
    inside = (along / world.car_length_scale) ** 2 + (across / world.car_width_scale) ** 2 < 1
    on_road = np.abs(states[..., 0]) <= world.road_half_width
    step_y = np.diff(np.concatenate([start[:, None, 1], states[..., 1]], axis=1), axis=1)
    forward = (step_y >= -FORWARD_TOL).all(axis=1) & (step_y.sum(axis=1) > 0)
    return ~inside.any(axis=1) & on_road.all(axis=1) & forward


def build_domain(config: DomainConfig | None = None, progress: Progress | None = None) -> Domain:
    """Builds the whole domain from its config (deterministic for a seed).

    Args:
        config: the settings (defaults: the paper's sizes).
        progress: called as ``progress(stage, done, total)``.

    Returns:
        The domain.

    Raises:
        RuntimeError: if too few plausible rewards are found.
    """
    config = config or DomainConfig()
    report = progress or (lambda stage, done, total: None)
    world, seed = config.world, config.seed
    streams = SeedStreams(seed, positional=DRIVING_STREAMS)
    train = generate_environments(config.num_train_envs, world, seed=streams["train_envs"])
    test_envs = generate_environments(config.num_test_envs, world, seed=streams["test_envs"])
    test = with_start_states(
        test_envs, config.test_starts_per_env, world, seed=streams["test_starts"]
    )
    if config.units == "authors":
        scale, delta_scale = np.ones(len(AUTHORS_DELTA_SCALES)), np.array(AUTHORS_DELTA_SCALES)
    else:
        scale = feature_scales(train, world, config.scale_samples, streams["scales"])
        delta_scale = scale
    hypotheses = HYPOTHESIS_SETS[config.hypotheses](
        config.num_hypotheses, seed=streams["hypotheses"]
    )
    truths = choose_ground_truths(len(hypotheses), config.num_truths, seed=streams["truths"])

    plausible, controls, features = _plausible_rewards(hypotheses, train, scale, config, report)
    query_env, query_pair, delta = pool_pairs(features, delta_scale, config.min_delta_norm)
    delta_norm = np.linalg.norm(delta, axis=1)
    divisor, norm = _NORMALIZATIONS[config.delta_normalization](delta_norm)
    delta_phi = delta / divisor[:, None]

    num_h, num_s = len(hypotheses), len(test)
    test_features = np.empty((num_h, num_s, 7))
    test_controls = np.empty((num_h, num_s, world.horizon, 2))
    block = max(1, 8192 // num_s)
    for start in range(0, num_h, block):
        rows = np.arange(start, min(start + block, num_h))
        h_index = np.repeat(rows, num_s)
        s_index = np.tile(np.arange(num_s), rows.size)
        solution = solve(
            hypotheses[h_index] / scale, test, s_index, config, streams["regret"] + start
        )
        test_features[rows] = (solution.features / scale / norm).reshape(rows.size, num_s, 7)
        test_controls[rows] = solution.controls.reshape(rows.size, num_s, world.horizon, 2)
        report("regret tables", int(rows[-1]) + 1, num_h)
    best = best_known(hypotheses, test_features)  # (H, S)
    situations = np.arange(num_s)[None, :]
    test_features, test_controls = test_features[best, situations], test_controls[best, situations]
    return assemble(
        config,
        DrivingExtension(train, test),
        scale=scale,
        norm=norm,
        hypotheses=hypotheses,
        truths=truths,
        plausible=plausible,
        train_actions=controls,
        train_features=features,
        query_env=query_env,
        query_pair=query_pair,
        delta_phi=delta_phi,
        delta_norm=delta_norm,
        test_features=test_features,
        test_actions=test_controls,
    )


DRIVING_STREAMS = (
    "train_envs",
    "test_envs",
    "test_starts",
    "scales",
    "hypotheses",
    "truths",
    "regret",
    "plausible_order",
    "plausible",
)
"""The purposes the driving build drew seeds for by position (frozen:
:mod:`~richpref.domains.seeds`); a new purpose gets its seed by name."""


def _plausible_rewards(hypotheses, train: Environments, scale, config: DomainConfig, report):
    """Rejection-samples ``num_plausible`` rewards; returns them with their trajectories."""
    streams = SeedStreams(config.seed, positional=DRIVING_STREAMS)
    rng = streams.rng("plausible_order")
    order = rng.permutation(len(hypotheses))[: config.max_plausible_candidates]
    num_e, world = len(train), config.world
    accepted, controls, features = [], [], []
    batch = max(1, 4096 // num_e)
    tested, best_fraction = 0, 0.0
    for start in range(0, order.size, batch):
        candidates = order[start : start + batch]
        c_index = np.repeat(candidates, num_e)
        e_index = np.tile(np.arange(num_e), candidates.size)
        solution = solve(
            hypotheses[c_index] / scale, train, e_index, config, streams["plausible"] + start
        )
        ok = trajectory_is_plausible(
            train.starts[e_index], solution.controls, train.other_states[e_index], world
        ).reshape(candidates.size, num_e)
        sol_controls = solution.controls.reshape(candidates.size, num_e, world.horizon, 2)
        sol_features = solution.features.reshape(candidates.size, num_e, 7)
        best_fraction = max(best_fraction, float(ok.mean(axis=1).max()))
        for k in np.flatnonzero(ok.mean(axis=1) >= config.min_plausible_fraction):
            if len(accepted) < config.num_plausible:
                accepted.append(candidates[k])
                controls.append(sol_controls[k])
                features.append(sol_features[k])
        tested += candidates.size
        report("plausible rewards", len(accepted), config.num_plausible)
        if len(accepted) >= config.num_plausible:
            break
    if len(accepted) < config.num_plausible:
        raise RuntimeError(
            f"found only {len(accepted)} plausible rewards among {tested} candidates (the best "
            f"was plausible in {best_fraction:.0%} of the training environments, "
            f"min_plausible_fraction is {config.min_plausible_fraction:.0%}); lower "
            "min_plausible_fraction or num_plausible, or raise max_plausible_candidates."
        )
    return (
        hypotheses[np.array(accepted)],
        np.stack(controls, axis=1),  # (E, K, T, 2)
        np.stack(features, axis=1),  # (E, K, 7)
    )
