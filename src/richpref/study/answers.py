"""The study's vocabulary as plain values: phases, sides and a training answer.

The blocks (:data:`BLOCKS`, :data:`Block`) are declared in :mod:`~richpref.study.blocks`.

Nothing here touches the database or the learner, so the analysis (and anything else that
reads exported tables) can import it cheaply. The literal values are the ones stored in the
database and sent in the JSON API.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from richpref.study.blocks import BLOCKS, Block

__all__ = [
    "BLOCKS",
    "PHASES",
    "SIDES",
    "UNKNOWN",
    "Answer",
    "Apartness",
    "Block",
    "Phase",
    "Side",
]

Phase = Literal["training", "validation", "post", "done", "withdrawn"]
"""Where a participant is: a training query, a validation item, the questionnaire, finished,
or withdrawn (under a protocol that keeps withdrawn answers flagged)."""

PHASES: tuple[Phase, ...] = get_args(Phase)[:4]
"""The phases in the order a participant goes through them (``withdrawn`` ends any)."""

Side = Literal["left", "right"]
"""The side of the screen a trajectory is shown on (what a participant clicks)."""

SIDES: tuple[Side, ...] = get_args(Side)

UNKNOWN = "unknown"
"""The feature answer "I don't know"."""


@dataclass(frozen=True)
class Answer:
    """A training answer as a learner replays it.

    Attributes:
        query_index: the pool query answered.
        choice: 0 when trajectory A was preferred, 1 for B.
        feature: the most responsible feature's index; None for no feature (a comparison),
            and None or :data:`~richpref.learning.NO_FEATURE` for "I don't know".
        synthesised: None for a pool query; for a synthesised one its JSON as stored
            (:class:`~richpref.study.models.TrainingQuery`), ``query_index`` then being its
            warm start.
    """

    query_index: int
    choice: int
    feature: int | None
    synthesised: str | None = None


@dataclass(frozen=True)
class Apartness:
    """How different two trajectories shown side by side look, and whether that is enough.

    Attributes:
        separation: the driving domain's largest gap between the two user cars at one time
            (world units), or another domain's ``source.distance``.
        travel: the smaller of the two user cars' displacements, start to end (world units)
            where the domain defines it, else None.
        apart: whether the pair passes the study's criterion (``min_separation`` and
            ``min_travel`` on driving, ``min_distance`` elsewhere).
    """

    separation: float
    travel: float | None
    apart: bool

    def columns(self) -> dict:
        """The row's ``separation``, ``travel`` and ``apart`` columns."""
        return {"separation": self.separation, "travel": self.travel, "apart": self.apart}
