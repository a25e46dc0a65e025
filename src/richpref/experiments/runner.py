"""Running simulated users against learners on the driving domain: one task, many runs.

A run is (preset, arm, ground truth, seed). A :class:`Task` is a batch of runs of one arm;
they share the pool and the learner's model, so one batched
:class:`~richpref.learning.Learner` advances them all together. :func:`execute` turns a task
into a tidy table with one row per run and query count (0 to ``num_queries``), carrying every
config field needed to group it. Every random choice of a run flows from its own seed
sequence ``[seed, truth, arm hash]``, so a run's numbers do not depend on how runs are batched
or where they execute (a domain draw beyond the first adds its number).

One piece a little above 500 lines: the task (its key, its truths and seeds) and how it is
run and checked against its scale must agree, or a resumed run would mix tasks.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from richpref.domains import artifact as domain_artifact
from richpref.domains.domain import Domain
from richpref.driving.synthesis_learner import SynthesisLearner
from richpref.experiments.presets import Arm, Preset, Scale, stable_hash
from richpref.experiments.users import SimulatedUser, answer_batch
from richpref.learning import NO_FEATURE, PoolScorer, make_learner
from richpref.learning.metrics import close_mass, truth_measures
from richpref.paper import MEASURES
from richpref.toy import ToyDomain

RESULTS_VERSION = 3
"""Part of every task key: bump it when a code change alters results, so old shards are redone."""


@dataclass(frozen=True)
class Task:
    """A batch of runs of one arm.

    Attributes:
        preset: the preset's name.
        arm: the condition.
        truths: ground-truth hypothesis indices, one per run.
        seeds: seeds, one per run.
        num_queries: answers per run.
        artifact: the driving artifact directory.
        domain_hash: the artifact's config hash (part of the task's key).
        truth_source: ``"hypotheses"`` (``truths`` index the domain's hypotheses),
            ``"sphere"`` (``truths`` number ground truths drawn on the sphere,
            :func:`sphere_truths`) or ``"cone"`` (drawn on the part of the sphere where every
            weight has the sign all hypotheses give it, :func:`hypothesis_signs`).
        domain: the domain draw (0, 1, ...) of a preset that runs on several
            (:attr:`~richpref.experiments.presets.Scale.domains`), ``None`` for one; its
            results carry it in a ``domain`` column.
    """

    preset: str
    arm: Arm
    truths: tuple[int, ...]
    seeds: tuple[int, ...]
    num_queries: int
    artifact: str
    domain_hash: str
    truth_source: str = "hypotheses"
    domain: int | None = None

    @property
    def key(self) -> str:
        """A hash of everything that determines the task's results."""
        fields = {
            "preset": self.preset,
            "arm": self.arm.describe(),
            "truths": list(self.truths),
            "seeds": list(self.seeds),
            "num_queries": self.num_queries,
            "domain": self.domain_hash,
            "version": RESULTS_VERSION,
        }
        if self.truth_source != "hypotheses":
            fields["truth_source"] = self.truth_source
        if self.domain is not None:  # only when set: single-domain keys stay as they were
            fields["domain_draw"] = self.domain
        return stable_hash(fields)[:24]


def arm_hash(arm: Arm) -> int:
    """A stable 64-bit integer for an arm's config (part of each run's seed)."""
    return int(stable_hash(arm.describe())[:16], 16)


@dataclass(frozen=True)
class TaskResult:
    """What a task produces.

    Attributes:
        measures: one row per run and query count (see :func:`execute`).
        beliefs: the final belief of every run with seed 0: one row per (run, hypothesis) with
            its probability and its dot product with the run's ground truth (for the paper's
            scatter plots).
    """

    measures: pd.DataFrame
    beliefs: pd.DataFrame


def load_artifact(path: str | Path) -> Domain:
    """Any built artifact (:func:`richpref.domains.artifact.load`).

    Raises:
        ArtifactError: for a missing or corrupt artifact.
    """
    return domain_artifact.load(path)


def domain_hash(domain: Domain) -> str:
    """The hash that keys a domain's artifact (part of every task's key)."""
    return domain_artifact.domain_key(domain)


@functools.lru_cache(maxsize=2)
def _domain(path: str) -> Domain:
    return load_artifact(path)


@functools.lru_cache(maxsize=6)  # an online-beta arm's five models, and one more
def _scorer(path: str, arm_learner, acquisition: str) -> PoolScorer:
    domain = _domain(path)
    return PoolScorer(domain.hypotheses, domain.delta_phi, arm_learner, acquisition)


LEARNED_BETAS = ("beta_c_learned", "beta_f_learned")
"""Columns of an online-beta arm's results: the posterior means of beta_c and beta_f (and
:func:`beta_posterior_columns`: the posterior itself)."""


def beta_posterior_columns(arm: Arm) -> list[str]:
    """Columns of an online-beta arm's posterior over its beta grid, one per factor.

    ``beta_posterior_<factor>x`` holds, at every step, the posterior probability that the
    user's betas are the learner's times ``factor`` (:meth:`BetaGrid.around`).
    """
    return [f"beta_posterior_{factor:g}x" for factor in arm.beta_factors or ()]


SYNTHESIS_COLUMNS = ("objective", "pool_objective", "synthesised", "synthesis_seconds")
"""Columns of a synthesising arm's results, per step (NaN at step 0): the asked query's exact
objective, the best pool query's at the same belief, whether a synthesised query won (1) or
the pool's (0; its index is then in ``query``, else ``query`` is -1), and the seconds it took."""
SPHERE_SEED = 20180305
"""Seeds the ground truths drawn on the sphere (with each truth's number): the same for every
preset, domain and run, so every arm of a preset meets the same truths."""


def sphere_truths(ids, num_features: int, signs: np.ndarray | None = None) -> np.ndarray:
    """Ground truths uniform on the unit sphere, one per number in ``ids``, ``(len(ids), d)``.

    Args:
        ids: the truths' numbers (each seeds its own draw).
        num_features: ``d``.
        signs: ``(d,)`` of -1, 0 or +1: where not 0, the weight's sign is fixed to it (a
            reflection, so the truths stay uniform on that part of the sphere).
    """
    rows = [np.random.default_rng([SPHERE_SEED, int(i)]).normal(size=num_features) for i in ids]
    rows = np.array(rows).reshape(len(rows), num_features)
    if signs is not None:
        signs = np.asarray(signs)
        rows = np.where(signs != 0, signs * np.abs(rows), rows)
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def hypothesis_signs(hypotheses: np.ndarray) -> np.ndarray:
    """The sign every hypothesis gives a weight (+1, -1), or 0 where they differ: ``(d,)``."""
    positive, negative = np.all(hypotheses > 0, axis=0), np.all(hypotheses < 0, axis=0)
    return positive.astype(int) - negative.astype(int)


def nearest_hypotheses(
    hypotheses: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each weight vector's nearest hypothesis in direction (largest cosine).

    Args:
        hypotheses: ``(H, d)`` unit-norm hypotheses.
        weights: ``(K, d)`` weight vectors of any nonzero norm.

    Returns:
        ``(indices, cosines)``, both ``(K,)``: the chosen hypotheses (the first on a tie) and
        their cosines with the weights (1 when a hypothesis has the weights' direction).

    Raises:
        ValueError: on a dimension mismatch or a zero weight vector.
    """
    hypotheses, weights = np.asarray(hypotheses, float), np.atleast_2d(np.asarray(weights, float))
    if weights.shape[1] != hypotheses.shape[1]:
        raise ValueError(
            f"truth weights have {weights.shape[1]} entries; the domain's hypotheses have "
            f"{hypotheses.shape[1]}."
        )
    norms = np.linalg.norm(weights, axis=1)
    if not np.all(norms > 0):
        raise ValueError("a truth's weights are all zero; it has no direction.")
    cosines = (weights / norms[:, None]) @ hypotheses.T
    indices = cosines.argmax(axis=1)
    return indices, cosines[np.arange(len(indices)), indices]


def task_truths(task: Task, hypotheses: np.ndarray) -> np.ndarray:
    """The ground truths of a task's runs, ``(num_runs, d)`` (see :attr:`Task.truth_source`)."""
    truths = np.asarray(task.truths, dtype=np.int64)
    if task.truth_source == "hypotheses":
        return hypotheses[truths]
    signs = hypothesis_signs(hypotheses) if task.truth_source == "cone" else None
    return sphere_truths(truths, hypotheses.shape[1], signs)


def truth_test_features(domain, truths: np.ndarray) -> np.ndarray:
    """Phi of each truth's optimal trajectory in each test situation, ``(R, S, d)``.

    The domain gives them (:meth:`~richpref.domains.Domain.optimal_test_features`: the
    driving domain optimises each truth; any other, and a toy domain, takes each truth's best
    of its hypotheses' optima).
    """
    return domain.optimal_test_features(truths)


def execute(task: Task, domain: Domain | ToyDomain | None = None) -> TaskResult:
    """Runs a task and returns its tidy results.

    Args:
        task: the runs.
        domain: a domain to run on instead of loading ``task.artifact`` (say, a toy domain).

    Returns:
        ``measures``: one row per run and query count, with the arm's fields, ``truth``,
        ``seed``, ``step``, the four measures, the query asked to reach that step, the answer,
        and the number of skips so far; ``beliefs``: final beliefs of the seed-0 runs.
    """
    loaded = domain is None
    domain = _domain(task.artifact) if loaded else domain
    arm = task.arm
    truths = np.asarray(task.truths, dtype=np.int64)
    on_grid = task.truth_source == "hypotheses"
    vectors = task_truths(task, domain.hypotheses)
    truth_features = (
        domain.test_features[truths] if on_grid else truth_test_features(domain, vectors)
    )
    entropy = arm_hash(arm)
    # A draw beyond the first adds its number, so that the same (seed, truth index) in two
    # draws of a domain gets independent answers; draw 0 keeps the single domain's streams.
    draw = [task.domain] if task.domain else []
    streams = [
        np.random.SeedSequence([s, int(t), entropy, *draw])
        for s, t in zip(task.seeds, truths, strict=True)
    ]
    user_seeds, learner_seeds = zip(*(stream.spawn(2) for stream in streams), strict=True)
    users = [
        SimulatedUser(arm.user, theta, np.random.default_rng(seed), arm.user_skip_rule)
        for theta, seed in zip(vectors, user_seeds, strict=True)
    ]
    if arm.num_particles is not None:
        return _execute_particles(task, domain, users, vectors, learner_seeds)
    common = {"num_runs": len(truths), "seed": list(learner_seeds)}
    spec = arm.spec()
    grid = spec.beta_grid
    if arm.synthesis is not None:  # the driving domain's own learner (its extension point)
        if domain.kind != "driving":
            raise ValueError(
                f"arm {arm.name!r} synthesises queries through the driving simulator; "
                f"a {domain.kind!r} domain has none: run it on a driving artifact."
            )
        scorer = _scorer(task.artifact, arm.learner, arm.acquisition) if loaded else None
        learner = SynthesisLearner(
            domain, arm.learner, arm.acquisition, config=arm.synthesis, scorer=scorer, **common
        )
    else:
        scorers = None  # shared across tasks where the domain is the artifact's
        if arm.acquisition != "random" and loaded:
            scorers = [_scorer(task.artifact, model, arm.acquisition) for model in spec.models]
        learner = make_learner(spec, domain.hypotheses, domain.delta_phi, scorers=scorers, **common)

    num_runs, steps = len(truths), task.num_queries + 1
    measures = {name: np.empty((steps, num_runs)) for name in MEASURES}
    # The columns beyond the measures: learned betas, or a synthesising arm's objectives.
    posterior = beta_posterior_columns(arm) if grid else []
    extra = {name: np.empty((steps, num_runs)) for name in (*LEARNED_BETAS, *posterior)}
    extra = extra if grid else {}
    if arm.synthesis is not None:
        extra = {name: np.full((steps, num_runs), np.nan) for name in SYNTHESIS_COLUMNS}
    queries = np.full((steps, num_runs), -1)
    choices = np.full((steps, num_runs), -1)
    features = np.full((steps, num_runs), NO_FEATURE)

    def record(step: int) -> None:
        values = truth_measures(
            learner.probabilities,
            domain.hypotheses,
            vectors,
            truths if on_grid else None,
            domain.test_features,
            truth_features,
        )
        for name in MEASURES:
            measures[name][step] = values[name]
        if grid is not None:  # the online learner's posterior over beta, and its means
            for column, values in zip(LEARNED_BETAS, learner.expected_betas.T, strict=True):
                extra[column][step] = values
            for column, values in zip(posterior, learner.beta_probabilities.T, strict=True):
                extra[column][step] = values

    record(0)
    for step in range(1, steps):
        asked = learner.select()
        if arm.synthesis is not None:  # each run's SynthesizedQuery
            asked_delta = np.stack([q.delta_phi for q in asked])
            _record_synthesis(extra, step, asked)
            asked = np.array([-1 if q.synthesised else q.pool_query for q in asked])
        else:
            asked_delta = domain.delta_phi[asked]
        choice, feature = answer_batch(users, asked_delta)
        if not arm.learner.is_rich:
            feature = np.full_like(feature, NO_FEATURE)
        learner.observe(choice, feature)
        queries[step], choices[step], features[step] = asked, choice, feature
        record(step)

    beliefs = _final_beliefs(task, learner.probabilities, domain.hypotheses, vectors)
    table = _table(task, domain, {**measures, **extra}, queries, choices, features)
    return TaskResult(table, beliefs)


def _record_synthesis(columns: dict, step: int, asked) -> None:
    """A synthesising arm's columns at ``step``: the asked queries' objectives and timings."""
    for run, query in enumerate(asked):
        columns["objective"][step, run] = query.objective
        columns["pool_objective"][step, run] = query.pool_objective
        columns["synthesised"][step, run] = float(query.synthesised)
        columns["synthesis_seconds"][step, run] = query.seconds


def _table(task: Task, domain, measures, queries, choices, features) -> pd.DataFrame:
    """The tidy measures table of a task: one row per run and query count."""
    arm, truths = task.arm, np.asarray(task.truths)
    steps, num_runs = queries.shape
    answered = np.arange(steps)[:, None] > 0  # every step but the first asked a query
    # (a synthesised query's index is -1: it is not in the pool)
    skips = np.cumsum((features == NO_FEATURE) & answered, axis=0) if arm.learner.is_rich else 0
    table = pd.DataFrame(
        {
            "run": np.tile(np.arange(num_runs), steps),
            "truth": np.tile(truths, steps),
            "seed": np.tile(np.asarray(task.seeds), steps),
            "step": np.repeat(np.arange(steps), num_runs),
            **{name: values.ravel() for name, values in measures.items()},
            "query": queries.ravel(),
            "choice": choices.ravel(),
            "feature": features.ravel(),
            "skips": np.broadcast_to(skips, (steps, num_runs)).ravel(),
        }
    )
    for name, value in {"preset": task.preset, "task": task.key, **arm.describe()}.items():
        table[name] = value
    if task.domain is not None:
        table["domain"] = task.domain
    if task.truth_source == "hypotheses":  # -1: a hypothesis that is not one of the domain's truths
        ranks = {int(t): i for i, t in enumerate(domain.truths)}
        table["truth_rank"] = table["truth"].map(ranks).fillna(-1).astype(int)
    else:
        table["truth_rank"] = table["truth"]
        table["truth_source"] = task.truth_source
    return table


def _execute_particles(task: Task, domain, users, vectors, learner_seeds) -> TaskResult:
    """:func:`execute` for an arm with a particle belief: one ParticleLearner per run.

    Regret is NaN (the MAP particle's optimal trajectories would need the optimiser at every
    step); P(theta_GT) is NaN for truths off the grid and, on it, the truth's share of
    particles within 1e-12 of it (none, in practice).
    """
    arm = task.arm
    num_runs, steps = len(users), task.num_queries + 1
    measures = {name: np.full((steps, num_runs), np.nan) for name in MEASURES}
    queries = np.full((steps, num_runs), -1)
    choices = np.full((steps, num_runs), -1)
    features = np.full((steps, num_runs), NO_FEATURE)
    final = []
    for run, (user, seed) in enumerate(zip(users, learner_seeds, strict=True)):
        learner = make_learner(
            arm.spec(),
            None,
            domain.delta_phi,
            seed=seed,
            kernel="jax",  # oracles too: their near-ties are re-scored exactly anyway
        )
        for step in range(steps):
            if step:
                asked = learner.select()
                choice, feature = user.answer(domain.delta_phi[asked])
                if not arm.learner.is_rich:
                    feature = NO_FEATURE
                learner.observe(choice, None if feature == NO_FEATURE else feature)
                queries[step, run], choices[step, run], features[step, run] = (
                    asked,
                    choice,
                    feature,
                )
            weights, particles = learner.probabilities, learner.hypotheses
            measures["close_mass"][step, run] = close_mass(weights, particles, vectors[run])
            measures["map_alignment"][step, run] = float(learner.map_estimate @ vectors[run])
        final.append((learner.probabilities, learner.hypotheses))
    table = _table(task, domain, measures, queries, choices, features)
    beliefs = pd.concat(
        [
            _final_beliefs(task, probs[None], particles, vectors[[run]], runs=[run])
            for run, (probs, particles) in enumerate(final)
        ]
        or [pd.DataFrame()]
    )
    return TaskResult(table, beliefs)


def _final_beliefs(task: Task, probs, hypotheses, vectors, runs=None) -> pd.DataFrame:
    """The final beliefs of the seed-0 runs (``runs``: which of the task's runs ``probs`` are)."""
    runs = np.arange(len(task.truths)) if runs is None else np.asarray(runs)
    truths, seeds = np.asarray(task.truths)[runs], np.asarray(task.seeds)[runs]
    keep = np.flatnonzero(seeds == 0)
    num_h = hypotheses.shape[0]
    dots = vectors[keep] @ hypotheses.T  # (k, H)
    return pd.DataFrame(
        {
            "preset": task.preset,
            "arm": task.arm.name,
            "truth": np.repeat(truths[keep], num_h),
            "hypothesis": np.tile(np.arange(num_h), keep.size),
            "probability": probs[keep].ravel(),
            "dot_truth": dots.ravel(),
        }
    )


def truths_needed(preset: Preset, scale: Scale) -> int:
    """How many of the domain's ground truths ``preset`` at ``scale`` runs on.

    0 when it needs none: its truths are drawn on the sphere or given by their weights.
    """
    if preset.truths != "hypotheses" or preset.truth_weights:
        return 0
    return scale.num_truths


def check_truths(preset: Preset, scale: Scale, available: int, where: str = "the domain") -> None:
    """Refuses a scale that asks for more ground truths than ``where`` has.

    Raises:
        ValueError: naming both numbers and the two ways out (``--truths``, a bigger domain).
    """
    needed = truths_needed(preset, scale)
    if needed > available:
        raise ValueError(
            f"the scale asks for {needed} ground truths; {where} has {available}: pass "
            f"--truths {available} (or fewer), or a domain with num_truths >= {needed}."
        )


def make_tasks(
    preset,
    scale,
    domain: Domain,
    artifact_dir: str | Path,
    *,
    runs_per_task: int = 100,
    draw: int | None = None,
) -> list[Task]:
    """Splits a preset at a scale into tasks of at most ``runs_per_task`` runs per arm.

    Args:
        preset: a :class:`~richpref.experiments.presets.Preset`.
        scale: a :class:`~richpref.experiments.presets.Scale`.
        domain: the loaded domain (its first ``scale.num_truths`` truths are used, or the
            hypotheses nearest to the preset's ``truth_weights``).
        artifact_dir: where workers load the domain from.
        runs_per_task: batch size of a task.
        draw: the domain draw the tasks run on (:attr:`Task.domain`), ``None`` for a preset
            on one domain.

    Raises:
        ValueError: if the scale asks for more truths or queries than the domain has.
    """
    sphere = preset.truths != "hypotheses"
    given = bool(preset.truth_weights)
    check_truths(preset, scale, domain.truths.size)
    if scale.num_queries > domain.delta_phi.shape[0]:
        raise ValueError(
            f"the scale asks for {scale.num_queries} queries per run; the pool has only "
            f"{domain.delta_phi.shape[0]}."
        )
    if given:
        ids, _ = nearest_hypotheses(domain.hypotheses, np.asarray(preset.truth_weights))
    else:
        ids = np.arange(scale.num_truths) if sphere else domain.truths[: scale.num_truths]
    runs = [(int(t), s) for t in ids for s in range(scale.seeds_per_truth)]
    hashed = domain_hash(domain)
    tasks = []
    for arm in preset.arms:
        for start in range(0, len(runs), runs_per_task):
            chunk = runs[start : start + runs_per_task]
            tasks.append(
                Task(
                    preset.name,
                    arm,
                    tuple(t for t, _ in chunk),
                    tuple(s for _, s in chunk),
                    scale.num_queries,
                    str(Path(artifact_dir).resolve()),
                    hashed,
                    preset.truths,
                    draw,
                )
            )
    return tasks
