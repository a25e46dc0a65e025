"""The participant state machine: registration, the current item, and answers.

A participant goes through the phases training (each block's queries, in the participant's
block order), validation, post (the questionnaire) and done. Their whole state lives in the
database; nothing is kept in memory but what can be rebuilt from it (the learners a
:class:`QueryChooser` may cache, checked against the stored answers on every use), so a
restart loses nothing and any number of server threads or processes can serve anyone. The
item a participant sees next is always a row written in the same transaction as the answer
before it: every answer is committed before the next item is shown.

Answers are idempotent: resubmitting the answer already stored returns the current state
and changes nothing; a different answer to an answered item, or an answer to an item that
is not the current one, is a :class:`WrongItemError`.

Which query a block's learner asks, and what it has learned, comes from a
:class:`QueryChooser` (:class:`~richpref.study._selection.BlockLearners`); what a
participant is shown of the domain (the validation situations, each item's trajectories)
from a :class:`StudyContent` (the domain's content, :mod:`~richpref.study._content`). The
blocks are data (:mod:`~richpref.study.blocks`): which fields an answer holds is the block's
kind's, and a participant meets the study's blocks in rotated order.

One piece above 500 lines: every transition (registration, each kind of answer) writes the
next item in the transaction of the answer before it through one helper
(:meth:`Participants._commit_answer`), and the invariant is only visible with all of them.
"""

from __future__ import annotations

import itertools
import re
import secrets
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.driving.synthesis import SynthesizedQuery
from richpref.learning import NO_FEATURE
from richpref.study._credentials import hash_token
from richpref.study._errors import InvalidAnswerError, UnknownParticipantError, WrongItemError
from richpref.study._exports import check_status
from richpref.study._synthesis import synthesised_text
from richpref.study.answers import SIDES, UNKNOWN, Answer, Apartness, Side
from richpref.study.blocks import Block, block_kind, block_seed
from richpref.study.config import (
    CONTROL_CHARACTERS,
    LIKERT_POINTS,
    MAX_COMMENT,
    POST_ITEMS,
    VALIDATION_ITEMS,
    Completion,
    StudyConfig,
)
from richpref.study.models import (
    Participant,
    ParticipantToken,
    PostAnswer,
    PostRating,
    StoredProtocol,
    TrainingQuery,
    ValidationItem,
    ValidationRating,
    ValidationShown,
    utcnow,
)
from richpref.study.protocol import DEMONSTRATION
from richpref.study.protocol import Protocol as StudyProtocol


class QueryChooser(Protocol):
    """Each block's learner, as the state machine asks it (:mod:`~richpref.study._selection`)."""

    def next_query(
        self, block: Block, answers: Sequence[Answer], participant: int | None = None
    ) -> int | SynthesizedQuery:
        """The query ``block``'s learner asks after ``answers``: a pool index, or a query.

        A :class:`~richpref.driving.synthesis.SynthesizedQuery` is stored whole with its row
        (``query_index`` its warm start). ``answers`` are all of the block's, in order, as
        stored (with the one being committed); ``participant`` (their id) lets the learner be
        kept between calls (and seeds a synthesis).
        """

    def map_hypothesis(
        self, block: Block, answers: Sequence[Answer], participant: int | None = None
    ) -> int:
        """The most probable hypothesis of ``block``'s learner after ``answers``."""


class StudyContent(Protocol):
    """What participants are shown of the domain, as the state machine asks for it.

    The study's :class:`~richpref.study._content.DomainContent` is one.

    Attributes:
        feature_names: the features a rich answer may name, in the learner's order.
    """

    feature_names: tuple[str, ...]

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """The test situations of the validation phase, in the order they are shown."""

    def query_payload(self, row: TrainingQuery) -> dict:
        """What the browser draws for a training query."""

    def validation_payload(self, situation: int, left: int, right: int) -> dict:
        """What the browser draws for hypotheses ``left``'s and ``right``'s optima."""

    def apartness(self, row: TrainingQuery) -> Apartness:
        """How different a training query's two trajectories look."""

    def situation_apartness(self, situation: int, first: int, second: int) -> Apartness:
        """How different two hypotheses' optima look in a test situation."""


class Registration(NamedTuple):
    """A registered (or resumed) participant: the browser's token and the researcher's code."""

    token: str
    code: str
    resumed: bool


EXTERNAL_ID = re.compile(r"[A-Za-z0-9_.-]{1,128}")
"""What a recruitment platform's id may look like (Prolific's are 24 hex digits)."""


def check_external_id(name: str, value: str | None) -> None:
    """Raises :class:`InvalidAnswerError` unless ``value`` is None or an :data:`EXTERNAL_ID`."""
    if value is not None and not (isinstance(value, str) and EXTERNAL_ID.fullmatch(value)):
        raise InvalidAnswerError(
            f"{name} must be 1-128 letters, digits, '_', '-' or '.', got {str(value)[:40]!r}."
        )


class Participants:
    """Every participant's progress through the study, on a database.

    Args:
        sessions: a session factory on a migrated database.
        config: the study's settings (block sizes, the seed).
        completion: how a finished participant is sent back to a recruitment platform.
        content: what participants are shown of the domain.
        learners: each block's learner (the next query, the MAP hypothesis).
        protocol: what participants consent to (stored by the study: its digest is each
            new participant's consent) and what withdrawing does.
    """

    def __init__(
        self,
        sessions: sessionmaker[Session],
        config: StudyConfig,
        completion: Completion,
        content: StudyContent,
        learners: QueryChooser,
        protocol: StudyProtocol = DEMONSTRATION,
    ) -> None:
        self._sessions = sessions
        self._config = config
        self._completion = completion
        self._content = content
        self._learners = learners
        self._protocol = protocol
        self._consent = protocol.digest()
        self._questionnaires = {self._consent: protocol.questionnaire}

    # ------------------------------------------------------------------- registration
    def register(
        self,
        *,
        simulated: bool = False,
        status: str = "real",
        external_id: str | None = None,
        external_study: str | None = None,
        external_session: str | None = None,
    ) -> Registration:
        """Registers a participant (after consent) and shows them their first query.

        Args:
            simulated: marks a simulated participant (excluded from analyses by default).
            status: ``real``, ``pilot`` or ``test`` (:data:`~richpref.study.config.STATUSES`;
                only real participants are analysed by default). A resumed participant keeps
                theirs.
            external_id: a recruitment platform's participant id (e.g. ``PROLIFIC_PID``). When
                a participant with this id exists, they are resumed (:meth:`resume`) instead.
            external_study: the platform's study id, stored as given.
            external_session: the platform's session id, stored as given.

        Returns:
            The secret token the participant's browser keeps, the pseudonymous code the
            researcher sees, and whether an existing participant was resumed.

        Raises:
            InvalidAnswerError: for an external id that is not 1-128 letters, digits, ``_``,
                ``-`` or ``.``.
        """
        ids = {
            "external_id": external_id,
            "external_study": external_study,
            "external_session": external_session,
        }
        for name, value in ids.items():
            check_external_id(name, value)
        check_status(status)
        if external_id is not None:
            try:
                return self.resume(external_id)
            except UnknownParticipantError:
                pass
        token = secrets.token_urlsafe(32)
        try:
            with self._sessions.begin() as session:
                participant = Participant(
                    code=secrets.token_hex(4).upper(),
                    block_order="",
                    seed=0,
                    simulated=simulated,
                    status=status,
                    consent_digest=self._consent,
                    **ids,
                )
                session.add(participant)
                session.flush()
                session.add(
                    ParticipantToken(token_hash=hash_token(token), participant_id=participant.id)
                )
                participant.block_order = ",".join(_order(participant.id, self._config.blocks))
                seeds = np.random.SeedSequence([self._config.seed, participant.id])
                participant.seed = int(seeds.generate_state(1)[0])
                session.add(self._new_query(participant, participant.blocks[0], 0, []))
                code = participant.code
        except IntegrityError:
            if external_id is None:
                raise
            return self.resume(external_id)  # the same id registered concurrently
        return Registration(token, code, resumed=False)

    def resume(self, external_id: str) -> Registration:
        """A new token for the participant with a recruitment platform's ``external_id``.

        Earlier tokens keep working (the participant may have another tab open).

        Raises:
            UnknownParticipantError: when no participant has this external id.
            InvalidAnswerError: for a malformed id.
        """
        check_external_id("external_id", external_id)
        if external_id is None:
            raise InvalidAnswerError("external_id is required.")
        token = secrets.token_urlsafe(32)
        with self._sessions.begin() as session:
            participant = session.scalar(
                select(Participant).where(Participant.external_id == external_id)
            )
            if participant is None:
                raise UnknownParticipantError("no participant has this external id.")
            session.add(
                ParticipantToken(token_hash=hash_token(token), participant_id=participant.id)
            )
            code = participant.code
        return Registration(token, code, resumed=True)

    def _active(self, session: Session, token: str) -> Participant:
        """The participant of ``token``, who must not have withdrawn (to answer anything)."""
        participant = self._participant(session, token)
        if participant.withdrawn_at is not None:
            raise WrongItemError("you have withdrawn from the study: nothing more is asked.")
        return participant

    def _participant(self, session: Session, token: str) -> Participant:
        if not isinstance(token, str) or not token:
            raise UnknownParticipantError("no participant token given.")
        participant = session.scalar(
            select(Participant)
            .join(ParticipantToken)
            .where(ParticipantToken.token_hash == hash_token(token))
        )
        if participant is None:
            raise UnknownParticipantError(
                "unknown participant token: start the study again from its first page."
            )
        return participant

    # -------------------------------------------------------------------- next items
    def _new_query(
        self, participant: Participant, block: Block, position: int, answers: Sequence[Answer]
    ) -> TrainingQuery:
        query = self._learners.next_query(block, answers, participant.id)
        synthesised = None
        if isinstance(query, SynthesizedQuery):  # the pool query that won is a pool query
            synthesised = synthesised_text(query) if query.synthesised else None
            query = query.pool_query
        side = _rng(participant, block_seed(block), position).random() < 0.5
        row = TrainingQuery(
            participant_id=participant.id,
            block=block,
            position=position,
            query_index=int(query),
            a_on_left=bool(side),
            synthesised=synthesised,
        )
        for column, value in self._content.apartness(row).columns().items():
            setattr(row, column, value)
        return row

    def _validation_items(
        self, participant: Participant, answers: dict[Block, list[Answer]]
    ) -> list[ValidationItem]:
        """The validation situations, each showing two blocks' MAP rewards' optima.

        With the paper's two blocks every item shows both; with more, the items go through
        the pairs of blocks in turn. Which block's trajectory is on the left is random.

        Each item takes the next situation of the content's random order in which its two
        trajectories pass the study's criterion (:meth:`DomainContent.situation_apartness`:
        two drives a person cannot tell apart would make the choice and the ratings a
        guess). Where none is left, it takes the unused situation whose pair is most
        separated, recorded as not apart (``apart`` false) for the analysis to count; when
        both blocks learned the same hypothesis, every situation is such a one.
        """
        blocks = participant.blocks
        maps = {
            block: self._learners.map_hypothesis(block, answers[block], participant.id)
            for block in blocks
        }
        pairs = list(itertools.combinations(blocks, 2))
        rng = _rng(participant, len(blocks))
        order = self._content.validation_situations(rng)
        items = []
        for k in range(self._config.validation_items):
            first, second = sorted(pairs[k % len(pairs)], key=block_seed)
            measured = {
                s: self._content.situation_apartness(s, maps[first], maps[second]) for s in order
            }
            apart = [s for s in order if measured[s].apart]
            situation = apart[0] if apart else max(order, key=lambda s: measured[s].separation)
            order.remove(situation)
            # Drawn as the paper's two blocks always were: the later block left half the time.
            left, right = (second, first) if rng.random() < 0.5 else (first, second)
            shown = [
                ValidationShown(side=side, block=block, hypothesis=maps[block])
                for side, block in zip(SIDES, (left, right), strict=True)
            ]
            items.append(
                ValidationItem(
                    participant_id=participant.id,
                    position=k,
                    situation=int(situation),
                    shown=shown,
                    **measured[situation].columns(),
                )
            )
        return items

    # -------------------------------------------------------------------- withdrawal
    def withdraw(self, token: str) -> dict:
        """Withdraws the participant, from any phase, as the protocol says.

        Under ``on_withdrawal = "delete"`` the participant and every answer of theirs are
        deleted (their token then names nobody); under ``"flag"`` the answers stay, marked
        with the time of withdrawal, and the analysis leaves them out. Withdrawing twice is
        the same as once.

        Returns:
            The ``withdrawn`` state (with ``deleted`` true when the answers were deleted).

        Raises:
            UnknownParticipantError: for an unknown token.
        """
        with self._sessions.begin() as session:
            participant = self._participant(session, token)
            code = participant.code
            if self._protocol.on_withdrawal == "delete":
                session.delete(participant)
                return _withdrawn_state(code)
            if participant.withdrawn_at is None:
                participant.withdrawn_at = utcnow()
            return self._state(session, participant) | {"deleted": False}

    # ------------------------------------------------------------------------- state
    def state(self, token: str) -> dict:
        """What the participant sees now.

        Returns:
            ``code``, ``blocks`` (the participant's block order) and ``online`` (whether
            they came from a recruitment platform), and their ``phase``: in ``training``,
            the ``block``, its ``block_number``, the ``position`` of the query in it, the
            block's ``total`` and the ``query``; in ``validation``, the ``position``, the
            ``total`` and the ``item``; in ``post``, the questionnaire's ``items``; in
            ``done``, the ``completion`` (a code and a URL, or None).

        Raises:
            UnknownParticipantError: for an unknown token.
        """
        with self._sessions() as session:
            return self._state(session, self._participant(session, token))

    def _state(self, session: Session, participant: Participant) -> dict:
        base = {
            "code": participant.code,
            "blocks": list(participant.blocks),
            "online": participant.external_id is not None,
        }
        if participant.withdrawn_at is not None:
            return base | {"phase": "withdrawn"}
        pending = session.scalar(
            select(TrainingQuery)
            .where(TrainingQuery.participant_id == participant.id)
            .where(TrainingQuery.answered_at.is_(None))
        )
        if pending is not None:
            return base | {
                "phase": "training",
                "block": pending.block,
                "kind": block_kind(pending.block).to_json(),
                "block_number": participant.blocks.index(pending.block) + 1,
                "position": pending.position,
                "total": self._config.queries_per_block,
                "query": self._content.query_payload(pending),
            }
        item = session.scalar(
            select(ValidationItem)
            .where(ValidationItem.participant_id == participant.id)
            .where(ValidationItem.answered_at.is_(None))
            .order_by(ValidationItem.position)
        )
        if item is not None:
            return base | {
                "phase": "validation",
                "position": item.position,
                "total": self._config.validation_items,
                "item": self._content.validation_payload(
                    item.situation, *(item.sides[side].hypothesis for side in SIDES)
                ),
            }
        if participant.completed_at is None:
            return base | {
                "phase": "post",
                "items": list(self._questionnaire(session, participant)),
            }
        return base | {"phase": "done", "completion": self._completion.to_dict()}

    def _questionnaire(self, session: Session, participant: Participant) -> tuple[str, ...]:
        """The post-study items of the protocol the participant consented to.

        Participants from before protocols were stored answer Table 2's items.
        """
        digest = participant.consent_digest
        if digest is None:
            return POST_ITEMS
        if digest not in self._questionnaires:
            stored = session.get(StoredProtocol, digest)
            items = (
                POST_ITEMS if stored is None else StudyProtocol.from_json(stored.text).questionnaire
            )
            self._questionnaires[digest] = items
        return self._questionnaires[digest]

    # ----------------------------------------------------------------------- answers
    def _commit_answer(self, token: str, find, values_of, follow_up, what: str) -> dict:
        """Runs one answer: read, compute, then write in one short transaction.

        Args:
            token: the participant's token.
            find: ``find(session, participant)`` returns the answered item's row, or raises
                :class:`WrongItemError` when there is none.
            values_of: ``values_of(row)`` returns the columns the answer sets on ``row``.
            follow_up: ``follow_up(session, participant, row, values)`` checks that ``row`` is
                the current item and returns the rows to show next (written with the answer).
            what: names the item in the error for a changed answer.

        Returns:
            The new state. Resubmitting the stored answer (also one that raced in from another
            request) returns the state and writes nothing; a different answer to an answered
            item is a :class:`WrongItemError`.
        """

        def check_unchanged(row) -> None:
            values = values_of(row)
            if row.answered_at is None or {k: getattr(row, k) for k in values} != values:
                raise WrongItemError(
                    f"{what} was already answered differently; answers cannot be changed."
                )

        with self._sessions() as session:
            participant = self._active(session, token)
            row = find(session, participant)
            if row.answered_at is not None:
                check_unchanged(row)
                return self._state(session, participant)
            values = values_of(row)
            new_rows = follow_up(session, participant, row, values)
            table, row_id, participant_id = type(row), row.id, participant.id
            columns = {k: v for k, v in values.items() if k in table.__table__.columns}
        try:
            with self._sessions.begin() as session:
                done = session.execute(
                    update(table)
                    .where(table.id == row_id)
                    .where(table.answered_at.is_(None))
                    .values(answered_at=utcnow(), **columns)
                )
                if done.rowcount != 1:
                    raise _Concurrent
                session.add_all(new_rows)
                session.execute(
                    update(Participant)
                    .where(Participant.id == participant_id)
                    .values(updated_at=utcnow())
                )
        except (_Concurrent, IntegrityError):
            with self._sessions() as session:
                check_unchanged(find(session, self._participant(session, token)))
        return self.state(token)

    def _missing(self, session: Session, participant: Participant, what: str) -> WrongItemError:
        state = self._state(session, participant)
        return WrongItemError(
            f"there is no {what} for you yet; your current item is {_describe(state)}."
        )

    def answer_query(
        self, token: str, block: Block, position: int, choice: Side, feature: str | None = None
    ) -> dict:
        """Stores a training answer and chooses the next query.

        Args:
            token: the participant's token.
            block: the block of the current query (one of ``StudyConfig.blocks``).
            position: the current query's position in its block (0-based).
            choice: ``"left"`` or ``"right"``: the trajectory the participant prefers.
            feature: in a block that asks it (a rich block), the most responsible feature's
                name or :data:`~richpref.study.answers.UNKNOWN` ("I don't know"); in one that
                does not (comparison-only), ``None``.

        Returns:
            The new state (:meth:`state`).

        Raises:
            UnknownParticipantError: for an unknown token.
            InvalidAnswerError: for a value outside the allowed ones.
            WrongItemError: when the query is not the current item, or was answered
                differently.
        """
        blocks = self._config.blocks
        if block not in blocks:
            raise InvalidAnswerError(f"block must be one of {blocks}, got {block!r}.")
        if choice not in SIDES:
            raise InvalidAnswerError(f"choice must be 'left' or 'right', got {choice!r}.")
        asks_feature = block_kind(block).asks_feature
        if not asks_feature and feature is not None:
            raise InvalidAnswerError(f"the {block} block asks no feature; send feature=null.")
        names = self._content.feature_names
        if asks_feature and feature not in (*names, UNKNOWN):
            raise InvalidAnswerError(
                f"feature must be one of {[*names, UNKNOWN]} in the {block} block, got {feature!r}."
            )
        feature_index = None
        if asks_feature:
            feature_index = NO_FEATURE if feature == UNKNOWN else names.index(feature)

        def find(session, participant) -> TrainingQuery:
            row = session.scalar(
                select(TrainingQuery).where(
                    TrainingQuery.participant_id == participant.id,
                    TrainingQuery.block == block,
                    TrainingQuery.position == position,
                )
            )
            if row is None:
                raise self._missing(session, participant, f"query {position} in the {block} block")
            return row

        def values_of(row: TrainingQuery) -> dict:
            return {"choice": int((choice == "left") != row.a_on_left), "feature": feature_index}

        def follow_up(session, participant, row, values) -> list:
            # An unanswered training row is always the participant's current item.
            answers = session.scalars(
                select(TrainingQuery)
                .where(TrainingQuery.participant_id == participant.id)
                .where(TrainingQuery.answered_at.is_not(None))
                .order_by(TrainingQuery.position)
            )
            by_block: dict[Block, list[Answer]] = {b: [] for b in participant.blocks}
            for r in answers:
                by_block[r.block].append(Answer(r.query_index, r.choice, r.feature, r.synthesised))
            by_block[block].append(
                Answer(row.query_index, values["choice"], feature_index, row.synthesised)
            )
            if position + 1 < self._config.queries_per_block:
                return [self._new_query(participant, block, position + 1, by_block[block])]
            following = participant.blocks.index(block) + 1
            if following < len(participant.blocks):
                after = participant.blocks[following]
                return [self._new_query(participant, after, 0, by_block[after])]
            return self._validation_items(participant, by_block)

        return self._commit_answer(
            token, find, values_of, follow_up, f"query {position} of the {block} block"
        )

    def answer_validation(
        self,
        token: str,
        position: int,
        choice: Side,
        left_ratings: Sequence[int],
        right_ratings: Sequence[int],
    ) -> dict:
        """Stores a validation answer: the preferred side and the Table 1 ratings of each.

        Args:
            token: the participant's token.
            position: the current validation item (0-based).
            choice: ``"left"`` or ``"right"``.
            left_ratings: the four ratings (1-7) of the left trajectory, in Table 1's order.
            right_ratings: the same for the right one.

        Returns:
            The new state (:meth:`state`).

        Raises:
            UnknownParticipantError: for an unknown token.
            InvalidAnswerError: for a value outside the allowed ones.
            WrongItemError: when the item is not the current one, or was answered differently.
        """
        if choice not in SIDES:
            raise InvalidAnswerError(f"choice must be 'left' or 'right', got {choice!r}.")
        left = _ratings("left_ratings", left_ratings, len(VALIDATION_ITEMS))
        right = _ratings("right_ratings", right_ratings, len(VALIDATION_ITEMS))

        def find(session, participant) -> ValidationItem:
            item = session.scalar(
                select(ValidationItem).where(
                    ValidationItem.participant_id == participant.id,
                    ValidationItem.position == position,
                )
            )
            if item is None:
                raise self._missing(session, participant, f"validation item {position}")
            return item

        def values_of(item: ValidationItem) -> dict:
            sides = item.sides
            ratings = {sides["left"].block: left, sides["right"].block: right}
            return {"chosen": sides[choice].block, "ratings": ratings}

        def follow_up(session, participant, item, values) -> list:
            state = self._state(session, participant)  # items are answered in order
            if state["phase"] != "validation" or state["position"] != position:
                raise WrongItemError(f"your current item is {_describe(state)}.")
            return [
                ValidationRating(item_id=item.id, block=block, question=k + 1, rating=rating)
                for block, ratings in values["ratings"].items()
                for k, rating in enumerate(ratings)
            ]

        return self._commit_answer(token, find, values_of, follow_up, f"validation item {position}")

    def answer_post(self, token: str, ratings: Sequence[int], comment: str = "") -> dict:
        """Stores the post-study questionnaire and completes the participation.

        ``ratings`` rate the items of the participant's protocol
        (:attr:`~richpref.study.protocol.Protocol.questionnaire`), in its order.

        Returns:
            The final state (:meth:`state`).

        Raises:
            UnknownParticipantError: for an unknown token.
            InvalidAnswerError: for a rating outside 1-7 or a comment that is too long.
            WrongItemError: before the questionnaire's turn, or when it was answered
                differently.
        """
        if not isinstance(comment, str):
            raise InvalidAnswerError("comment must be text.")
        if len(comment) > MAX_COMMENT:
            raise InvalidAnswerError(f"comment must be at most {MAX_COMMENT} characters.")
        control = _control_character(comment)
        if control is not None:
            raise InvalidAnswerError(
                f"comment holds the control character U+{ord(control):04X} at position "
                f"{comment.index(control)}: remove it (tab and line breaks are fine)."
            )
        with self._sessions() as session:
            participant = self._active(session, token)
            values = _ratings("ratings", ratings, len(self._questionnaire(session, participant)))
            state = self._state(session, participant)
            if state["phase"] == "done":
                stored = session.get(PostAnswer, participant.id)
                if (stored.ratings, stored.comment) != (values, comment):
                    raise WrongItemError(
                        "the questionnaire was already answered differently; answers cannot "
                        "be changed."
                    )
                return state
            if state["phase"] != "post":
                raise WrongItemError(f"your current item is {_describe(state)}.")
            participant_id = participant.id
        try:
            with self._sessions.begin() as session:
                now = utcnow()
                session.add(
                    PostAnswer(
                        participant_id=participant_id,
                        answered_at=now,
                        comment=comment,
                        rating_rows=[
                            PostRating(question=k, rating=v) for k, v in enumerate(values, start=1)
                        ],
                    )
                )
                session.execute(
                    update(Participant)
                    .where(Participant.id == participant_id)
                    .values(completed_at=now, updated_at=now)
                )
        except IntegrityError:
            return self.answer_post(token, ratings, comment)  # raced: now "done"; re-check
        return self.state(token)


class _Concurrent(Exception):
    """Another request answered the same item between our read and our write."""


def _order(number: int, blocks: tuple[Block, ...]) -> tuple[Block, ...]:
    """Counterbalancing: participant ``number`` (from 1) meets ``blocks`` rotated by ``number - 1``.

    With the paper's two blocks, odd numbers start with comparisons and even with rich.
    """
    shift = (number - 1) % len(blocks)
    return blocks[shift:] + blocks[:shift]


def _rng(participant: Participant, *keys: int) -> np.random.Generator:
    """A participant's random stream for one purpose (``keys``): sides, validation items."""
    return np.random.default_rng(np.random.SeedSequence([participant.seed, *keys]))


def _ratings(name: str, values, count: int) -> list[int]:
    values = list(values) if isinstance(values, list | tuple) else None
    if values is None or len(values) != count:
        raise InvalidAnswerError(f"{name} must be a list of {count} ratings.")
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= LIKERT_POINTS:
            raise InvalidAnswerError(
                f"{name} must hold whole numbers from 1 to {LIKERT_POINTS}, got {value!r}."
            )
    return values


def _withdrawn_state(code: str) -> dict:
    """What a participant whose answers were deleted sees: only that they withdrew."""
    return {"code": code, "blocks": [], "online": False, "phase": "withdrawn", "deleted": True}


def _describe(state: dict) -> str:
    if state["phase"] == "training":
        return f"query {state['position']} of the {state['block']} block"
    if state["phase"] == "validation":
        return f"validation item {state['position']}"
    return {
        "post": "the post-study questionnaire",
        "done": "nothing: the study is complete",
        "withdrawn": "nothing: you have withdrawn from the study",
    }[state["phase"]]


def _control_character(text: str) -> str | None:
    """The first of :data:`~richpref.study.config.CONTROL_CHARACTERS` in ``text``, or None."""
    found = re.search(f"[{CONTROL_CHARACTERS}]", text)
    return None if found is None else found.group()
