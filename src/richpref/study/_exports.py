"""Exports: every answer as tidy tables, the researcher's overview, and deletion.

These need only the database, not the driving domain: `richpref study export` and `study
analyze` use them without loading a driving artifact. Tables are keyed by the participant's
pseudonymous code; token hashes and seeds never leave the database.
"""

from __future__ import annotations

import json
import re

import pandas as pd
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload, sessionmaker

from richpref.driving.world import FEATURE_NAMES
from richpref.learning import NO_FEATURE
from richpref.study._errors import InvalidAnswerError, UnknownParticipantError
from richpref.study.answers import SIDES, UNKNOWN
from richpref.study.codebook import Column, codebook
from richpref.study.config import DEFAULT_BLOCKS, STATUSES, VALIDATION_ITEMS
from richpref.study.models import (
    Participant,
    PostAnswer,
    Setting,
    StoredProtocol,
    TrainingQuery,
    ValidationItem,
)
from richpref.study.protocol import served_questionnaires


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


def check_status(status: object) -> None:
    """Raises :class:`InvalidAnswerError` unless ``status`` is one of ``STATUSES``."""
    if status not in STATUSES:
        raise InvalidAnswerError(f"status must be one of {', '.join(STATUSES)}, got {status!r}.")


def set_status(sessions: sessionmaker[Session], code: str, status: str) -> None:
    """Marks the participant with ``code`` as ``real``, ``pilot`` or ``test``.

    Raises:
        UnknownParticipantError: when no participant has that code.
        InvalidAnswerError: for a status that is not one of ``STATUSES``.
    """
    check_status(status)
    with sessions.begin() as session:
        participant = session.scalar(select(Participant).where(Participant.code == code))
        if participant is None:
            raise UnknownParticipantError(f"no participant has the code {code!r}.")
        participant.status = status


def participants_table(sessions: sessionmaker[Session]) -> pd.DataFrame:
    """One row per participant: code, order, answers so far, timestamps.

    ``last_answered_at`` is the time of their latest answer (training, validation or the
    questionnaire), empty before their first: ``updated_at`` moves at registration too.
    """
    tables = export_tables(sessions)
    people = tables["participants"]
    if people.empty:
        return people.assign(training_answered=[], validation_answered=[], last_answered_at=[])
    answered = pd.concat(
        [tables[t][["participant", "answered_at"]] for t in ("training", "validation", "post")]
    ).dropna(subset=["answered_at"])
    latest = answered.groupby("participant")["answered_at"].max().rename("last_answered_at")
    people = people.merge(latest, left_on="participant", right_index=True, how="left")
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
        query, ``synthesised``, which side A was on, the choice as both ``A``/``B`` and the
        side clicked, the feature's name or ``unknown``), ``validation`` (one row per
        situation: the block shown on each side, each block's MAP hypothesis, the chosen
        block, each block's Table 1 ratings ``{block}_q{k}``; a block the item does not show
        has empty cells), ``post`` (the ratings ``q1`` ... ``qN`` of the items of each
        participant's protocol, ``questionnaire_items`` of them, and the comment; N is the
        longest questionnaire the study served, at least Table 2's five) and ``protocols`` (every
        protocol the study served: digest, version, its text as JSON; a participant's
        ``consent_digest`` names the one they agreed to).

        ``synthesised`` is empty (None) for a pool query; for a query synthesised through
        the simulator (a study with ``StudyConfig.synthesis``) it is the query's JSON as
        stored: ``SynthesizedQuery.from_json(json.loads(cell))`` gives its ``delta_phi`` (what
        the learner and the analysis use), both drives' controls and start state, and the
        training environment (``env``) whose other car was shown; ``query_index`` is then its
        warm start, not the query shown.
    """
    with sessions() as session:
        names = _stored_feature_names(session)
        people = session.scalars(select(Participant).order_by(Participant.id)).all()
        stored = session.scalars(select(StoredProtocol).order_by(StoredProtocol.stored_at)).all()
        versions = {p.digest: p.version for p in stored}
        protocols = pd.DataFrame(
            [
                {"digest": p.digest, "version": p.version, "text": p.text, "stored_at": p.stored_at}
                for p in stored
            ],
            columns=["digest", "version", "text", "stored_at"],
        )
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
                    "status": p.status,
                    "consent_version": versions.get(p.consent_digest),
                    "consent_digest": p.consent_digest,
                    "withdrawn_at": p.withdrawn_at,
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
                "status",
                "consent_version",
                "consent_digest",
                "withdrawn_at",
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
                    "synthesised": q.synthesised,
                    "a_on_left": q.a_on_left,
                    "choice": None if q.choice is None else "AB"[q.choice],
                    "side": None if q.choice is None else SIDES[int(q.a_on_left == bool(q.choice))],
                    "feature": _feature_name(q.feature, names),
                    "separation": q.separation,
                    "travel": q.travel,
                    "apart": q.apart,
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
                "synthesised",
                "a_on_left",
                "choice",
                "side",
                "feature",
                "separation",
                "travel",
                "apart",
                "shown_at",
                "answered_at",
            ],
        )
        blocks = _stored_blocks(session)
        questions = range(1, len(VALIDATION_ITEMS) + 1)
        validation_columns = [
            "participant",
            "position",
            "situation",
            "left_block",
            "right_block",
            *(f"{b}_hypothesis" for b in blocks),
            "chosen",
            *(f"{b}_q{k}" for b in blocks for k in questions),
            "separation",
            "travel",
            "apart",
            "shown_at",
            "answered_at",
        ]
        validation = pd.DataFrame(
            [
                _validation_row(codes[v.participant_id], v)
                for v in session.scalars(
                    select(ValidationItem).order_by(
                        ValidationItem.participant_id, ValidationItem.position
                    )
                )
            ],
            columns=validation_columns,
        )
        answers = session.scalars(
            select(PostAnswer)
            .options(selectinload(PostAnswer.rating_rows))
            .order_by(PostAnswer.participant_id)
        ).all()
        longest = max(
            [len(items) for items in served_questionnaires(p.text for p in stored)]
            + [len(a.ratings) for a in answers]
        )
        post_columns = [f"q{k}" for k in range(1, longest + 1)]
        post = pd.DataFrame(
            [
                {"participant": codes[a.participant_id]}
                | dict(zip(post_columns, a.ratings, strict=False))
                | {
                    "questionnaire_items": len(a.ratings),
                    "comment": a.comment,
                    "answered_at": a.answered_at,
                }
                for a in answers
            ],
            columns=["participant", *post_columns, "questionnaire_items", "comment", "answered_at"],
        )
    for table in (validation, post):
        for column in table.columns:
            if column.endswith("_hypothesis") or re.search(r"(^|_)q\d+$", column):
                table[column] = table[column].astype("Int64")
    for table in (participants, training, validation, post, protocols):
        for column in TIME_COLUMNS & set(table.columns):
            # UTC on every database: SQLite gives back naive times (stored as UTC), and
            # PostgreSQL aware ones
            table[column] = pd.to_datetime(table[column], utc=True).astype(TIME_DTYPE)
    return {
        "participants": participants,
        "training": training,
        "validation": validation,
        "post": post,
        "protocols": protocols,
    }


TIME_COLUMNS = {
    "created_at",
    "updated_at",
    "completed_at",
    "withdrawn_at",
    "shown_at",
    "answered_at",
    "stored_at",
}
"""The exports' timestamp columns: UTC, and ISO 8601 in CSV (:func:`csv_text`)."""
TIME_DTYPE = "datetime64[us, UTC]"
"""Their type: microseconds in UTC, whatever the database gave back."""


def csv_text(frame: pd.DataFrame) -> str:
    """A table as CSV, timestamps in ISO 8601 UTC and formulas defused.

    Timestamps read ``2026-12-20T07:49:48.123456Z``; text cells a spreadsheet would run as
    formulas get a leading ``'`` (:func:`~richpref.study.security.neutralise_formulas`).
    """
    from richpref.study.security import neutralise_formulas

    out = neutralise_formulas(frame)
    for column in TIME_COLUMNS & set(out.columns):
        out[column] = out[column].dt.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    return out.to_csv(index=False)


def export_codebook(sessions: sessionmaker[Session]) -> list[Column]:
    """The codebook of this database's export (:func:`~richpref.study.codebook.codebook`)."""
    with sessions() as session:
        stored = session.scalars(select(StoredProtocol).order_by(StoredProtocol.stored_at)).all()
        return codebook(
            _stored_blocks(session),
            _stored_feature_names(session),
            served_questionnaires(p.text for p in stored),
        )


def _validation_row(code: str, item: ValidationItem) -> dict:
    """One validation item as an export row.

    It holds ``{block}_hypothesis`` and ``{block}_q{k}`` for each block the item shows (the
    others' cells stay empty), the block on each side and the chosen block.
    """
    row = {
        "participant": code,
        "position": item.position,
        "situation": item.situation,
        "chosen": item.chosen,
        "separation": item.separation,
        "travel": item.travel,
        "apart": item.apart,
        "shown_at": item.shown_at,
        "answered_at": item.answered_at,
    }
    for side, shown in item.sides.items():
        row[f"{side}_block"] = shown.block
        row[f"{shown.block}_hypothesis"] = shown.hypothesis
    for block, ratings in item.ratings.items():
        row |= {f"{block}_q{k + 1}": rating for k, rating in enumerate(ratings)}
    return row


def _stored_blocks(session: Session) -> tuple[str, ...]:
    """The study's blocks, as its stored config names them (the paper's two before one is)."""
    stored = session.get(Setting, "study_config")
    if stored is None:
        return DEFAULT_BLOCKS
    return tuple(json.loads(stored.value).get("blocks", DEFAULT_BLOCKS))


def _stored_feature_names(session: Session) -> tuple[str, ...]:
    """The study's feature names, as its database records them (``feature_names``).

    A database written before every study recorded them has a domain other than driving's in
    ``domain_source``; a driving study's of then has the driving world's names.
    """
    for key in ("feature_names", "domain_source"):
        stored = session.get(Setting, key)
        if stored is not None:
            value = json.loads(stored.value)
            return tuple(value["feature_names"] if isinstance(value, dict) else value)
    return FEATURE_NAMES  # a driving study database written by richpref before 2026-12-20


def _feature_name(index: int | None, names: tuple[str, ...]) -> str | None:
    if index is None:
        return None
    return UNKNOWN if index == NO_FEATURE else names[index]
