"""The study's logic, independent of HTTP: participants, their state, and their answers.

A participant's whole state lives in the database; the server keeps nothing per participant
in memory, so a restart loses nothing and any number of server threads can serve anyone.
The item a participant sees next (a training query, a validation situation, the post-study
questionnaire) is always a row written in the same transaction as the answer before it:
every answer is committed before the next query is shown.

Choosing the next query replays the block's answers into a fresh
:class:`~richpref.learning.Learner` (cheap: one belief update per answer) and runs one
selection step on the pool scorer the study shares across participants (the expensive
moment table is built once at start-up).

Answers are idempotent: resubmitting the answer already stored returns the current state
and changes nothing; a different answer to an answered item, or an answer to an item that
is not the current one, is a :class:`WrongItemError` (HTTP 409).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
import secrets
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.driving import artifact
from richpref.driving.perceptibility import DomainPaths, perceptible_queries
from richpref.driving.pool import DrivingDomain
from richpref.driving.world import FEATURE_NAMES
from richpref.learning import NO_FEATURE, Learner, PoolScorer
from richpref.study.config import (
    BLOCKS,
    FEATURE_LABELS,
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
    Setting,
    TrainingQuery,
    ValidationItem,
    utcnow,
)

SIDES = ("left", "right")
UNKNOWN = "unknown"
"""The feature answer "I don't know"."""
METHODS = ("rich", "comparison")


class StudyError(Exception):
    """A request the study refuses; ``status`` is the HTTP status it maps to."""

    status = 400


class UnknownParticipantError(StudyError):
    """No participant has this token (or the participant was deleted)."""

    status = 404


class WrongItemError(StudyError):
    """An answer to an item that is not the participant's current one, or a changed answer."""

    status = 409


class InvalidAnswerError(StudyError):
    """An answer outside the allowed values."""

    status = 422


class StudyMismatchError(ValueError):
    """The database belongs to a study with another config or another driving domain."""


def hash_token(token: str) -> str:
    """SHA-256 of a participant's token: only the hash is stored."""
    return hashlib.sha256(token.encode()).hexdigest()


def hash_password(password: str, *, salt: bytes | None = None) -> str:
    """A salted scrypt hash of ``password``, as ``scrypt$n$r$p$salt$hash`` (hex)."""
    if not password:
        raise ValueError("the admin password must not be empty.")
    salt = salt or secrets.token_bytes(16)
    n, r, p = 2**14, 8, 1
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    return f"scrypt${n}${r}${p}${salt.hex()}${digest.hex()}"


def verify_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches a :func:`hash_password` string (constant time)."""
    try:
        kind, n, r, p, salt, digest = stored.split("$")
        if kind != "scrypt":
            return False
        candidate = hashlib.scrypt(
            password.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r), p=int(p), dklen=32
        )
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(candidate.hex(), digest)


def _states(array: np.ndarray) -> list[list[float]]:
    return np.round(np.asarray(array, dtype=np.float64), 6).tolist()


class Study:
    """The study: a driving domain, a config, shared pool scorers and a database.

    Args:
        domain: the built driving domain (its pool, hypotheses and test situations).
        sessions: a session factory on a migrated database (:func:`~richpref.study.db.
            open_database`).
        config: the study's settings; stored in the database on first use, and checked
            against it afterwards.

    Raises:
        StudyMismatchError: when the database holds another study.
        ValueError: when the config does not fit the domain.
    """

    def __init__(
        self,
        domain: DrivingDomain,
        sessions: sessionmaker[Session],
        config: StudyConfig | None = None,
        *,
        completion: Completion | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> None:
        self.domain = domain
        self.config = config or StudyConfig()
        self.completion = completion or Completion()
        self._sessions = sessions
        report = progress or (lambda stage: None)
        if self.config.validation_items > domain.test_features.shape[1]:
            raise ValueError(
                f"validation_items={self.config.validation_items} exceeds the domain's "
                f"{domain.test_features.shape[1]} test situations."
            )
        report("rolling out every drive of the domain")
        self.paths = DomainPaths.of(domain)
        report("choosing the queries people can tell apart")
        self.queries = perceptible_queries(domain, self.config.criterion(), self.paths)
        """The pool queries the study shows (:mod:`~richpref.driving.perceptibility`), ``(Q,)``."""
        if self.config.queries_per_block > len(self.queries):
            raise ValueError(
                f"queries_per_block={self.config.queries_per_block} exceeds the "
                f"{len(self.queries)} queries of the pool ({domain.delta_phi.shape[0]}) whose "
                f"drives pass the perceptibility criterion (min_separation="
                f"{self.config.min_separation}, min_travel={self.config.min_travel}); ask fewer "
                "queries, lower the criterion, or build a larger domain."
            )
        self._position = {int(q): k for k, q in enumerate(self.queries)}
        self._check_settings()
        self.scorers = {}
        for block in BLOCKS:
            report(f"building the selection tables of the {block} block")
            self.scorers[block] = PoolScorer(
                domain.hypotheses,
                domain.delta_phi[self.queries],
                self.config.model(block),
                self.config.acquisition,
            )

    # ----------------------------------------------------------------- settings and admin
    def _check_settings(self) -> None:
        wanted = {
            "study_config": self.config.to_json(),
            "domain": artifact.config_hash(self.domain.config),
            "domain_config": json.dumps(artifact.config_to_dict(self.domain.config)),
        }
        try:
            _claim_settings(self._sessions, wanted)
        except IntegrityError:  # another server process stored them at the same moment
            _claim_settings(self._sessions, wanted)

    def shared_secret(self, name: str) -> bytes:
        """A random 32-byte secret stored in the database under ``name``, made on first use.

        Every server process on the database gets the same one (e.g. the admin pages' CSRF
        key, so that a token one worker issued is valid on another).
        """
        key = f"secret_{name}"
        for _ in range(2):
            with self._sessions() as session:
                stored = session.get(Setting, key)
            if stored is not None:
                return bytes.fromhex(stored.value)
            try:
                with self._sessions.begin() as session:
                    session.add(Setting(key=key, value=secrets.token_hex(32)))
            except IntegrityError:
                pass  # another process made it at the same moment: read theirs
        with self._sessions() as session:
            return bytes.fromhex(session.get(Setting, key).value)

    def set_admin_password(self, password: str) -> None:
        """Stores the hash of the admin password (replacing any earlier one)."""
        set_admin_password(self._sessions, password)

    def make_admin_password(self) -> str | None:
        """Generates and stores an admin password unless one is set; returns it, or None.

        Safe when several server processes start together: only one of them stores one.
        """
        password = secrets.token_urlsafe(12)
        try:
            with self._sessions.begin() as session:
                if session.get(Setting, "admin_password") is not None:
                    return None
                session.add(Setting(key="admin_password", value=hash_password(password)))
        except IntegrityError:
            return None
        return password

    def has_admin_password(self) -> bool:
        """Whether an admin password has been set."""
        with self._sessions() as session:
            return session.get(Setting, "admin_password") is not None

    def check_admin_password(self, password: str) -> bool:
        """Whether ``password`` is the admin password."""
        with self._sessions() as session:
            stored = session.get(Setting, "admin_password")
        return stored is not None and verify_password(password, stored.value)

    # ------------------------------------------------------------------- participants
    def _order(self, number: int) -> tuple[str, ...]:
        """Counterbalancing: odd participant numbers start with comparisons, even with rich."""
        return BLOCKS if number % 2 == 1 else BLOCKS[::-1]

    def _rng(self, participant: Participant, *keys: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([participant.seed, *keys]))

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
        """Registers a participant (after consent) and shows them their first query.

        Args:
            simulated: marks a simulated participant (excluded from analyses by default).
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
                    **ids,
                )
                session.add(participant)
                session.flush()
                session.add(
                    ParticipantToken(token_hash=hash_token(token), participant_id=participant.id)
                )
                participant.block_order = ",".join(self._order(participant.id))
                state = np.random.SeedSequence([self.config.seed, participant.id]).generate_state(1)
                participant.seed = int(state[0])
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

    # ---------------------------------------------------------------------- learners
    def learner(self, block: str, answers: Sequence) -> Learner:
        """A learner of ``block`` that has observed ``answers`` (in order).

        The learner's pool is the study's query set (:attr:`queries`): its query ``k`` is
        pool query ``queries[k]``.

        Args:
            block: ``"comparison"`` or ``"rich"``.
            answers: objects with ``query_index`` (a pool index), ``choice`` (0 = A) and
                ``feature`` (an index, or ``None`` / -1 for none), such as
                :class:`TrainingQuery` rows.
        """
        learner = Learner(
            None,
            None,
            self.config.model(block),
            self.config.acquisition,
            scorer=self.scorers[block],
        )
        for row in answers:
            feature = None if row.feature in (None, NO_FEATURE) else row.feature
            learner.observe(row.choice, feature, query=self._position[int(row.query_index)])
        return learner

    def next_query(self, block: str, answers: Sequence) -> int:
        """The pool index of the query ``block``'s learner asks after ``answers``."""
        return int(self.queries[self.learner(block, answers).select()])

    def _new_query(
        self, participant: Participant, block: str, position: int, answers: Sequence
    ) -> TrainingQuery:
        query = self.next_query(block, answers)
        side = self._rng(participant, BLOCKS.index(block), position).random() < 0.5
        return TrainingQuery(
            participant_id=participant.id,
            block=block,
            position=position,
            query_index=query,
            a_on_left=bool(side),
        )

    def _validation_items(self, participant: Participant, answers: dict) -> list[ValidationItem]:
        """The validation situations, with each block's MAP reward's optimal trajectory."""
        maps = {}
        for block in BLOCKS:
            probs = self.learner(block, answers[block]).probabilities
            maps[block] = int(np.argmax(probs))
        rng = self._rng(participant, len(BLOCKS))
        spe = self.domain.config.test_starts_per_env
        num_envs = self.domain.test_features.shape[1] // spe
        # One situation per test environment (a random start of it) before any repeats.
        starts = rng.permuted(np.tile(np.arange(spe), (num_envs, 1)), axis=1)
        order = [
            env * spe + starts[env, round_]
            for round_ in range(spe)
            for env in rng.permutation(num_envs)
        ]
        return [
            ValidationItem(
                participant_id=participant.id,
                position=k,
                situation=int(order[k]),
                rich_hypothesis=maps["rich"],
                comparison_hypothesis=maps["comparison"],
                rich_on_left=bool(rng.random() < 0.5),
            )
            for k in range(self.config.validation_items)
        ]

    # ------------------------------------------------------------------------- state
    def state(self, token: str) -> dict:
        """What the participant sees now (see :meth:`_state` for the shape)."""
        with self._sessions() as session:
            return self._state(session, self._participant(session, token))

    def _state(self, session: Session, participant: Participant) -> dict:
        base = {
            "code": participant.code,
            "blocks": list(participant.blocks),
            "online": participant.external_id is not None,
        }
        pending = session.scalar(
            select(TrainingQuery)
            .where(TrainingQuery.participant_id == participant.id)
            .where(TrainingQuery.answered_at.is_(None))
        )
        if pending is not None:
            return base | {
                "phase": "training",
                "block": pending.block,
                "block_number": participant.blocks.index(pending.block) + 1,
                "position": pending.position,
                "total": self.config.queries_per_block,
                "query": self._query_payload(pending),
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
                "total": self.config.validation_items,
                "item": self._validation_payload(item),
            }
        if participant.completed_at is None:
            return base | {"phase": "post", "items": list(POST_ITEMS)}
        return base | {"phase": "done", "completion": self.completion.to_dict()}

    def _query_payload(self, row: TrainingQuery) -> dict:
        domain = self.domain
        env, (a, b) = domain.query_env[row.query_index], domain.query_pair[row.query_index]
        left, right = (a, b) if row.a_on_left else (b, a)
        sign = 1.0 if row.a_on_left else -1.0
        return {
            "kind": str(domain.train.kinds[env]),
            "left": _states(self.paths.train[env, left]),
            "right": _states(self.paths.train[env, right]),
            "other": _states(self.paths.train_other[env]),
            # The learner's view of the query, left minus right (for simulated participants).
            "delta_phi": np.round(sign * domain.delta_phi[row.query_index], 9).tolist(),
        }

    def _validation_payload(self, item: ValidationItem) -> dict:
        s = item.situation
        hyps = {"rich": item.rich_hypothesis, "comparison": item.comparison_hypothesis}
        left, right = ("rich", "comparison") if item.rich_on_left else ("comparison", "rich")
        return {
            "kind": str(self.domain.test.kinds[s]),
            "left": _states(self.paths.test[hyps[left], s]),
            "right": _states(self.paths.test[hyps[right], s]),
            "other": _states(self.paths.test_other[s]),
            # Each trajectory's features (the units of the learner), for simulated participants.
            "left_features": np.round(self.domain.test_features[hyps[left], s], 9).tolist(),
            "right_features": np.round(self.domain.test_features[hyps[right], s], 9).tolist(),
        }

    def meta(self) -> dict:
        """What the front end needs once: the features in plain words, items, the road."""
        world = self.domain.config.world
        return {
            "features": [
                {"name": name, "label": FEATURE_LABELS[name][0], "text": FEATURE_LABELS[name][1]}
                for name in FEATURE_NAMES
            ],
            "validation_items": list(VALIDATION_ITEMS),
            "post_items": list(POST_ITEMS),
            "likert_points": LIKERT_POINTS,
            "queries_per_block": self.config.queries_per_block,
            "validation_total": self.config.validation_items,
            "world": {
                "lane_centers": list(world.lane_centers),
                "lane_width": world.lane_width,
                "fences": list(world.fences),
                "road_half_width": world.road_half_width,
                "dt": world.dt,
                "car_length": 0.09,
                "car_width": 0.045,
            },
        }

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
            participant = self._participant(session, token)
            row = find(session, participant)
            if row.answered_at is not None:
                check_unchanged(row)
                return self._state(session, participant)
            values = values_of(row)
            new_rows = follow_up(session, participant, row, values)
            table, row_id, participant_id = type(row), row.id, participant.id
        try:
            with self._sessions.begin() as session:
                done = session.execute(
                    update(table)
                    .where(table.id == row_id)
                    .where(table.answered_at.is_(None))
                    .values(answered_at=utcnow(), **values)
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
        self, token: str, block: str, position: int, choice: str, feature: str | None = None
    ) -> dict:
        """Stores a training answer and chooses the next query.

        Args:
            token: the participant's token.
            block: ``"comparison"`` or ``"rich"``; must be the block of the current query.
            position: the current query's position in its block (0-based).
            choice: ``"left"`` or ``"right"``: the trajectory the participant prefers.
            feature: in the rich block, the most responsible feature's name or
                :data:`UNKNOWN` ("I don't know"); in the comparison block, ``None``.

        Returns:
            The new state (:meth:`state`).
        """
        if block not in BLOCKS:
            raise InvalidAnswerError(f"block must be one of {BLOCKS}, got {block!r}.")
        if choice not in SIDES:
            raise InvalidAnswerError(f"choice must be 'left' or 'right', got {choice!r}.")
        if block == "comparison" and feature is not None:
            raise InvalidAnswerError("the comparison block asks no feature; send feature=null.")
        if block == "rich" and feature not in (*FEATURE_NAMES, UNKNOWN):
            raise InvalidAnswerError(
                f"feature must be one of {[*FEATURE_NAMES, UNKNOWN]} in the rich block, "
                f"got {feature!r}."
            )
        feature_index = None
        if block == "rich":
            feature_index = NO_FEATURE if feature == UNKNOWN else FEATURE_NAMES.index(feature)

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
            by_block = {b: [] for b in BLOCKS}
            for r in answers:
                by_block[r.block].append(Answer(r.query_index, r.choice, r.feature))
            by_block[block].append(Answer(row.query_index, values["choice"], feature_index))
            if position + 1 < self.config.queries_per_block:
                return [self._new_query(participant, block, position + 1, by_block[block])]
            if block == participant.blocks[0]:
                second = participant.blocks[1]
                return [self._new_query(participant, second, 0, by_block[second])]
            return self._validation_items(participant, by_block)

        return self._commit_answer(
            token, find, values_of, follow_up, f"query {position} of the {block} block"
        )

    def answer_validation(
        self,
        token: str,
        position: int,
        choice: str,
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
            rich, comparison = (left, right) if item.rich_on_left else (right, left)
            chosen = "rich" if (choice == "left") == item.rich_on_left else "comparison"
            values = {"chosen": chosen}
            for k in range(len(VALIDATION_ITEMS)):
                values[f"rich_q{k + 1}"] = rich[k]
                values[f"comparison_q{k + 1}"] = comparison[k]
            return values

        def follow_up(session, participant, item, values) -> list:
            state = self._state(session, participant)  # items are answered in order
            if state["phase"] != "validation" or state["position"] != position:
                raise WrongItemError(f"your current item is {_describe(state)}.")
            return []

        return self._commit_answer(token, find, values_of, follow_up, f"validation item {position}")

    def answer_post(self, token: str, ratings: Sequence[int], comment: str = "") -> dict:
        """Stores the post-study questionnaire (Table 2) and completes the participation."""
        values = _ratings("ratings", ratings, len(POST_ITEMS))
        if not isinstance(comment, str):
            raise InvalidAnswerError("comment must be text.")
        if len(comment) > MAX_COMMENT:
            raise InvalidAnswerError(f"comment must be at most {MAX_COMMENT} characters.")
        fields = {f"q{k + 1}": v for k, v in enumerate(values)} | {"comment": comment}
        with self._sessions() as session:
            participant = self._participant(session, token)
            state = self._state(session, participant)
            if state["phase"] == "done":
                stored = session.get(PostAnswer, participant.id)
                if {k: getattr(stored, k) for k in fields} != fields:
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
                session.add(PostAnswer(participant_id=participant_id, answered_at=now, **fields))
                session.execute(
                    update(Participant)
                    .where(Participant.id == participant_id)
                    .values(completed_at=now, updated_at=now)
                )
        except IntegrityError:
            return self.answer_post(token, ratings, comment)  # raced: now "done"; re-check
        return self.state(token)

    # ------------------------------------------------------------------ researcher side
    def participants(self) -> pd.DataFrame:
        """One row per participant: code, order, progress and timestamps."""
        return participants_table(self._sessions)

    def delete_participant(self, code: str) -> None:
        """Deletes a participant and every answer of theirs."""
        delete_participant(self._sessions, code)

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every answer as tidy tables (:func:`export_tables`)."""
        return export_tables(self._sessions)


@dataclass(frozen=True)
class Answer:
    """A training answer as :meth:`Study.learner` needs it (choice 0 = A, feature or None)."""

    query_index: int
    choice: int
    feature: int | None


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


class _Concurrent(Exception):
    """Another request answered the same item between our read and our write."""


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


def _describe(state: dict) -> str:
    if state["phase"] == "training":
        return f"query {state['position']} of the {state['block']} block"
    if state["phase"] == "validation":
        return f"validation item {state['position']}"
    return {"post": "the post-study questionnaire", "done": "nothing: the study is complete"}[
        state["phase"]
    ]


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


def stored_domain_config(sessions: sessionmaker[Session]):
    """The :class:`~richpref.driving.pool.DomainConfig` a study database was created with.

    Raises:
        StudyMismatchError: when the database holds no study yet.
    """
    with sessions() as session:
        stored = session.get(Setting, "domain_config")
    if stored is None:
        raise StudyMismatchError("this database holds no study yet: serve it once first.")
    return artifact.config_from_dict(json.loads(stored.value))


# The researcher's functions need only the database, not the domain: `richpref study admin`
# and `study analyze` use them without loading a driving artifact.


def set_admin_password(sessions: sessionmaker[Session], password: str) -> None:
    """Stores the hash of the admin password (replacing any earlier one)."""
    hashed = hash_password(password)
    with sessions.begin() as session:
        session.merge(Setting(key="admin_password", value=hashed))


def delete_participant(sessions: sessionmaker[Session], code: str) -> None:
    """Deletes the participant with ``code`` and all their answers.

    Raises:
        UnknownParticipantError: when no participant has that code.
    """
    with sessions.begin() as session:
        participant = session.scalar(select(Participant).where(Participant.code == code))
        if participant is None:
            raise UnknownParticipantError(f"no participant has the code {code!r}.")
        session.delete(participant)


def participants_table(sessions: sessionmaker[Session]) -> pd.DataFrame:
    """One row per participant: code, order, answers so far, timestamps."""
    tables = export_tables(sessions)
    people = tables["participants"]
    if people.empty:
        return people.assign(training_answered=[], validation_answered=[])
    counts = {
        name: tables[table].dropna(subset=["answered_at"]).groupby("participant").size()
        for name, table in (
            ("training_answered", "training"),
            ("validation_answered", "validation"),
        )
    }
    for name, count in counts.items():
        people[name] = people["participant"].map(count).fillna(0).astype(int)
    return people


def export_tables(sessions: sessionmaker[Session]) -> dict[str, pd.DataFrame]:
    """Every answer, as tidy tables keyed by participant code (no token hashes).

    Returns:
        ``participants``, ``training`` (one row per shown query: block, position, pool
        query, which side A was on, the choice as both ``A``/``B`` and the side clicked, the
        feature's name or ``unknown``), ``validation`` (one row per situation: the
        hypotheses, the chosen method, the ratings) and ``post`` (Table 2 and the comment).
    """
    with sessions() as session:
        people = session.scalars(select(Participant).order_by(Participant.id)).all()
        codes = {p.id: p.code for p in people}
        participants = pd.DataFrame(
            [
                {
                    "participant": p.code,
                    "number": p.id,
                    "external_id": p.external_id,
                    "external_study": p.external_study,
                    "external_session": p.external_session,
                    "block_order": p.block_order,
                    "simulated": p.simulated,
                    "created_at": p.created_at,
                    "updated_at": p.updated_at,
                    "completed_at": p.completed_at,
                }
                for p in people
            ],
            columns=[
                "participant",
                "number",
                "external_id",
                "external_study",
                "external_session",
                "block_order",
                "simulated",
                "created_at",
                "updated_at",
                "completed_at",
            ],
        )
        training = pd.DataFrame(
            [
                {
                    "participant": codes[q.participant_id],
                    "block": q.block,
                    "position": q.position,
                    "query_index": q.query_index,
                    "a_on_left": q.a_on_left,
                    "choice": None if q.choice is None else "AB"[q.choice],
                    "side": None if q.choice is None else SIDES[int(q.a_on_left == bool(q.choice))],
                    "feature": _feature_name(q.feature),
                    "shown_at": q.shown_at,
                    "answered_at": q.answered_at,
                }
                for q in session.scalars(
                    select(TrainingQuery).order_by(TrainingQuery.participant_id, TrainingQuery.id)
                )
            ],
            columns=[
                "participant",
                "block",
                "position",
                "query_index",
                "a_on_left",
                "choice",
                "side",
                "feature",
                "shown_at",
                "answered_at",
            ],
        )
        rating_columns = [f"{m}_q{k}" for m in METHODS for k in range(1, len(VALIDATION_ITEMS) + 1)]
        validation_columns = [
            "participant",
            "position",
            "situation",
            "rich_hypothesis",
            "comparison_hypothesis",
            "rich_on_left",
            "chosen",
            *rating_columns,
            "shown_at",
            "answered_at",
        ]
        validation = pd.DataFrame(
            [
                {"participant": codes[v.participant_id]}
                | {c: getattr(v, c) for c in validation_columns[1:]}
                for v in session.scalars(
                    select(ValidationItem).order_by(
                        ValidationItem.participant_id, ValidationItem.position
                    )
                )
            ],
            columns=validation_columns,
        )
        post_columns = [f"q{k}" for k in range(1, len(POST_ITEMS) + 1)]
        post = pd.DataFrame(
            [
                {"participant": codes[a.participant_id]}
                | {c: getattr(a, c) for c in [*post_columns, "comment", "answered_at"]}
                for a in session.scalars(select(PostAnswer).order_by(PostAnswer.participant_id))
            ],
            columns=["participant", *post_columns, "comment", "answered_at"],
        )
    for table in (validation, post):
        for column in table.columns:
            if column.endswith(tuple(f"q{k}" for k in range(1, 6))):
                table[column] = table[column].astype("Int64")
    return {
        "participants": participants,
        "training": training,
        "validation": validation,
        "post": post,
    }


def _feature_name(index: int | None) -> str | None:
    if index is None:
        return None
    return UNKNOWN if index == NO_FEATURE else FEATURE_NAMES[index]
