"""The active learner: choose a query, observe the answer, update the belief, repeat.

One code path serves every kind of user: a simulated user in an experiment and a person in a
browser both just call :meth:`Learner.observe` with the answer to the query :meth:`Learner.select`
chose. A learner can advance a batch of independent runs (seeds, ground truths) over the same
pool and model at once; selection for the whole batch is then one matrix product.

Example:
    >>> import numpy as np
    >>> from richpref.learning import Learner, ObservationModel
    >>> rng = np.random.default_rng(0)
    >>> hypotheses = rng.normal(size=(50, 3))
    >>> hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    >>> pool = rng.normal(size=(40, 3))
    >>> learner = Learner(hypotheses, pool, ObservationModel("rich", beta_c=2.0, beta_f=2.0))
    >>> query = learner.select()
    >>> learner.observe(choice=0, feature=1)
    >>> learner.num_observed
    1
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from richpref.learning import belief as belief_lib
from richpref.learning._validation import check_delta_phi, check_hypotheses, check_indices
from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.observation import ObservationModel, check_answers
from richpref.learning.scoring import Kernel, PoolScorer

EXACT_TIE = 1e-12
"""Exactly re-scored candidates within this (relative) of the best are ties: lowest index wins."""


def best_queries(
    scores: np.ndarray,
    near_tie: float,
    exact_scores: Callable[[np.ndarray, np.ndarray], np.ndarray],
) -> np.ndarray:
    """Each run's best query, independent of the batch the run is in.

    The candidates of a run are the queries within ``near_tie * max(1, |best|)`` of its best
    (float32) score; where there are several, they are re-scored exactly (float64, fixed
    order) and the lowest index within :data:`EXACT_TIE` of the exact best wins.

    Args:
        scores: shape ``(num_runs, num_queries)``; asked queries ``-inf``.
        near_tie: the scorer's relative window (:attr:`PoolScorer.near_tie`).
        exact_scores: maps ``(runs, queries)``, two ``(P,)`` index arrays naming (run,
            candidate) pairs, to their exact scores ``(P,)``; each pair's value must depend on
            that run's belief and that query only (e.g. :meth:`PoolScorer.exact_pair_scores`).

    Returns:
        Query indices, shape ``(num_runs,)``.
    """
    best = np.argmax(scores, axis=1)
    top = scores[np.arange(scores.shape[0]), best]
    window = near_tie * np.maximum(1.0, np.abs(top))
    near = scores >= (top - window)[:, None]
    near[near.sum(axis=1) < 2] = False
    runs, queries = np.nonzero(near)  # by run, then by query
    if runs.size == 0:
        return best
    exact = np.asarray(exact_scores(runs, queries), dtype=np.float64)
    starts = np.flatnonzero(np.r_[True, runs[1:] != runs[:-1]])
    group = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, runs.size]))
    peak = np.maximum.reduceat(exact, starts)[group]
    tied = exact >= peak - EXACT_TIE * np.maximum(1.0, np.abs(peak))
    # the lowest index among each run's ties: the first tied pair of its group; a group with
    # no tie (its exact scores NaN) takes its first candidate, as a NaN peak always did
    choice = starts.copy()
    tied = np.flatnonzero(tied)
    groups, first = np.unique(group[tied], return_index=True)
    choice[groups] = tied[first]
    best[runs[choice]] = queries[choice]
    return best


@dataclass(frozen=True)
class Observation:
    """One step of a batch of runs: the queries asked and the answers, each ``(num_runs,)``."""

    queries: np.ndarray
    choices: np.ndarray
    features: np.ndarray


class RunCounts:
    """The counts of a batch of runs, shared by every learner.

    A subclass sets ``asked`` (``(num_runs, num_queries)`` booleans), ``history`` (one entry
    per observed step) and ``_batched`` (whether it takes and returns arrays).
    """

    asked: np.ndarray
    history: list

    @property
    def num_runs(self) -> int:
        """Number of runs in the batch (1 when unbatched)."""
        return self.asked.shape[0]

    @property
    def num_observed(self) -> int:
        """Number of answers observed so far in each run."""
        return len(self.history)

    def _out(self, array: np.ndarray):
        return array if self._batched else array[0]


class StateShell(RunCounts):
    """Run counts of a learner whose state is a :class:`~richpref.learning.belief.BeliefState`.

    A subclass keeps its state in ``state`` and ``_batched``; the belief, the queries asked
    and the probabilities are read from it.
    """

    state: belief_lib.BeliefState

    @property
    def log_belief(self) -> np.ndarray:
        """The normalised log belief of each run, ``(num_runs, num_hypotheses)``."""
        return self.state.log_belief

    @property
    def asked(self) -> np.ndarray:
        """Which pool queries each run has asked, ``(num_runs, num_queries)``."""
        return self.state.asked

    @property
    def probabilities(self) -> np.ndarray:
        """The belief, shape ``(num_hypotheses,)`` or ``(num_runs, num_hypotheses)``."""
        return self._out(belief_lib.probabilities(self.log_belief))


class BatchedRuns(RunCounts):
    """What learners advancing a batch of runs share: run counts and query selection.

    A subclass sets ``acquisition``, ``asked`` (``(num_runs, num_queries)`` booleans),
    ``history``, ``_rngs`` (each run's random stream), ``_batched`` and ``_pending``, and
    defines ``_masked_scores()`` ``(num_runs, num_queries)`` and ``_best_queries(scores)``
    ``(num_runs,)``.
    """

    acquisition: Acquisition

    def select(self) -> int | np.ndarray:
        """Chooses the next query of each run; it is the one :meth:`observe` expects next.

        The best-scoring query not yet asked in each run, or for an acquisition without
        scores (``"random"``) a uniform draw among those with the run's own stream.

        Returns:
            A query index (unbatched) or an array of shape ``(num_runs,)``.

        Raises:
            RuntimeError: when every query of the pool has been asked.
        """
        if self.asked.all(axis=1).any():
            raise RuntimeError("the query pool is exhausted: every query has been asked.")
        if self.acquisition.uses_scores:
            queries = self._best_queries(self._masked_scores())
        else:
            unasked = [np.flatnonzero(~row) for row in self.asked]
            queries = [rng.choice(q) for rng, q in zip(self._rngs, unasked, strict=True)]
        self._pending = np.asarray(queries, dtype=np.int64)
        return int(self._pending[0]) if not self._batched else self._pending.copy()


class Learner(StateShell, BatchedRuns):
    """An active learner over a finite hypothesis set and query pool.

    Args:
        hypotheses: unit-norm weights, shape ``(num_hypotheses, num_features)``; may be None
            when ``scorer`` is given (its own are used).
        delta_phi: the pool's feature differences, shape ``(num_queries, num_features)``.
        model: the learner's model of the user (beta_m, epsilon_m).
        acquisition: ``"volume_removal"`` (eq. 7), ``"skip_volume_removal"`` (eq. 10),
            ``"information_gain"``, ``"random"``, ``"disagreement"`` (eq. 7's disagreement
            part), ``"authors_code_skip_volume_removal"`` (the authors' code's skip objective,
            not eq. 10) (any key of
            :data:`~richpref.learning.acquisition.ACQUISITIONS`), or an
            :class:`~richpref.learning.acquisition.Acquisition`.
        num_runs: ``None`` for one run (scalars in and out), or the size of a batch of runs
            (arrays of shape ``(num_runs,)`` in and out).
        prior: prior probabilities, shape ``(num_hypotheses,)`` or ``(num_runs,
            num_hypotheses)``; uniform by default.
        seed: seeds random selection: one seed, from which each run gets an independent
            stream, or a sequence of ``num_runs`` seeds (ints or ``SeedSequence``), one per
            run, so that a run's choices do not depend on the batch it is in.
        scorer: a :class:`PoolScorer` to share between learners with the same pool, model and
            acquisition (its tables are built once).
        dtype: precision of the selection tables (see :class:`PoolScorer`).
        memory_budget: see :class:`PoolScorer`.
        prune_tol: see :class:`PoolScorer`.
        kernel: see :class:`PoolScorer`.

    Selection picks the highest-scoring query not yet asked in the run and never re-asks one
    (for an acquisition without scores, ``"random"``, a uniform draw among those). Scores of a
    batch come from one float32 matrix product whose rounding depends on the
    batch (about 1e-7); so that a run's choices do not, the candidates within
    the scorer's :attr:`~PoolScorer.near_tie` (at least :data:`~richpref.learning.scoring.
    NEAR_TIE`, 1e-6) of the maximum are re-scored in float64 in a fixed order and the lowest
    index among exact ties (:data:`EXACT_TIE`) wins.

    The learner's state is data, a :class:`~richpref.learning.belief.BeliefState`
    (:attr:`state`), advanced by the pure :func:`~richpref.learning.belief.observe`; the class
    adds the pool, the scorer and the selection around it. Updates are
    :func:`~richpref.learning.belief.replay` of each step's answers and follow the paper: an
    answered rich query multiplies the belief by P(c | theta, q) P(f | theta, q), and a skip
    ("I don't know") by P(c | theta, q) only, whether or not the model has an ``epsilon``;
    ``epsilon`` changes only what the skip-aware objective (eq. 10) and information gain expect.
    """

    def __init__(
        self,
        hypotheses: np.ndarray,
        delta_phi: np.ndarray,
        model: ObservationModel,
        acquisition: str | Acquisition = "volume_removal",
        *,
        num_runs: int | None = None,
        prior: np.ndarray | None = None,
        seed: int | np.random.SeedSequence | Sequence | None = 0,
        scorer: PoolScorer | None = None,
        dtype: type[np.floating] = np.float32,
        memory_budget: int | None = None,
        prune_tol: float = 0.0,
        kernel: Kernel = "auto",
    ) -> None:
        if not isinstance(model, ObservationModel):
            raise TypeError(f"model must be an ObservationModel, got {type(model).__name__}.")
        if num_runs is not None and (int(num_runs) != num_runs or num_runs < 1):
            raise ValueError(f"num_runs must be a positive integer or None, got {num_runs!r}.")
        self.model = model
        self._batched = num_runs is not None
        runs = 1 if num_runs is None else int(num_runs)
        if scorer is not None:
            self._check_scorer(scorer, model, acquisition)
            for name, given, own in (
                ("hypotheses", hypotheses, scorer.hypotheses),
                ("delta_phi", delta_phi, scorer.delta_phi),
            ):
                if given is not None and not np.array_equal(given, own):
                    raise ValueError(f"{name} differs from the scorer's; pass None to use it.")
            self.hypotheses, self.delta_phi = scorer.hypotheses, scorer.delta_phi
        else:
            self.hypotheses = check_hypotheses(hypotheses)
            self.delta_phi = check_delta_phi(delta_phi, self.hypotheses.shape[1])
        self._scorer = scorer or PoolScorer(
            self.hypotheses,
            self.delta_phi,
            model,
            acquisition,
            dtype=dtype,
            memory_budget=memory_budget,
            prune_tol=prune_tol,
            kernel=kernel,
        )
        self.acquisition: Acquisition = self._scorer.acquisition
        self._rngs = [np.random.default_rng(s) for s in run_seeds(seed, runs)]
        self.state = belief_lib.init_state(
            self.hypotheses.shape[0], self.delta_phi.shape[0], runs, prior
        )
        """The belief and the queries asked (:class:`~richpref.learning.belief.BeliefState`),
        advanced by :func:`~richpref.learning.belief.observe`."""
        self.history: list[Observation] = []
        self._pending: np.ndarray | None = None

    @staticmethod
    def _check_scorer(scorer: PoolScorer, model: ObservationModel, acquisition) -> None:
        if scorer.model != model:
            raise ValueError(f"the scorer models {scorer.model}, the learner {model}.")
        if scorer.acquisition.name != get_acquisition(acquisition).name:
            raise ValueError(
                f"the scorer is for {scorer.acquisition.name!r}, the learner for {acquisition!r}."
            )

    def scores(self) -> np.ndarray:
        """The acquisition's score of every query under the current belief.

        Returns:
            Shape ``(num_queries,)`` or ``(num_runs, num_queries)``; already asked queries
            score ``-inf``.
        """
        if not self.acquisition.uses_scores:
            raise ValueError(f"{self.acquisition.name} selection has no scores.")
        return self._out(self._masked_scores())

    def _masked_scores(self) -> np.ndarray:
        scores = self._scorer.scores(belief_lib.probabilities(self.log_belief))
        return np.where(self.asked, -np.inf, scores)

    def _best_queries(self, scores: np.ndarray) -> np.ndarray:
        """Each run's best query, independent of the batch the run is in.

        Candidates within float32 rounding of the maximum are re-scored in float64 in a fixed
        order (:meth:`PoolScorer.exact_scores`), and the lowest index among exact ties wins.
        """
        probs = belief_lib.probabilities(self.log_belief)
        exact = lambda runs, queries: self._scorer.exact_pair_scores(probs, runs, queries)  # noqa: E731
        return best_queries(scores, self._scorer.near_tie, exact)

    def observe(self, choice, feature=None, query_index=None) -> None:
        """Updates the belief with answers (eq. 2, by :func:`~richpref.learning.belief.replay`).

        Args:
            choice: :data:`~richpref.learning.observation.CHOICE_A` (0) or ``CHOICE_B`` (1);
                an array of shape ``(num_runs,)`` when batched.
            feature: the most responsible feature's index, or ``None`` /
                :data:`~richpref.learning.observation.NO_FEATURE` (-1) for none ("I don't
                know", or a comparison-only query); same shape as ``choice``.
            query_index: the pool indices of the queries answered; by default the ones
                :meth:`select` just chose.

        Raises:
            TypeError: for an answer that is not a number (a choice ``"A"``, a feature name).
            ValueError: for answers of the wrong shape or range, a feature answer to a
                comparison-only model, or no query to answer.
            ImpossibleObservationError: if the answer has zero likelihood under every
                hypothesis (possible only with beta = inf); the belief is left unchanged.
        """
        runs = self.num_runs
        queries, choices, features = checked_answers(
            self.model, self.delta_phi.shape, self._pending, choice, feature, query_index, runs
        )
        self.state = belief_lib.observe(
            self.state, self.model, self.hypotheses, self.delta_phi, queries, choices, features
        )
        self.history.append(Observation(queries.copy(), choices, features))
        self._pending = None


def checked_answers(
    model: ObservationModel,
    shape: tuple[int, int],
    pending,
    choice,
    feature,
    query_index,
    runs: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An answer to :meth:`Learner.observe`, validated: the queries it answers and the answers.

    Args:
        model: the learner's model (a feature answer to a comparison-only model is refused).
        shape: the pool's ``(num_queries, num_features)``.
        pending: the queries :meth:`Learner.select` chose, or ``None``.
        choice: as :meth:`Learner.observe` takes it.
        feature: as :meth:`Learner.observe` takes it.
        query_index: as :meth:`Learner.observe` takes it.
        runs: the number of runs.

    Returns:
        ``(queries, choices, features)``, int64 arrays of shape ``(runs,)``.

    Raises:
        TypeError, ValueError: as :meth:`Learner.observe` documents.
    """
    num_queries, num_features = shape
    if query_index is None:
        if pending is None:
            raise ValueError("no query is pending: call select() first or pass query_index=.")
        queries = pending
    else:
        queries = check_indices("query_index", np.reshape(query_index, -1), num_queries, (runs,))
    if feature is not None:
        feature = np.reshape(np.asarray(feature, dtype=object), -1)
    choices, features = check_answers(model, np.reshape(choice, -1), feature, num_features, (runs,))
    return queries, choices, features


def run_seeds(seed, runs: int) -> list:
    """One seed per run: spawned from a single seed, or given as a sequence of ``runs``."""
    if isinstance(seed, Sequence) and not isinstance(seed, str):
        if len(seed) != runs:
            raise ValueError(f"seed must hold one seed per run ({runs}), got {len(seed)}.")
        return list(seed)
    if not isinstance(seed, np.random.SeedSequence):
        seed = np.random.SeedSequence(seed)
    return seed.spawn(runs)
