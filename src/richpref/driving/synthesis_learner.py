"""The learner that asks synthesised queries: :class:`SynthesisLearner`.

A batch of runs whose every query is synthesised (:class:`~richpref.driving.synthesis.
QuerySynthesizer`) from its exact belief over the domain's hypotheses, each answer observed
with the synthesised query's own ``delta_phi`` (eq. 2); an
:class:`~richpref.learning.ActiveLearner`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from richpref.domains.domain import Domain
from richpref.driving.perceptibility import PerceptibilityCriterion
from richpref.driving.synthesis import QuerySynthesizer, SynthesisConfig, SynthesizedQuery
from richpref.learning import belief as belief_lib
from richpref.learning.acquisition import Acquisition
from richpref.learning.learner import StateShell, run_seeds
from richpref.learning.observation import ObservationModel, check_answers
from richpref.learning.scoring import PoolScorer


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


class SynthesisLearner(StateShell):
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
        self.state = belief_lib.init_state(
            self.hypotheses.shape[0], domain.delta_phi.shape[0], runs, prior
        )
        """The belief and the pool queries asked (a synthesised query masks none)."""
        self.history: list[SynthesisStep] = []
        self._pending: tuple[SynthesizedQuery, ...] | None = None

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
        pool = [-1 if q.synthesised else int(q.pool_query) for q in self._pending]
        self.state = belief_lib.observe(
            self.state,
            self.model,
            self.hypotheses,
            delta,
            np.arange(runs),
            choices,
            features,
            asked=np.array(pool),
        )
        self.history.append(SynthesisStep(self._pending, choices, features))
        self._pending = None
