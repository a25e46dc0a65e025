"""The study's database schema (SQLAlchemy 2 declarative; migrations in ``migrations/``).

Nothing personal is stored: a participant is a random code, hashes of their access tokens,
their block order and seed, timestamps, their answers and, for online studies, the
pseudonymous ids a recruitment platform passed (such as Prolific's ``PROLIFIC_PID``).
Choices are stored in the pool's terms (0 = trajectory A, 1 = B) together with which side A
was shown on, so the answer a person clicked can always be recovered.
"""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from richpref.study.blocks import Block


def utcnow() -> datetime:
    """The current time, timezone-aware (UTC)."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """Base of every table."""


class Setting(Base):
    """Study-wide settings: the study config, the domain's hash, the admin password hash."""

    __tablename__ = "settings"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class StoredProtocol(Base):
    """A protocol the study served (:class:`~richpref.study.protocol.Protocol`), by digest.

    Each version a study has served stays, so that every participant's consent
    (``participants.consent_digest``) names the text they agreed to.
    """

    __tablename__ = "protocols"

    digest: Mapped[str] = mapped_column(String(64), primary_key=True)
    version: Mapped[str] = mapped_column(String(128), unique=True)
    text: Mapped[str] = mapped_column(Text)
    stored_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Participant(Base):
    """One participant.

    ``external_id`` is a recruitment platform's pseudonymous participant id (unique: the same
    id returning resumes); ``external_study`` and ``external_session`` are the platform's
    study and session ids, stored as given. ``status`` is ``real``, ``pilot`` or ``test``
    (:data:`~richpref.study.config.STATUSES`); ``simulated`` marks a participant the program
    answered for (``--simulate``). ``consent_digest`` is the protocol they consented to
    (:class:`StoredProtocol`; empty for participants of a study before protocols were
    stored), ``withdrawn_at`` when they withdrew, under a protocol that flags withdrawals.
    """

    __tablename__ = "participants"
    __table_args__ = (UniqueConstraint("external_id", name="uq_participants_external_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    code: Mapped[str] = mapped_column(String(16), unique=True)
    external_id: Mapped[str | None] = mapped_column(String(128))
    external_study: Mapped[str | None] = mapped_column(String(128))
    external_session: Mapped[str | None] = mapped_column(String(128))
    block_order: Mapped[str] = mapped_column(String(32))
    seed: Mapped[int] = mapped_column(BigInteger)
    simulated: Mapped[bool] = mapped_column(Boolean, default=False)
    status: Mapped[str] = mapped_column(String(8), default="real", server_default="real")
    consent_digest: Mapped[str | None] = mapped_column(String(64))
    withdrawn_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    completed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))

    tokens: Mapped[list[ParticipantToken]] = relationship(
        back_populates="participant", cascade="all, delete-orphan", passive_deletes=True
    )
    queries: Mapped[list[TrainingQuery]] = relationship(
        back_populates="participant", cascade="all, delete-orphan", passive_deletes=True
    )
    validations: Mapped[list[ValidationItem]] = relationship(
        back_populates="participant", cascade="all, delete-orphan", passive_deletes=True
    )
    post: Mapped[PostAnswer | None] = relationship(
        back_populates="participant", cascade="all, delete-orphan", passive_deletes=True
    )

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The training blocks in this participant's order."""
        return tuple(self.block_order.split(","))


class ParticipantToken(Base):
    """An access token of a participant, as its SHA-256.

    A participant who resumes from another browser gets another token; each keeps working.
    """

    __tablename__ = "participant_tokens"

    token_hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    participant: Mapped[Participant] = relationship(back_populates="tokens")


class TrainingQuery(Base):
    """A query shown in a training block, and its answer once given.

    ``synthesised`` is NULL for a pool query, ``query_index`` (a pool index) says which one.
    A query synthesised through the simulator (a study with ``StudyConfig.synthesis``) is
    stored whole in ``synthesised``, as the JSON of
    :meth:`~richpref.driving.synthesis.SynthesizedQuery.to_json` (its ``delta_phi``, the
    controls and start state of both drives, the training environment whose other car it
    shows); ``query_index`` then holds its warm start ``pool_query``, a valid pool index that
    the query is not. A synthesis that the best pool query won is stored as that pool query.
    ``separation``, ``travel`` and ``apart`` are how different its two trajectories looked
    (:meth:`~richpref.study._content.DomainContent.apartness`), measured when it was shown.
    """

    __tablename__ = "training_queries"
    __table_args__ = (UniqueConstraint("participant_id", "block", "position"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    block: Mapped[str] = mapped_column(String(16))  # a Block
    position: Mapped[int] = mapped_column(Integer)
    query_index: Mapped[int] = mapped_column(Integer)
    a_on_left: Mapped[bool] = mapped_column(Boolean)
    shown_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    answered_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    choice: Mapped[int | None] = mapped_column(Integer)
    feature: Mapped[int | None] = mapped_column(Integer)
    synthesised: Mapped[str | None] = mapped_column(Text)
    separation: Mapped[float | None] = mapped_column(Float)
    travel: Mapped[float | None] = mapped_column(Float)
    apart: Mapped[bool | None] = mapped_column(Boolean)

    participant: Mapped[Participant] = relationship(back_populates="queries")


class ValidationItem(Base):
    """A validation situation: the trajectories optimal for two blocks' MAP rewards.

    Which block's trajectory is on which side, and each block's MAP hypothesis, are its
    :class:`ValidationShown` rows; ``chosen`` is the preferred trajectory's block, and the
    Table 1 ratings of each trajectory are its :class:`ValidationRating` rows, written in the
    same transaction as ``answered_at``.
    """

    __tablename__ = "validation_items"
    __table_args__ = (UniqueConstraint("participant_id", "position"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    position: Mapped[int] = mapped_column(Integer)
    situation: Mapped[int] = mapped_column(Integer)
    shown_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    answered_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    chosen: Mapped[str | None] = mapped_column(String(16))  # a Block
    separation: Mapped[float | None] = mapped_column(Float)
    travel: Mapped[float | None] = mapped_column(Float)
    apart: Mapped[bool | None] = mapped_column(Boolean)

    participant: Mapped[Participant] = relationship(back_populates="validations")
    shown: Mapped[list[ValidationShown]] = relationship(
        back_populates="item",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by=lambda: ValidationShown.side,
        lazy="selectin",
    )
    rating_rows: Mapped[list[ValidationRating]] = relationship(
        back_populates="item",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by=lambda: (ValidationRating.block, ValidationRating.question),
        lazy="selectin",
    )

    @property
    def sides(self) -> dict[str, ValidationShown]:
        """The trajectory shown on each side: ``{"left": ..., "right": ...}``."""
        return {row.side: row for row in self.shown}

    @property
    def ratings(self) -> dict[Block, list[int]]:
        """Each shown block's Table 1 ratings, in Table 1's order (empty until answered)."""
        ratings: dict[Block, list[int]] = {}
        for row in sorted(self.rating_rows, key=lambda r: (r.block, r.question)):
            ratings.setdefault(row.block, []).append(row.rating)
        return ratings


class ValidationShown(Base):
    """A trajectory a validation item shows: one block's MAP hypothesis's, on one side."""

    __tablename__ = "validation_shown"
    __table_args__ = (
        UniqueConstraint("item_id", "side", name="uq_validation_shown_side"),
        UniqueConstraint("item_id", "block", name="uq_validation_shown_block"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    item_id: Mapped[int] = mapped_column(
        ForeignKey("validation_items.id", ondelete="CASCADE"), index=True
    )
    side: Mapped[str] = mapped_column(String(8))  # a Side
    block: Mapped[str] = mapped_column(String(16))  # a Block
    hypothesis: Mapped[int] = mapped_column(Integer)

    item: Mapped[ValidationItem] = relationship(back_populates="shown")


class ValidationRating(Base):
    """One Table 1 rating (1-7) of one block's trajectory in a validation item."""

    __tablename__ = "validation_ratings"

    item_id: Mapped[int] = mapped_column(
        ForeignKey("validation_items.id", ondelete="CASCADE"), primary_key=True
    )
    block: Mapped[str] = mapped_column(String(16), primary_key=True)  # a Block
    question: Mapped[int] = mapped_column(Integer, primary_key=True)  # 1-based, Table 1's order
    rating: Mapped[int] = mapped_column(Integer)

    item: Mapped[ValidationItem] = relationship(back_populates="rating_rows")


class PostAnswer(Base):
    """The post-study questionnaire: the comment and when; the ratings are :class:`PostRating`."""

    __tablename__ = "post_answers"

    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), primary_key=True
    )
    comment: Mapped[str] = mapped_column(Text, default="")
    answered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    participant: Mapped[Participant] = relationship(back_populates="post")
    rating_rows: Mapped[list[PostRating]] = relationship(
        back_populates="answer",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="PostRating.question",
    )

    @property
    def ratings(self) -> list[int]:
        """The ratings in the questionnaire's order."""
        return [row.rating for row in self.rating_rows]


class PostRating(Base):
    """One post-study rating (1-7): of item ``question`` of the participant's protocol."""

    __tablename__ = "post_ratings"

    participant_id: Mapped[int] = mapped_column(
        ForeignKey("post_answers.participant_id", ondelete="CASCADE"), primary_key=True
    )
    question: Mapped[int] = mapped_column(Integer, primary_key=True)  # 1-based
    rating: Mapped[int] = mapped_column(Integer)

    answer: Mapped[PostAnswer] = relationship(back_populates="rating_rows")
