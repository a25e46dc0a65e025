"""The study's logic, independent of HTTP: :class:`Study` and the names it is made of.

A :class:`Study` ties a built domain to a database: it chooses each block's next query and
serves the participant state machine, the admin's credentials and the researcher's exports.
What it shows of the domain is its **content** (:mod:`~richpref.study._content`, chosen by
the domain's kind): on the driving domain the perceptible pool queries as drives on the
road's canvas (:mod:`~richpref.study._driving`), on any other the pool queries far enough
apart as the domain's own rendered frames (:mod:`~richpref.study._domains`); all else is the
same. Each concern has its own private module, re-exported here:

* :mod:`~richpref.study._content`: the content seam, the content of each domain kind, and
  the domain a database was created with (:func:`stored_domain`);
* :mod:`~richpref.study._driving`: what the driving study shows (the drives, the road);
* :mod:`~richpref.study._domains`: what a study on any other domain shows (its rendered
  frames, the queries far enough apart, its features' labels);
* :mod:`~richpref.study._participants`: the participant state machine (registration and
  resume, the current state, answers, validation items);
* :mod:`~richpref.study._credentials`: token and password hashing, the admin password, the
  secrets shared by server processes;
* :mod:`~richpref.study._exports`: the answers as tidy tables, the participants' overview,
  deletion;
* :mod:`~richpref.study._learners`: the participants' learners kept between requests, a
  bounded cache the database can always rebuild;
* :mod:`~richpref.study._errors`: the requests the study refuses (the web app maps them to
  HTTP statuses);
* :mod:`~richpref.study.answers`: blocks, phases, sides and a training answer, as plain
  values.

Choosing the next query brings the participant's learner of the block up to date with the
block's stored answers (the cached learner observes only the answers since the last request;
on a miss, a fresh :class:`~richpref.learning.Learner` replays them all) and runs one
selection step on the pool scorer the study shares across participants (the expensive
moment table is built once at start-up). Either way the belief is the one a replay of the
stored answers gives, bit for bit.

A study with ``StudyConfig.synthesis`` asks synthesised queries instead
(:mod:`~richpref.study._synthesis`): each block's
:class:`~richpref.driving.synthesis.QuerySynthesizer` (compiled at start-up) ascends from the
block's belief after the stored answers, its random restarts seeded by the study's seed, the
participant's number, the block and the position alone, so any server process synthesises the
same query from the same database. A synthesised query is stored whole with the row that
shows it (:class:`~richpref.study.models.TrainingQuery`); its answer updates the belief with
its own ``delta_phi``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.domains.domain import Domain
from richpref.driving.synthesis import QuerySynthesizer, SynthesizedQuery
from richpref.learning import NO_FEATURE, ActiveLearner, PoolScorer, make_learner
from richpref.study._content import CONTENTS, DomainContent, content_of, stored_domain
from richpref.study._credentials import (
    check_admin_password,
    has_admin_password,
    hash_password,
    hash_token,
    make_admin_password,
    set_admin_password,
    shared_secret,
    verify_password,
)
from richpref.study._domains import (
    CACHED_TRAJECTORIES,
    MAX_WIDTH,
    FrameContent,
    feature_label,
    png_data_url,
)
from richpref.study._driving import DrivingContent
from richpref.study._errors import (
    InvalidAnswerError,
    StudyError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
)
from richpref.study._exports import METHODS, delete_participant, export_tables, participants_table
from richpref.study._learners import DEFAULT_CACHED_LEARNERS, CacheCounts, LearnerCache, Step
from richpref.study._participants import (
    EXTERNAL_ID,
    Participants,
    Registration,
    StudyContent,
    check_external_id,
)
from richpref.study._synthesis import (
    SYNTHESIS_STREAM,
    SynthesisBelief,
    stored_delta_phi,
    synthesis_seed,
    synthesised_text,
)
from richpref.study.answers import BLOCKS, SIDES, UNKNOWN, Answer, Block, Phase, Side
from richpref.study.config import (
    LIKERT_POINTS,
    POST_ITEMS,
    VALIDATION_ITEMS,
    Completion,
    StudyConfig,
)
from richpref.study.models import Setting, TrainingQuery, ValidationItem

__all__ = [
    "BLOCKS",
    "CACHED_TRAJECTORIES",
    "CONTENTS",
    "DEFAULT_CACHED_LEARNERS",
    "EXTERNAL_ID",
    "MAX_WIDTH",
    "METHODS",
    "SIDES",
    "SYNTHESIS_STREAM",
    "UNKNOWN",
    "Answer",
    "Block",
    "CacheCounts",
    "DomainContent",
    "DrivingContent",
    "FrameContent",
    "InvalidAnswerError",
    "LearnerCache",
    "Participants",
    "Phase",
    "Registration",
    "Side",
    "Step",
    "Study",
    "StudyContent",
    "StudyError",
    "StudyMismatchError",
    "SynthesisBelief",
    "UnknownParticipantError",
    "WrongItemError",
    "check_admin_password",
    "check_external_id",
    "content_of",
    "delete_participant",
    "export_tables",
    "feature_label",
    "has_admin_password",
    "hash_password",
    "hash_token",
    "make_admin_password",
    "participants_table",
    "png_data_url",
    "set_admin_password",
    "shared_secret",
    "stored_delta_phi",
    "stored_domain",
    "synthesis_seed",
    "synthesised_text",
    "verify_password",
]


class Study:
    """The study: a built domain, a config, shared pool scorers and a database.

    The participant API (:meth:`register`, :meth:`state`, the ``answer_*`` methods) is the
    :class:`Participants` state machine's; the study is the :class:`StudyContent` it asks
    what to show (:meth:`next_query`, :meth:`map_hypothesis`, :meth:`validation_situations`,
    :meth:`query_payload`, :meth:`validation_payload`).

    Args:
        domain: the built domain (its pool, hypotheses and test situations), of any kind.
        sessions: a session factory on a migrated database (:func:`~richpref.study.db.
            open_database`).
        config: the study's settings; stored in the database on first use, and checked
            against it afterwards.
        completion: how finished participants are sent back to a recruitment platform.
        progress: called with the name of each start-up stage before it runs.
        cached_learners: how many (participant, block) learners to keep between requests
            (:class:`LearnerCache`); 0 replays every block's answers on each request.

    Raises:
        StudyMismatchError: when the database holds another study.
        ValueError: when the config does not fit the domain.
    """

    def __init__(
        self,
        domain: Domain,
        sessions: sessionmaker[Session],
        config: StudyConfig | None = None,
        *,
        completion: Completion | None = None,
        progress: Callable[[str], None] | None = None,
        cached_learners: int = DEFAULT_CACHED_LEARNERS,
    ) -> None:
        self.domain = domain
        self.config = config or StudyConfig()
        self.completion = completion or Completion()
        self.sessions = sessions
        """The study database's session factory (the researcher's functions take it)."""
        report = progress or (lambda stage: None)
        if self.config.validation_items > domain.test_features.shape[1]:
            raise ValueError(
                f"validation_items={self.config.validation_items} exceeds the domain's "
                f"{domain.test_features.shape[1]} test situations."
            )
        self.content: DomainContent = content_of(domain, self.config, report)
        """What the study shows of its domain: the driving canvas's
        (:class:`~richpref.study._driving.DrivingContent`) or any other domain's frames
        (:class:`~richpref.study._domains.FrameContent`)."""
        self.feature_names = self.content.feature_names
        self.queries = self.content.queries()
        if self.config.queries_per_block > len(self.queries):
            raise ValueError(self.content.too_few(len(self.queries)))
        settings = {
            **self.content.settings(),
            "feature_names": json.dumps(list(self.feature_names)),
        }
        # self.queries: the pool queries the study shows, ``(Q,)``: the perceptible ones
        # (:mod:`~richpref.driving.perceptibility`), or those far enough apart.
        self._position = {int(q): k for k, q in enumerate(self.queries)}
        _check_settings(sessions, self.config, settings)
        self.scorers: dict[Block, PoolScorer] = {}
        for block in BLOCKS:
            report(f"building the selection tables of the {block} block")
            self.scorers[block] = PoolScorer(
                domain.hypotheses,
                domain.delta_phi[self.queries],
                self.config.model(block),
                self.config.acquisition,
            )
        self.grid_scorers: dict[Block, list[PoolScorer]] = {}
        """Per block with online beta (``config.beta_factors``): one scorer per model of the
        grid, the block model's own among them."""
        for block in BLOCKS:
            grid = self.config.beta_grid(block)
            if grid is not None:
                report(f"building the selection tables of the {block} block's beta grid")
                own = self.scorers[block]
                self.grid_scorers[block] = [
                    own
                    if model == own.model
                    else PoolScorer(own.hypotheses, own.delta_phi, model, self.config.acquisition)
                    for model in grid.models
                ]
        self.synthesizers: dict[Block, QuerySynthesizer] = {}
        """Per block of a study with ``config.synthesis``: the synthesis of its queries."""
        if self.config.synthesis is not None:
            for block in BLOCKS:
                report(f"compiling query synthesis for the {block} block")
                self.synthesizers[block] = QuerySynthesizer(
                    domain,
                    self.config.model(block),
                    self.config.acquisition,
                    config=self.config.synthesis,
                    scorer=self.scorers[block],
                    criterion=self.config.criterion(),
                    pool=self.queries,
                )
                self._warm_up(self.synthesizers[block])
        self.learner_cache = LearnerCache(self._new_learner, cached_learners)
        """The learners kept between requests (not part of the study's state: see
        :mod:`~richpref.study._learners`)."""
        self._participants = Participants(sessions, self.config, self.completion, self)

    # ------------------------------------------------------------------- participants
    def create_participant(self, *, simulated: bool = False) -> tuple[str, str]:
        """Registers a new participant (after consent): ``(token, code)``; see :meth:`register`."""
        registration = self.register(simulated=simulated)
        return registration.token, registration.code

    def register(
        self,
        *,
        simulated: bool = False,
        external_id: str | None = None,
        external_study: str | None = None,
        external_session: str | None = None,
    ) -> Registration:
        """Registers a participant, shows them their first query (:meth:`Participants.register`)."""
        return self._participants.register(
            simulated=simulated,
            external_id=external_id,
            external_study=external_study,
            external_session=external_session,
        )

    def resume(self, external_id: str) -> Registration:
        """A new token for a platform's participant (:meth:`Participants.resume`)."""
        return self._participants.resume(external_id)

    def state(self, token: str) -> dict:
        """What the participant sees now (:meth:`Participants.state`)."""
        return self._participants.state(token)

    def answer_query(
        self, token: str, block: Block, position: int, choice: Side, feature: str | None = None
    ) -> dict:
        """Stores a training answer, chooses the next query (:meth:`Participants.answer_query`)."""
        return self._participants.answer_query(token, block, position, choice, feature)

    def answer_validation(
        self,
        token: str,
        position: int,
        choice: Side,
        left_ratings: Sequence[int],
        right_ratings: Sequence[int],
    ) -> dict:
        """Stores a validation answer (:meth:`Participants.answer_validation`)."""
        return self._participants.answer_validation(
            token, position, choice, left_ratings, right_ratings
        )

    def answer_post(self, token: str, ratings: Sequence[int], comment: str = "") -> dict:
        """Stores the post-study questionnaire (:meth:`Participants.answer_post`)."""
        return self._participants.answer_post(token, ratings, comment)

    # ---------------------------------------------------------------------- learners
    def learner(self, block: Block, answers: Sequence) -> ActiveLearner:
        """A new learner of ``block`` that has observed ``answers`` (in order): a replay.

        The learner's pool is the study's query set (:attr:`queries`): its query ``k`` is
        pool query ``queries[k]``. A study with synthesis has a
        :class:`~richpref.study._synthesis.SynthesisBelief` (it selects nothing itself).

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: objects with ``query_index`` (a pool index), ``choice`` (0 = A),
                ``feature`` (an index, or ``None`` / -1 for none) and optionally
                ``synthesised`` (a synthesised query's stored JSON, or None), such as
                :class:`~richpref.study.answers.Answer` or
                :class:`~richpref.study.models.TrainingQuery` rows.
        """
        return self.learner_cache.replay(block, self.steps(answers))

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

    def _new_learner(self, block: Block) -> ActiveLearner:
        """A learner of ``block`` on the study's query set that has observed nothing."""
        if block in self.synthesizers:
            return SynthesisBelief(
                self.domain.hypotheses,
                self.domain.delta_phi[self.queries],
                self.config.model(block),
            )
        own = self.scorers[block]
        scorers = self.grid_scorers.get(block, [own])
        return make_learner(self.config.spec(block), own.hypotheses, own.delta_phi, scorers=scorers)

    def next_query(
        self, block: Block, answers: Sequence, participant: int | None = None
    ) -> int | SynthesizedQuery:
        """The query ``block``'s learner asks after ``answers``: its pool index, or the query.

        With ``config.synthesis`` the query is synthesised from the block's belief after
        ``answers`` (:meth:`synthesise`) and is returned as a
        :class:`~richpref.driving.synthesis.SynthesizedQuery` when it beats the pool; a pool
        query that wins is returned as its index.

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: every answer of the block so far, in order (as :meth:`learner` takes
                them).
            participant: whose answers they are; their learner is then kept between calls
                (:attr:`learner_cache`). The result is the same either way. A study with
                synthesis needs it (its number seeds the random restarts).

        Raises:
            ValueError: for a study with synthesis and no ``participant``.
        """
        if block in self.synthesizers:
            query = self.synthesise(block, answers, participant)
            return query if query.synthesised else int(query.pool_query)
        # A random selection draws from the learner's stream, which a replay starts afresh.
        keep = self.scorers[block].acquisition.uses_scores
        steps = self.steps(answers)
        with self.learner_cache.learner(participant, block, steps, keep=keep) as learner:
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
            block: ``"comparison"`` or ``"rich"``.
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
        with self.learner_cache.learner(participant, block, steps) as learner:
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
            block: ``"comparison"`` or ``"rich"``.
            answers: every answer of the block, in order (as :meth:`learner` takes them).
            participant: whose answers they are (see :meth:`next_query`).
        """
        with self.learner_cache.learner(participant, block, self.steps(answers)) as learner:
            return int(np.argmax(learner.probabilities))

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """The test situations in the order the validation phase shows them (the content's)."""
        return self.content.validation_situations(rng)

    # --------------------------------------------------------------- what is shown
    def query_payload(self, row: TrainingQuery) -> dict:
        """A training query's two trajectories as the browser shows them, left and right."""
        return self.content.query_payload(row)

    def validation_payload(self, item: ValidationItem) -> dict:
        """A validation item's two trajectories (each block's MAP reward's optimum)."""
        hyps = {"rich": item.rich_hypothesis, "comparison": item.comparison_hypothesis}
        left, right = ("rich", "comparison") if item.rich_on_left else ("comparison", "rich")
        return self.content.validation_payload(item.situation, hyps[left], hyps[right])

    def meta(self) -> dict:
        """What the front end needs once: the features in plain words, the items, the road.

        The road's geometry (``world``) is the driving content's; rendered frames need none.
        """
        return {
            "features": self.content.features(),
            "validation_items": list(VALIDATION_ITEMS),
            "post_items": list(POST_ITEMS),
            "likert_points": LIKERT_POINTS,
            "queries_per_block": self.config.queries_per_block,
            "validation_total": self.config.validation_items,
            **self.content.meta(),
        }

    # ----------------------------------------------------------------- credentials
    def shared_secret(self, name: str) -> bytes:
        """A random secret all server processes share (:func:`shared_secret`)."""
        return shared_secret(self.sessions, name)

    def set_admin_password(self, password: str) -> None:
        """Stores the hash of the admin password (replacing any earlier one)."""
        set_admin_password(self.sessions, password)

    def make_admin_password(self) -> str | None:
        """Generates and stores an admin password unless one is set; returns it, or None.

        Safe when several server processes start together: only one of them stores one.
        """
        return make_admin_password(self.sessions)

    def has_admin_password(self) -> bool:
        """Whether an admin password has been set."""
        return has_admin_password(self.sessions)

    def check_admin_password(self, password: str) -> bool:
        """Whether ``password`` is the admin password."""
        return check_admin_password(self.sessions, password)

    # ------------------------------------------------------------------ researcher side
    def participants(self) -> pd.DataFrame:
        """One row per participant: code, order, progress and timestamps."""
        return participants_table(self.sessions)

    def delete_participant(self, code: str) -> None:
        """Deletes a participant and every answer of theirs."""
        delete_participant(self.sessions, code)

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every answer as tidy tables (:func:`export_tables`)."""
        return export_tables(self.sessions)


def _check_settings(
    sessions: sessionmaker[Session], config: StudyConfig, domain_settings: dict[str, str]
) -> None:
    """Stores the study's config and domain on first use; refuses another study's database."""
    wanted = {"study_config": config.to_json(), **domain_settings}
    try:
        _claim_settings(sessions, wanted)
    except IntegrityError:  # another server process stored them at the same moment
        _claim_settings(sessions, wanted)


def _claim_settings(sessions: sessionmaker[Session], wanted: dict[str, str]) -> None:
    """Stores ``wanted`` settings that are missing; refuses when a stored one differs."""
    with sessions.begin() as session:
        for key, value in wanted.items():
            stored = session.get(Setting, key)
            if stored is None:
                session.add(Setting(key=key, value=value))
                session.flush()
            elif stored.value != value:
                raise StudyMismatchError(
                    f"this database holds a study with another {key.replace('_', ' ')} "
                    f"({stored.value[:300]}); start it with the same settings, or use "
                    "another database (--db) for a new study."
                )
