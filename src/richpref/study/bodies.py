"""The study API's request bodies: what the schema admits is what the study accepts.

Every body refuses unknown fields and non-finite numbers. Integer fields take an integer or
a number with a zero fraction (JSON Schema's ``integer``), never a string or a bool; free
text refuses control characters (:data:`~richpref.study.config.FREE_TEXT`). The training
answer's body is the study's own (:func:`answer_body`: one model per block), so that a body
the schema admits names a block, a side and a feature the study has.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Annotated, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, create_model

from richpref.study.answers import UNKNOWN, Side
from richpref.study.blocks import Block, block_kind
from richpref.study.config import FREE_TEXT, MAX_COMMENT, MAX_POST_ITEMS, STATUSES


def _whole(value: object) -> object:
    """``1.0`` as ``1``: JSON Schema's ``integer`` admits a number with a zero fraction."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


# Integer fields take an integer, or a number with a zero fraction; never a string or bool.
# (The validator goes after the Field: before it, pydantic would write ge/le, not
# minimum/maximum, into the JSON schema.)
Rating = Annotated[int, Field(ge=1, le=7, strict=True), BeforeValidator(_whole)]
Position = Annotated[int, Field(ge=0, le=10**6, strict=True), BeforeValidator(_whole)]
BlockName = Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[a-z_]+$")]
"""A block's name (:mod:`~richpref.study.blocks`); the study checks it is one of its own."""


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


Status = Literal[STATUSES]  # type: ignore[valid-type]
"""A participant's status: ``real``, ``pilot`` or ``test`` (:data:`STATUSES`)."""

ExternalId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")]
"""A recruitment platform's id (e.g. Prolific's ``PROLIFIC_PID``, ``STUDY_ID``, ``SESSION_ID``)."""


class ConsentBody(_Body):
    """Consent to take part (must be ``true``), with a recruitment platform's ids if any.

    ``status`` marks the lab's own runs: ``pilot`` or ``test`` (the page's ``?status=``
    parameter), left out of the analysis by default.
    """

    consent: Literal[True]
    status: Status = "real"
    external_id: ExternalId | None = None
    external_study: ExternalId | None = None
    external_session: ExternalId | None = None


class ResumeBody(_Body):
    """A returning participant of an online study, by the platform's participant id."""

    external_id: ExternalId


class AnswerBody(_Body):
    """A training answer (the fields of every block; :func:`answer_body` refines it)."""

    block: BlockName
    position: Position
    choice: Side
    feature: str | None = None


def answer_body(blocks: Iterable[Block], feature_names: Iterable[str]) -> object:
    """The training answer's request body for a study's blocks, as its schema shows it.

    One model per block, told apart by ``block``: a block that asks the feature question
    (:attr:`~richpref.study.blocks.BlockKind.asks_feature`) requires ``feature``, one of the
    domain's feature names or :data:`~richpref.study.answers.UNKNOWN`; any other takes
    ``feature`` null or absent. So every body the schema admits names a block, a side and
    a feature that the study accepts (it may still be the wrong item: 409).

    Args:
        blocks: the study's blocks.
        feature_names: the domain's features, in the learner's order.

    Returns:
        A pydantic model, or a union of them discriminated by ``block``.
    """
    names = tuple(feature_names)
    models = []
    for block in dict.fromkeys(blocks):
        if block_kind(block).asks_feature:
            choices = Literal[(*names, UNKNOWN)]
            feature = (choices, Field(description="the feature that mattered most"))
        else:
            feature = (None, Field(None, description="null: this block asks no feature"))
        title = "".join(part.capitalize() for part in block.split("_"))
        models.append(
            create_model(
                f"{title}Answer",
                __base__=_Body,
                __doc__=f"A training answer in the {block} block.",
                block=(Literal[block], ...),
                position=(Position, ...),
                choice=(Side, ...),
                feature=feature,
            )
        )
    if len(models) == 1:
        return models[0]
    return Annotated[Union[tuple(models)], Field(discriminator="block")]  # noqa: UP007


class RatingsBody(_Body):
    """The Table 1 ratings of the two trajectories."""

    left: Annotated[list[Rating], Field(min_length=4, max_length=4)]
    right: Annotated[list[Rating], Field(min_length=4, max_length=4)]


class ValidationBody(_Body):
    """A validation answer."""

    position: Position
    choice: Side
    ratings: RatingsBody


class WithdrawBody(_Body):
    """Withdrawal from the study, confirmed (must be ``true``)."""

    confirm: Literal[True]


class PostBody(_Body):
    """The post-study questionnaire: a rating of each item of the participant's protocol."""

    ratings: Annotated[list[Rating], Field(min_length=1, max_length=MAX_POST_ITEMS)]
    comment: Annotated[str, Field(max_length=MAX_COMMENT, pattern=FREE_TEXT)] = ""
