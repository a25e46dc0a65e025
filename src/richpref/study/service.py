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
* :mod:`~richpref.study._selection`: each block's learner (the shared selection tables, the
  next query, the MAP hypothesis, synthesis);
* :mod:`~richpref.study._credentials`: token and password hashing, the admin password, the
  secrets shared by server processes;
* :mod:`~richpref.study._exports`: the answers as tidy tables, the participants' overview,
  deletion;
* :mod:`~richpref.study._learners`: the participants' learners kept between requests, a
  bounded cache the database can always rebuild;
* :mod:`~richpref.study._errors`: the requests the study refuses (the web app maps them to
  HTTP statuses);
* :mod:`~richpref.study.blocks`: the kinds of training block, declared once as data;
* :mod:`~richpref.study.answers`: phases, sides and a training answer, as plain values.

Control goes one way: a request enters the :class:`Study`, which passes it to the
:class:`Participants` state machine, which asks the :class:`BlockLearners` which query to
show and the content what it looks like; none of them calls back into the study.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence

import pandas as pd
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.domains.domain import Domain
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
    DEFAULT_DISTANCE_QUANTILE,
    MAX_WIDTH,
    MOVING,
    SPRITE_VERSION,
    TRAIL_FRAMES,
    FrameContent,
    default_min_distance,
    downscaled,
    feature_label,
    png_data_url,
    sprite_sheet,
    with_trail,
)
from richpref.study._driving import DrivingContent
from richpref.study._errors import (
    InvalidAnswerError,
    StudyError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
)
from richpref.study._exports import (
    TIME_COLUMNS,
    TIME_DTYPE,
    check_status,
    csv_text,
    delete_participant,
    export_codebook,
    export_tables,
    participants_table,
    set_status,
)
from richpref.study._learners import DEFAULT_CACHED_LEARNERS, CacheCounts, LearnerCache, Step
from richpref.study._participants import (
    EXTERNAL_ID,
    Participants,
    QueryChooser,
    Registration,
    StudyContent,
    check_external_id,
)
from richpref.study._selection import BlockLearners
from richpref.study._synthesis import (
    SYNTHESIS_STREAM,
    SynthesisBelief,
    stored_delta_phi,
    synthesis_seed,
    synthesised_text,
)
from richpref.study.answers import SIDES, UNKNOWN, Answer, Apartness, Phase, Side
from richpref.study.blocks import BLOCK_KINDS, BLOCKS, Block, BlockKind, block_kind
from richpref.study.codebook import Column
from richpref.study.config import (
    LIKERT_POINTS,
    VALIDATION_ITEMS,
    Completion,
    StudyConfig,
)
from richpref.study.models import Setting, StoredProtocol
from richpref.study.protocol import DEMONSTRATION, Protocol

__all__ = [
    "BLOCKS",
    "BLOCK_KINDS",
    "CACHED_TRAJECTORIES",
    "CONTENTS",
    "DEFAULT_CACHED_LEARNERS",
    "DEFAULT_DISTANCE_QUANTILE",
    "EXTERNAL_ID",
    "MAX_WIDTH",
    "MOVING",
    "SIDES",
    "SPRITE_VERSION",
    "SYNTHESIS_STREAM",
    "TIME_COLUMNS",
    "TIME_DTYPE",
    "TRAIL_FRAMES",
    "UNKNOWN",
    "Answer",
    "Apartness",
    "Block",
    "BlockKind",
    "BlockLearners",
    "CacheCounts",
    "DomainContent",
    "DrivingContent",
    "FrameContent",
    "InvalidAnswerError",
    "LearnerCache",
    "Participants",
    "Phase",
    "QueryChooser",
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
    "block_kind",
    "check_admin_password",
    "check_external_id",
    "check_status",
    "content_of",
    "csv_text",
    "default_min_distance",
    "delete_participant",
    "downscaled",
    "export_codebook",
    "export_tables",
    "feature_label",
    "has_admin_password",
    "hash_password",
    "hash_token",
    "make_admin_password",
    "participants_table",
    "png_data_url",
    "set_admin_password",
    "set_status",
    "shared_secret",
    "sprite_sheet",
    "stored_delta_phi",
    "stored_domain",
    "synthesis_seed",
    "synthesised_text",
    "verify_password",
    "with_trail",
]


class Study:
    """The study: a built domain, a config, each block's learners and a database.

    The participant API (:meth:`register`, :meth:`state`, the ``answer_*`` methods) is the
    :class:`Participants` state machine's; it asks the study's :attr:`learners` which query to
    show next and its :attr:`content` what it looks like.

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
        protocol: what participants read and consent to, and what withdrawing does
            (:mod:`~richpref.study.protocol`); the built-in demonstration protocol if None.
            Stored under its digest; each participant's consent names it.

    Raises:
        StudyMismatchError: when the database holds another study, or a protocol of the same
            version with another text (an amendment needs a new version).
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
        protocol: Protocol | None = None,
    ) -> None:
        self.domain = domain
        self.protocol = protocol or DEMONSTRATION
        """What participants read and consent to (:class:`~richpref.study.protocol.Protocol`)."""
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
        _check_settings(sessions, self.config, settings)
        _claim_protocol(sessions, self.protocol)
        self.learners = BlockLearners(
            domain, self.config, self.content, self.queries, report, cached_learners
        )
        """Each block's learner: the shared selection tables, the learners kept between
        requests (:attr:`BlockLearners.cache`), the synthesis
        (:mod:`~richpref.study._selection`)."""
        self._participants = Participants(
            sessions, self.config, self.completion, self.content, self.learners, self.protocol
        )

    # ------------------------------------------------------------------- participants
    def create_participant(self, *, simulated: bool = False) -> tuple[str, str]:
        """Registers a new participant (after consent): ``(token, code)``; see :meth:`register`."""
        registration = self.register(simulated=simulated)
        return registration.token, registration.code

    def register(
        self,
        *,
        simulated: bool = False,
        status: str = "real",
        external_id: str | None = None,
        external_study: str | None = None,
        external_session: str | None = None,
    ) -> Registration:
        """Registers a participant, shows them their first query (:meth:`Participants.register`)."""
        return self._participants.register(
            simulated=simulated,
            status=status,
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

    def withdraw(self, token: str) -> dict:
        """Withdraws a participant as the protocol says (:meth:`Participants.withdraw`)."""
        return self._participants.withdraw(token)

    # --------------------------------------------------------------- what is shown
    def meta(self) -> dict:
        """What the front end needs once: the features in plain words, the items, the road.

        The road's geometry (``world``) is the driving content's; rendered frames need none.
        """
        return {
            "features": self.content.features(),
            "validation_items": list(VALIDATION_ITEMS),
            "post_items": list(self.protocol.questionnaire),
            "likert_points": LIKERT_POINTS,
            "queries_per_block": self.config.queries_per_block,
            "blocks": [block_kind(block).to_json() for block in self.config.blocks],
            "validation_total": self.config.validation_items,
            "protocol": self.protocol.to_dict(),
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

    def set_status(self, code: str, status: str) -> None:
        """Marks a participant ``real``, ``pilot`` or ``test`` (:func:`set_status`)."""
        set_status(self.sessions, code, status)

    def tables(self) -> dict[str, pd.DataFrame]:
        """Every answer as tidy tables (:func:`export_tables`)."""
        return export_tables(self.sessions)

    def codebook(self) -> list[Column]:
        """What each exported column means (:func:`~richpref.study.codebook.codebook`)."""
        return export_codebook(self.sessions)


def _check_settings(
    sessions: sessionmaker[Session], config: StudyConfig, domain_settings: dict[str, str]
) -> None:
    """Stores the study's config and domain on first use; refuses another study's database."""
    wanted = {"study_config": config.to_json(), **domain_settings}
    try:
        _claim_settings(sessions, wanted)
    except IntegrityError:  # another server process stored them at the same moment
        _claim_settings(sessions, wanted)


def _claim_protocol(sessions: sessionmaker[Session], protocol: Protocol) -> None:
    """Stores ``protocol`` unless it is there; refuses another text under its version."""
    try:
        _store_protocol(sessions, protocol)
    except IntegrityError:  # another server process stored it at the same moment
        _store_protocol(sessions, protocol)


def _store_protocol(sessions: sessionmaker[Session], protocol: Protocol) -> None:
    digest = protocol.digest()
    with sessions.begin() as session:
        if session.get(StoredProtocol, digest) is not None:
            return
        same = session.scalar(
            select(StoredProtocol).where(StoredProtocol.version == protocol.version)
        )
        if same is not None:
            raise StudyMismatchError(
                f"this study served protocol version {protocol.version!r} with another text "
                "(its digest differs): an amendment needs a new version, or serve the text "
                "the participants of that version consented to."
            )
        session.add(
            StoredProtocol(digest=digest, version=protocol.version, text=protocol.to_json())
        )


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
