"""Each block's learner: which query a participant is asked next, and what it has learned.

:class:`BlockLearners` holds what the study shares across participants for each training
block: the pool scorer (the expensive moment table, built once at start-up), the scorers of
an online-beta grid, and a study with synthesis's compiled
:class:`~richpref.driving.synthesis.QuerySynthesizer`. Choosing the next query brings the
participant's learner of the block up to date with the block's stored answers (the cached
learner observes only the answers since the last request; on a miss, a fresh learner replays
them all; :mod:`~richpref.study._learners`) and runs one selection step. Either way the belief
is the one a replay of the stored answers gives, bit for bit.

A study with ``StudyConfig.synthesis`` asks synthesised queries instead
(:mod:`~richpref.study._synthesis`): each block's synthesizer ascends from the block's belief
after the stored answers, its random restarts seeded by the study's seed, the participant's
number, the block and the position alone, so any server process synthesises the same query
from the same database.

This is the participant state machine's :class:`~richpref.study._participants.QueryChooser`;
it knows nothing of participants or the database.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from richpref.domains.domain import Domain
from richpref.driving.synthesis import QuerySynthesizer, SynthesizedQuery
from richpref.learning import NO_FEATURE, ActiveLearner, PoolScorer, make_learner
from richpref.study._content import DomainContent
from richpref.study._learners import DEFAULT_CACHED_LEARNERS, LearnerCache, Step
from richpref.study._synthesis import SynthesisBelief, stored_delta_phi, synthesis_seed
from richpref.study.blocks import Block
from richpref.study.config import StudyConfig


class BlockLearners:
    """The study's learners of each block, on the queries its content may show.

    Args:
        domain: the built domain.
        config: the study's settings (each block's model, the acquisition, synthesis).
        content: what the study shows of the domain (its queries; the perceptibility check
            of a synthesised query).
        queries: the pool queries the study shows, ``(Q,)`` indices into ``delta_phi``;
            learner query ``k`` is pool query ``queries[k]``.
        report: called with the name of each start-up stage before it runs.
        cached_learners: how many (participant, block) learners to keep between requests
            (:class:`~richpref.study._learners.LearnerCache`); 0 replays on every request.
    """

    def __init__(
        self,
        domain: Domain,
        config: StudyConfig,
        content: DomainContent,
        queries: np.ndarray,
        report: Callable[[str], None] = lambda stage: None,
        cached_learners: int = DEFAULT_CACHED_LEARNERS,
    ) -> None:
        self.domain = domain
        self.config = config
        self.content = content
        self.queries = queries
        self._position = {int(q): k for k, q in enumerate(queries)}
        self.scorers: dict[Block, PoolScorer] = {}
        for block in config.blocks:
            report(f"building the selection tables of the {block} block")
            self.scorers[block] = PoolScorer(
                domain.hypotheses,
                domain.delta_phi[queries],
                config.model(block),
                config.acquisition,
            )
        self.grid_scorers: dict[Block, list[PoolScorer]] = {}
        """Per block with online beta (``config.beta_factors``): one scorer per model of the
        grid, the block model's own among them."""
        for block in config.blocks:
            grid = config.beta_grid(block)
            if grid is not None:
                report(f"building the selection tables of the {block} block's beta grid")
                own = self.scorers[block]
                self.grid_scorers[block] = [
                    own
                    if model == own.model
                    else PoolScorer(own.hypotheses, own.delta_phi, model, config.acquisition)
                    for model in grid.models
                ]
        self.synthesizers: dict[Block, QuerySynthesizer] = {}
        """Per block of a study with ``config.synthesis``: the synthesis of its queries."""
        if config.synthesis is not None:
            for block in config.blocks:
                report(f"compiling query synthesis for the {block} block")
                self.synthesizers[block] = QuerySynthesizer(
                    domain,
                    config.model(block),
                    config.acquisition,
                    config=config.synthesis,
                    scorer=self.scorers[block],
                    criterion=config.criterion(),
                    pool=queries,
                )
                self._warm_up(self.synthesizers[block])
        self.cache = LearnerCache(self.new_learner, cached_learners)
        """The learners kept between requests (not part of the study's state: see
        :mod:`~richpref.study._learners`)."""

    def new_learner(self, block: Block) -> ActiveLearner:
        """A learner of ``block`` on the study's query set that has observed nothing.

        A study with synthesis has a :class:`~richpref.study._synthesis.SynthesisBelief` (it
        selects nothing itself).
        """
        if block in self.synthesizers:
            return SynthesisBelief(
                self.domain.hypotheses,
                self.domain.delta_phi[self.queries],
                self.config.model(block),
            )
        own = self.scorers[block]
        scorers = self.grid_scorers.get(block, [own])
        return make_learner(self.config.spec(block), own.hypotheses, own.delta_phi, scorers=scorers)

    def learner(self, block: Block, answers: Sequence) -> ActiveLearner:
        """A new learner of ``block`` that has observed ``answers`` (in order): a replay.

        Args:
            block: one of the study's blocks (``config.blocks``).
            answers: objects with ``query_index`` (a pool index), ``choice`` (0 = A),
                ``feature`` (an index, or ``None`` / -1 for none) and optionally
                ``synthesised`` (a synthesised query's stored JSON, or None), such as
                :class:`~richpref.study.answers.Answer` or
                :class:`~richpref.study.models.TrainingQuery` rows.
        """
        return self.cache.replay(block, self.steps(answers))

    def steps(self, answers: Sequence) -> tuple[Step, ...]:
        """``answers`` (as :meth:`learner` takes them) as the learner observes them.

        A pool query is its position in :attr:`queries`; a synthesised one its stored
        ``delta_phi``, a tuple of floats.
        """
        return tuple(
            (
                self._query_step(row),
                row.choice,
                None if row.feature in (None, NO_FEATURE) else row.feature,
            )
            for row in answers
        )

    def _query_step(self, row) -> int | tuple[float, ...]:
        text = getattr(row, "synthesised", None)
        if text is not None:
            return stored_delta_phi(text)
        return self._position[int(row.query_index)]

    def next_query(
        self, block: Block, answers: Sequence, participant: int | None = None
    ) -> int | SynthesizedQuery:
        """The query ``block``'s learner asks after ``answers``: its pool index, or the query.

        With ``config.synthesis`` the query is synthesised from the block's belief after
        ``answers`` (:meth:`synthesise`) and is returned as a
        :class:`~richpref.driving.synthesis.SynthesizedQuery` when it beats the pool; a pool
        query that wins is returned as its index.

        Args:
            block: one of the study's blocks.
            answers: every answer of the block so far, in order (as :meth:`learner` takes
                them).
            participant: whose answers they are; their learner is then kept between calls
                (:attr:`cache`). The result is the same either way. A study with synthesis
                needs it (its number seeds the random restarts).

        Raises:
            ValueError: for a study with synthesis and no ``participant``.
        """
        if block in self.synthesizers:
            query = self.synthesise(block, answers, participant)
            return query if query.synthesised else int(query.pool_query)
        # A random selection draws from the learner's stream, which a replay starts afresh.
        keep = self.scorers[block].acquisition.uses_scores
        steps = self.steps(answers)
        with self.cache.learner(participant, block, steps, keep=keep) as learner:
            return int(self.queries[learner.select()])

    def synthesise(
        self, block: Block, answers: Sequence, participant: int | None
    ) -> SynthesizedQuery:
        """The synthesis of ``block``'s next query after ``answers`` (a study with synthesis).

        The belief is eq. 2 over the domain's hypotheses with each answered query's own
        ``delta_phi``; the pool queries asked are not offered again (a synthesised query
        masks none). The random restarts' seed is
        :func:`~richpref.study._synthesis.synthesis_seed` of the study's seed,
        ``participant``, ``block`` and the position. A synthesised query whose drives, as the
        browser draws them, fail the study's perceptibility criterion is replaced by the
        synthesis's pool query.

        Args:
            block: one of the study's blocks.
            answers: every answer of the block so far, in order (as :meth:`learner` takes
                them).
            participant: whose answers they are (their number).

        Returns:
            The query; ``synthesised`` is False when it is the pool query ``pool_query``.

        Raises:
            ValueError: for a study without synthesis, or no ``participant``.
        """
        if block not in self.synthesizers:
            raise ValueError("this study asks pool queries (its config has no synthesis).")
        if participant is None:
            raise ValueError(
                "a synthesised query needs the participant's number: it seeds the random "
                "restarts, so that every server synthesises the same query."
            )
        steps = self.steps(answers)
        with self.cache.learner(participant, block, steps) as learner:
            probs, asked = learner.probabilities, learner.asked.copy()
        seed = synthesis_seed(self.config.seed, participant, block, len(steps))
        query = self.synthesizers[block].synthesize(probs, asked, np.random.default_rng(seed))
        if query.synthesised and not self.content.perceptible(query):
            # Not seen in practice (the synthesis checks the same drives): show the pool's.
            return self.content.pool_query(query)
        return query

    def _warm_up(self, synthesizer: QuerySynthesizer) -> None:
        """Compiles ``synthesizer`` for every belief size it meets, and the drives' rollout."""
        synthesizer.warm_up()
        uniform = np.full(self.domain.hypotheses.shape[0], 1.0 / self.domain.hypotheses.shape[0])
        synthesizer.synthesize(uniform, None, np.random.default_rng(0)).states(
            self.domain.config.world
        )

    def map_hypothesis(
        self, block: Block, answers: Sequence, participant: int | None = None
    ) -> int:
        """The most probable hypothesis of ``block``'s learner after ``answers``.

        Args:
            block: one of the study's blocks.
            answers: every answer of the block, in order (as :meth:`learner` takes them).
            participant: whose answers they are (see :meth:`next_query`).
        """
        with self.cache.learner(participant, block, self.steps(answers)) as learner:
            return int(np.argmax(learner.probabilities))
