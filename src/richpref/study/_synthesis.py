"""Synthesised queries in the study: the belief their learners keep, and their random streams.

A study with ``StudyConfig.synthesis`` asks each block's next query from a
:class:`~richpref.driving.synthesis.QuerySynthesizer` (see
:meth:`~richpref.study.service.Study.next_query`). What the synthesis needs from a
participant's answers is a :class:`SynthesisBelief`: eq. 2 over the domain's hypotheses, each
answer updating with its own query's ``delta_phi`` (a synthesised row's stored one, else the
pool's), and which pool queries were asked. It observes the
:data:`~richpref.study._learners.Step` values a :class:`~richpref.study._learners.LearnerCache`
passes, one answer at a time, so a cached belief is a replay's bit for bit.

Its random restarts come from :func:`synthesis_seed`, a pure function of the study's seed,
the participant's number, the block and the position in it: any server process, before or
after a restart, synthesises the same query from the same stored answers.

Nothing here touches the database: the analysis imports :func:`stored_delta_phi` cheaply.
"""

from __future__ import annotations

import functools
import json

import numpy as np

from richpref.driving.synthesis import SynthesizedQuery
from richpref.learning import NO_FEATURE
from richpref.learning import belief as belief_lib
from richpref.learning.observation import ObservationModel
from richpref.study.blocks import Block, block_seed

SYNTHESIS_STREAM = 0x73796E
"""Tags the synthesis streams' entropy ("syn"), apart from a participant's other streams."""


def synthesised_text(query: SynthesizedQuery) -> str:
    """A synthesised query as ``TrainingQuery.synthesised`` stores it: its JSON, keys sorted."""
    return json.dumps(query.to_json(), sort_keys=True)


@functools.lru_cache(maxsize=4096)
def stored_delta_phi(text: str) -> tuple[float, ...]:
    """The ``delta_phi`` of a synthesised query stored as JSON, as a tuple of floats ``(d,)``.

    Exactly the float64 values the synthesis computed (JSON writes each float's shortest
    round-tripping repr).

    Raises:
        ValueError: for text that is not a stored synthesised query.
    """
    try:
        values = json.loads(text)["delta_phi"]
        out = tuple(float(v) for v in values)
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise ValueError(f"not a stored synthesised query: {error}") from None
    if not out or not all(np.isfinite(out)):
        raise ValueError("a stored synthesised query needs a finite, non-empty delta_phi.")
    return out


def synthesis_seed(
    study_seed: int, participant: int, block: Block, position: int
) -> np.random.SeedSequence:
    """The random restarts' seed of one synthesised query.

    Args:
        study_seed: ``StudyConfig.seed``.
        participant: the participant's number (``Participant.id``).
        block: the block the query is asked in.
        position: its position in the block (the number of the block's answers before it).

    Returns:
        A :class:`numpy.random.SeedSequence` of these alone.
    """
    keys = [SYNTHESIS_STREAM, study_seed, participant, block_seed(block), position]
    return np.random.SeedSequence([int(k) for k in keys])


class SynthesisBelief:
    """A study learner of synthesised queries: the exact belief and the asked pool queries.

    It selects nothing itself (the study synthesises from :attr:`probabilities` and
    :attr:`asked`); it observes answers as a :class:`~richpref.learning.Learner` does, so
    a :class:`~richpref.study._learners.LearnerCache` can keep it.

    Args:
        hypotheses: the domain's hypotheses, ``(H, d)``.
        pool_delta_phi: the study's pool queries (``domain.delta_phi[study.queries]``),
            ``(Q, d)``.
        model: the block's model of the participant.
    """

    def __init__(
        self, hypotheses: np.ndarray, pool_delta_phi: np.ndarray, model: ObservationModel
    ) -> None:
        self.hypotheses = hypotheses
        self.delta_phi = pool_delta_phi
        self.model = model
        self.state = belief_lib.init_state(hypotheses.shape[0], pool_delta_phi.shape[0])
        """The belief and the pool queries asked, of one run (a synthesised query masks
        none)."""

    @property
    def log_belief(self) -> np.ndarray:
        """The normalised log belief, ``(H,)``."""
        return self.state.log_belief[0]

    @property
    def asked(self) -> np.ndarray:
        """Which pool queries were asked, ``(Q,)``."""
        return self.state.asked[0]

    @property
    def num_observed(self) -> int:
        """Answers observed."""
        return self.state.num_observed

    @property
    def probabilities(self) -> np.ndarray:
        """The belief, ``(H,)``."""
        return belief_lib.probabilities(self.log_belief)

    def select(self) -> int:
        """Refused: the study synthesises this block's queries from :attr:`probabilities`.

        (It is here so that the belief is an :class:`~richpref.learning.ActiveLearner`.)

        Raises:
            TypeError: always.
        """
        raise TypeError(
            "a synthesis belief selects nothing: the study synthesises the next query from "
            "its probabilities and asked pool queries (Study.synthesise)."
        )

    def observe(self, choice: int, feature: int | None = None, query_index=None) -> None:
        """Updates the belief with one answer (eq. 2).

        Args:
            choice: 0 (A) or 1 (B).
            feature: a feature index, or ``None`` /
                :data:`~richpref.learning.observation.NO_FEATURE` for none.
            query_index: the answered query: its position in the pool (an int), or a
                synthesised query's ``delta_phi`` as a tuple of floats ``(d,)``.

        Raises:
            ValueError: for an answer out of range or a query of neither form.
            ImpossibleObservationError: when the answer has zero likelihood everywhere.
        """
        if isinstance(query_index, tuple):
            delta = np.asarray(query_index, dtype=np.float64)
            if delta.shape != (self.hypotheses.shape[1],):
                raise ValueError(
                    f"a synthesised query's delta_phi must have {self.hypotheses.shape[1]} "
                    f"entries, got {delta.shape}."
                )
            position = None
        elif isinstance(query_index, int | np.integer) and not isinstance(query_index, bool):
            position = int(query_index)
            if not 0 <= position < self.delta_phi.shape[0]:
                raise ValueError(f"query_index {position} is not in the pool.")
            delta = self.delta_phi[position]
        else:
            raise ValueError(
                "query_index must be a pool position or a synthesised query's delta_phi "
                f"tuple, got {query_index!r}."
            )
        self.state = belief_lib.observe(
            self.state,
            self.model,
            self.hypotheses,
            delta[None],
            np.array([0]),
            [choice],
            [NO_FEATURE if feature is None else feature],
            asked=np.array([-1 if position is None else position]),
        )
