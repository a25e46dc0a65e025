"""The study's training blocks as data: each kind of block declared once.

A training block asks a participant one kind of query, trains one learner on the answers,
and that learner's MAP reward is what the validation phase shows and has rated. A
:class:`BlockKind` declares everything the rest of the study reads about a block:

* its ``name`` (stored in the database, sent in the JSON API and used as the prefix of its
  columns in the exports and the analysis: ``{name}_hypothesis``, ``{name}_q1``, ...);
* what the participant is told: the block's ``title`` and the ``questions`` it asks;
* its answer ``fields``: ``choice`` (which trajectory is preferred) and, for a rich query,
  ``feature`` (which feature mattered most, or "I don't know");
* the learner's default model of the participant (``model``) and how a simulated
  participant answers it (``user``).

:data:`BLOCK_KINDS` lists the kinds the study knows. A study runs the blocks its
``StudyConfig.blocks`` names (the paper's two by default). The participant state machine,
the exports, the analysis and the browser all read the kind; none names a block. Adding a
kind of block is one declaration here plus, when it has an answer field that is new, its
column (a migration) and its input in the browser.

A kind's position in :data:`BLOCK_KINDS` seeds each participant's sides of its queries, so
kinds are only ever appended.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from richpref import paper
from richpref.learning import ObservationModel

Block = str
"""A training block's name, one of :data:`BLOCKS`."""

AnswerField = Literal["choice", "feature"]
"""What a training answer holds: the preferred side, and the most responsible feature."""

ANSWER_FIELDS: tuple[AnswerField, ...] = get_args(AnswerField)

FIELDS_OF_QUERY = {"comparison": ("choice",), "rich": ("choice", "feature")}
"""The answer fields of each query type of :class:`~richpref.learning.ObservationModel`."""


@dataclass(frozen=True)
class BlockKind:
    """One kind of training block (module docstring).

    Attributes:
        name: the block's name: lower-case letters and ``_``.
        title: what the block is called on its queries' pages ("Rich questions").
        questions: the question asked for each answer field, in ``fields``' order;
            ``{noun}`` stands for the domain's word for a trajectory ("drive").
        model: the learner's default model of the participant in this block (the paper's
            pilot estimates); its query type fixes the answer fields.
        user: how simulated participants answer in this block.
    """

    name: str
    title: str
    questions: tuple[str, ...]
    model: ObservationModel
    user: ObservationModel

    def __post_init__(self) -> None:
        if not (self.name.replace("_", "").isalpha() and self.name.islower()):
            raise ValueError(f"a block's name is lower-case letters and '_', got {self.name!r}.")
        if len(self.questions) != len(self.fields):
            raise ValueError(
                f"block {self.name!r} asks {len(self.fields)} questions ({self.fields}), "
                f"but declares {len(self.questions)}."
            )
        if self.user.query != self.model.query:
            raise ValueError(f"block {self.name!r}: its user answers another kind of query.")

    @property
    def fields(self) -> tuple[AnswerField, ...]:
        """The answer fields: ``("choice",)``, or ``("choice", "feature")`` for a rich query."""
        return FIELDS_OF_QUERY[self.model.query]

    @property
    def asks_feature(self) -> bool:
        """Whether an answer names a feature (or "I don't know")."""
        return "feature" in self.fields

    def to_json(self) -> dict:
        """What the browser needs to ask it: ``name``, ``title`` and ``questions`` by field."""
        return {
            "name": self.name,
            "title": self.title,
            "fields": list(self.fields),
            "questions": dict(zip(self.fields, self.questions, strict=True)),
        }


COMPARISON = BlockKind(
    name="comparison",
    title="Comparison questions",
    questions=("Which {noun} do you prefer?",),
    model=ObservationModel("comparison", beta_c=paper.PILOT_BETA_C_COMPARISON),
    user=ObservationModel("comparison", beta_c=paper.PILOT_BETA_C_COMPARISON),
)
"""The paper's comparison-only block (pilot: beta_c = 1.6)."""

RICH = BlockKind(
    name="rich",
    title="Rich questions",
    questions=("Which {noun} do you prefer?", "Which aspect mattered most for your choice?"),
    model=ObservationModel("rich", beta_c=paper.PILOT_BETA_C_RICH, beta_f=paper.NOISY_BETA_F),
    user=ObservationModel(
        "rich",
        beta_c=paper.PILOT_BETA_C_RICH,
        beta_f=paper.NOISY_BETA_F,
        epsilon=paper.PILOT_EPSILON,
    ),
)
"""The paper's rich block: a comparison and a feature (pilot: beta_c = 5.65, beta_f = 2.5;
its simulated users skip with the skip experiment's threshold, eq. 8). An "I don't know"
updates with the comparison only."""

BLOCK_KINDS: dict[str, BlockKind] = {kind.name: kind for kind in (COMPARISON, RICH)}
"""Every kind of block, by name, in the order they were declared (append only)."""

BLOCKS: tuple[Block, ...] = tuple(BLOCK_KINDS)
"""The names of every kind of block; the paper's two are a study's default blocks."""


def block_kind(name: str) -> BlockKind:
    """The kind of block called ``name``.

    Raises:
        ValueError: for a name that is not one of :data:`BLOCKS`.
    """
    if name not in BLOCK_KINDS:
        raise ValueError(f"block must be one of {BLOCKS}, got {name!r}.")
    return BLOCK_KINDS[name]


def block_seed(name: str) -> int:
    """The key of block ``name`` in a participant's random streams: its declaration order."""
    return BLOCKS.index(block_kind(name).name)
