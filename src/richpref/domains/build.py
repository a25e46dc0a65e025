"""Building any domain's arrays: scales, plausible rewards, the query pool, regret tables.

The recipe of the driving domain (:mod:`richpref.driving.pool`), for any
:class:`~richpref.domains.protocol.TrajectorySource`:

1. training and test situations from the seed;
2. per-feature scales: the standard deviation of Phi over uniformly random action sequences
   in the training situations (a feature that never varies is an error);
3. hypotheses uniform on the unit sphere, ground truths among them, and ``num_plausible``
   further rewards ("plausible": drawn the same way; a source may restrict them);
4. the pool: in each training situation, every pair of the distinct optimal trajectories of
   the plausible rewards whose scaled difference has norm above ``min_delta_norm``, each
   difference divided by its norm (the driving domain's default ``"unit"`` reading);
5. regret tables: every hypothesis' optimal trajectory in every test situation, then each
   replaced by the best one found for any hypothesis (:func:`best_known`), so regret is never
   negative.

Trajectories are optimised by the cross-entropy method over open-loop action sequences
(:func:`cem_optimize`), seeded: any simulator works, none needs gradients.

Shapes: ``E`` training situations, ``S`` test situations, ``K`` plausible rewards, ``H``
hypotheses, ``P`` queries, ``T`` horizon, ``A`` action dimension, ``d`` features.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from richpref.domains.domain import Domain
from richpref.domains.protocol import TrajectorySource, check_source
from richpref.domains.seeds import SeedStreams
from richpref.learning.particles import sample_sphere

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: called as work completes."""


@dataclass(frozen=True)
class CEMConfig:
    """Settings of :func:`cem_optimize`.

    Attributes:
        population: action sequences sampled per iteration.
        elites: the best of them that the next sampling distribution is fitted to.
        iterations: sampling rounds.
        init_std: the first round's standard deviation, as a fraction of each action's range.
        min_std: the standard deviation never shrinks below this fraction of the range.
    """

    population: int = 32
    elites: int = 6
    iterations: int = 4
    init_std: float = 0.5
    min_std: float = 0.02

    def __post_init__(self) -> None:
        for name in ("population", "elites", "iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"CEMConfig.{name} must be a positive integer, got {value!r}.")
        if self.elites > self.population:
            raise ValueError("CEMConfig.elites must not exceed population.")
        if not (0 < self.min_std <= self.init_std):
            raise ValueError("CEMConfig needs 0 < min_std <= init_std.")


def cem_optimize(
    source: TrajectorySource,
    situation: int,
    weights: np.ndarray,
    config: CEMConfig,
    rng: np.random.Generator,
    initial: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The action sequence maximising ``weights . Phi`` in one situation, by cross-entropy.

    Args:
        source: the domain.
        situation: the situation id.
        weights: the reward on raw features (``theta / scale``), ``(d,)``.
        config: population, elites, iterations, spreads.
        rng: the stream of the sampled sequences.
        initial: action sequences ``(n, T, A)`` evaluated in the first round besides the
            samples (e.g. the best found for another reward), or None.

    Returns:
        ``(actions (T, A), features (d,))`` of the best sequence evaluated.
    """
    low, high = np.asarray(source.action_low, float), np.asarray(source.action_high, float)
    span = high - low
    shape = (source.horizon, low.size)
    mean = np.broadcast_to((low + high) / 2, shape).copy()
    std = np.broadcast_to(span * config.init_std, shape).copy()
    best_actions, best_features, best_value = None, None, -np.inf
    for round_ in range(config.iterations):
        samples = np.clip(mean + std * rng.standard_normal((config.population, *shape)), low, high)
        if round_ == 0 and initial is not None:
            samples = np.concatenate([np.clip(initial, low, high), samples])
        features = np.stack([source.features(source.rollout(situation, a)) for a in samples])
        values = features @ weights
        order = np.argsort(-values, kind="stable")
        if values[order[0]] > best_value:
            best_value = float(values[order[0]])
            best_actions, best_features = samples[order[0]], features[order[0]]
        elite = samples[order[: config.elites]]
        mean = elite.mean(axis=0)
        std = np.maximum(elite.std(axis=0), span * config.min_std)
    return best_actions, best_features


def random_features(
    source: TrajectorySource, situations: np.ndarray, num_samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Phi of uniform random action sequences in each situation, ``(S, num_samples, d)``.

    The sequences are drawn from ``rng`` situation by situation, each action uniform in the
    source's bounds.
    """
    low, high = np.asarray(source.action_low, float), np.asarray(source.action_high, float)
    rows = [
        [
            source.features(
                source.rollout(int(situation), rng.uniform(low, high, (source.horizon, low.size)))
            )
            for _ in range(num_samples)
        ]
        for situation in situations
    ]
    return np.array(rows, dtype=np.float64).reshape(len(situations), num_samples, -1)


def random_test_features(domain, num_samples: int, seed: int) -> np.ndarray:
    """The random policy's features: the mean Phi of random sequences per test situation.

    In the regret tables' units, ``Phi / scale / norm``, as ``Domain.test_features``.

    Args:
        domain: a built :class:`~richpref.domains.domain.Domain` with its source.
        num_samples: random sequences per test situation.
        seed: the seed of the sequences.

    Returns:
        ``(S, d)``.
    """
    rng = np.random.default_rng(seed)
    raw = random_features(domain.source, domain.test_situations, num_samples, rng)
    return raw.mean(axis=1) / domain.scale / domain.norm


def feature_scales(
    source: TrajectorySource, situations: np.ndarray, num_samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Per-feature standard deviation of Phi over uniform random action sequences, ``(d,)``.

    Raises:
        ValueError: naming a feature that never varies.
    """
    rows = random_features(source, situations, num_samples, rng)
    scale = np.std(rows.reshape(-1, rows.shape[-1]), axis=0)
    flat = [n for n, s in zip(source.feature_names, scale, strict=True) if not s > 0]
    if flat:
        raise ValueError(
            f"feature(s) {', '.join(flat)} never vary over random actions: their scale would "
            "be zero; drop them or make them depend on the trajectory."
        )
    return scale


def best_known(thetas: np.ndarray, features: np.ndarray, block: int = 256) -> np.ndarray:
    """For each reward and situation, the index of the best trajectory found for any reward.

    The optimiser is local: the trajectory it found for one reward can be beaten, under that
    reward, by one it found for another. Swapping in the best known trajectory makes every
    stored trajectory the best among all computed ones for its reward, so that regret against
    the truth's own trajectory is never negative.

    Args:
        thetas: ``(N, d)``, the rewards (in the units of ``features``).
        features: ``(N, S, d)``, the trajectory found for each reward in each situation.
        block: rewards per chunk (bounds memory at ``block * N * S`` floats).

    Returns:
        ``(N, S)`` indices into axis 0 of ``features``; ``i`` itself where its own is best.
    """
    num, num_s = features.shape[:2]
    out = np.empty((num, num_s), dtype=np.int64)
    for start in range(0, num, block):
        rows = np.arange(start, min(start + block, num))
        rewards = np.einsum("rd,ksd->rks", thetas[rows], features)  # (r, N, S)
        own = rewards[np.arange(rows.size), rows]  # (r, S)
        better = rewards.max(axis=1) > own + 1e-12
        out[rows] = np.where(better, rewards.argmax(axis=1), rows[:, None])
    return out


def pool_pairs(features: np.ndarray, scale: np.ndarray, min_delta_norm: float):
    """Each situation's pairs (a < b) of distinct trajectories with a non-negligible difference.

    Several rewards can share one trajectory; only the first reward of each distinct
    trajectory is paired, so no two queries of a situation ask the same comparison (nor its
    mirror image). Pairs whose scaled difference has norm at most ``min_delta_norm`` are
    dropped.

    Args:
        features: raw Phi of each reward's trajectory in each situation, ``(E, K, d)``.
        scale: what each feature difference is divided by, ``(d,)``.
        min_delta_norm: the smallest scaled norm kept (exclusive).

    Returns:
        ``(query_env (P,), query_pair (P, 2), delta (P, d))``, the differences scaled but
        not normalised.
    """
    env_out, pair_out, delta_out = [], [], []
    for env in range(features.shape[0]):
        _, first = np.unique(features[env], axis=0, return_index=True)
        distinct = np.sort(first)
        a, b = np.triu_indices(distinct.size, k=1)
        a, b = distinct[a], distinct[b]
        delta = (features[env, a] - features[env, b]) / scale
        keep = np.linalg.norm(delta, axis=1) > min_delta_norm
        env_out.append(np.full(int(keep.sum()), env))
        pair_out.append(np.stack([a[keep], b[keep]], axis=1))
        delta_out.append(delta[keep])
    return np.concatenate(env_out), np.concatenate(pair_out), np.concatenate(delta_out)


@dataclass(frozen=True)
class FeatureDomainConfig:
    """Everything that determines a built domain besides its source.

    Attributes:
        num_train_situations: situations whose pairs form the query pool.
        num_test_situations: situations for regret.
        num_hypotheses: hypotheses, uniform on the unit sphere.
        num_truths: ground truths drawn from the hypotheses.
        num_plausible: rewards whose optimal trajectories make up the queries.
        min_delta_norm: pairs whose scaled difference is at most this are dropped.
        scale_samples: random action sequences per training situation for the scales.
        cem: the optimiser's settings.
        seed: the seed of every random choice.
    """

    num_train_situations: int = 10
    num_test_situations: int = 6
    num_hypotheses: int = 200
    num_truths: int = 10
    num_plausible: int = 8
    min_delta_norm: float = 0.1
    scale_samples: int = 32
    cem: CEMConfig = field(default_factory=CEMConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        names = (
            "num_train_situations",
            "num_test_situations",
            "num_hypotheses",
            "num_truths",
            "scale_samples",
        )
        for name in names:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")
        if not isinstance(self.num_plausible, int) or self.num_plausible < 2:
            raise ValueError(f"num_plausible must be an integer >= 2, got {self.num_plausible!r}.")
        if self.num_truths > self.num_hypotheses:
            raise ValueError("num_truths must not exceed num_hypotheses.")
        if not self.min_delta_norm >= 0:
            raise ValueError(f"min_delta_norm must be >= 0, got {self.min_delta_norm!r}.")


GENERIC_STREAMS = (
    "train_situations",
    "test_situations",
    "scales",
    "hypotheses",
    "truths",
    "plausible",
    "pool",
    "regret",
)
"""The purposes the generic build drew seeds for by position (frozen: :mod:`~richpref.domains.
seeds`); a new purpose gets its seed by name."""


def build_feature_domain(
    source: TrajectorySource,
    config: FeatureDomainConfig | None = None,
    progress: Progress | None = None,
) -> Domain:
    """Builds a domain's pool, hypotheses and regret tables (module docstring).

    Args:
        source: the domain (:class:`~richpref.domains.protocol.TrajectorySource`).
        config: the sizes and the seed.
        progress: called as ``progress(stage, done, total)``.

    Returns:
        The built domain; the same source, config and seed give the same arrays.

    Raises:
        ValueError: for a source that does not follow the protocol, a feature that never
            varies, or a pool left empty by ``min_delta_norm``.
    """
    source = check_source(source)
    config = config or FeatureDomainConfig()
    report = progress or (lambda stage, done, total: None)
    streams = SeedStreams(config.seed, positional=GENERIC_STREAMS)
    train = np.asarray(
        source.situations(config.num_train_situations, streams["train_situations"]), np.int64
    )
    test = np.asarray(
        source.situations(config.num_test_situations, streams["test_situations"]), np.int64
    )
    d = len(source.feature_names)
    report("scales", 0, 1)
    scale = feature_scales(source, train, config.scale_samples, streams.rng("scales"))
    report("scales", 1, 1)
    hypotheses = sample_sphere(config.num_hypotheses, d, rng=streams.rng("hypotheses"))
    truths = np.sort(
        streams.rng("truths").choice(config.num_hypotheses, config.num_truths, replace=False)
    )
    plausible = sample_sphere(config.num_plausible, d, rng=streams.rng("plausible"))

    num_e, num_k = train.size, config.num_plausible
    horizon, num_a = source.horizon, np.asarray(source.action_low).size
    train_actions = np.empty((num_e, num_k, horizon, num_a))
    train_features = np.empty((num_e, num_k, d))
    rng = streams.rng("pool")
    for e, situation in enumerate(train):
        for k in range(num_k):
            train_actions[e, k], train_features[e, k] = cem_optimize(
                source, int(situation), plausible[k] / scale, config.cem, rng
            )
            report("pool", e * num_k + k + 1, num_e * num_k)
    query_env, query_pair, delta = pool_pairs(train_features, scale, config.min_delta_norm)
    if query_env.size == 0:
        raise ValueError(
            "no pair of optimal trajectories differs by more than min_delta_norm="
            f"{config.min_delta_norm}: lower it, or raise num_plausible or num_train_situations."
        )
    delta_norm = np.linalg.norm(delta, axis=1)
    delta_phi = delta / delta_norm[:, None]

    num_h, num_s = config.num_hypotheses, test.size
    test_features = np.empty((num_h, num_s, d))
    test_actions = np.empty((num_h, num_s, horizon, num_a))
    rng = streams.rng("regret")
    for h in range(num_h):
        for s, situation in enumerate(test):
            actions, features = cem_optimize(
                source, int(situation), hypotheses[h] / scale, config.cem, rng
            )
            test_actions[h, s], test_features[h, s] = actions, features / scale
        report("regret tables", h + 1, num_h)
    best = best_known(hypotheses, test_features)
    situations = np.arange(num_s)[None, :]
    return Domain(
        config=config,
        source=source,
        scale=scale,
        hypotheses=hypotheses,
        truths=truths,
        plausible=plausible,
        train_situations=train,
        test_situations=test,
        train_actions=train_actions,
        train_features=train_features,
        query_env=query_env,
        query_pair=query_pair,
        delta_phi=delta_phi,
        delta_norm=delta_norm,
        test_features=test_features[best, situations],
        test_actions=test_actions[best, situations],
    )
