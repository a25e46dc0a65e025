"""What a study is: block sizes, the learners' models of the participant, the questionnaires.

A :class:`StudyConfig` is stored in the database when the study is created; a server started
later on the same database with a different config refuses to start, so that one study's
participants are never answered by two different learners.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from richpref.driving.perceptibility import PerceptibilityCriterion
from richpref.driving.synthesis import SynthesisConfig
from richpref.driving.world import CAR_LENGTH
from richpref.learning import (
    ACQUISITIONS,
    AcquisitionName,
    BetaGrid,
    LearnerSpec,
    ObservationModel,
)
from richpref.study.blocks import COMPARISON, RICH, Block, block_kind

FEATURE_LABELS = {
    "lanes": ("Lanes", "staying near the middle of a lane rather than between lanes"),
    "fences": ("Road edges", "driving close to the edge of the road"),
    "road": ("Heading", "pointing along the road rather than across it"),
    "cars": ("Other car", "getting close to the other (grey) car"),
    "speed": ("Speed", "driving at the normal target speed"),
    "right_lane": ("Right lane", "being in the right-hand lane"),
    "reverse": ("Reversing", "moving backwards down the road"),
}
"""The paper's seven features in plain words: ``name -> (label, explanation)``."""

VALIDATION_ITEMS = (
    "Trajectory X matches what I want the car to do.",
    "Trajectory X is what I would expect the car to do.",
    "I would like to ride in the car using trajectory X.",
    "I think trajectory X is the right combination of safety and efficiency.",
)
"""Table 1 of the paper: rated for each trajectory of each test environment (1-7)."""

POST_ITEMS = (
    "I thought answering feature queries was useful.",
    "The method where the car uses feature queries was annoying.",
    "I thought answering feature queries gave more transparency into the working of the car.",
    "I thought answering feature queries improved my ability to compare between the two "
    "trajectories.",
    "I liked when I did not have to answer feature queries.",
)
"""Table 2 of the paper: the post-study questionnaire (1-7); a protocol without a
``[questionnaire]`` asks these."""

PAPER_OVERALL_ITEMS = (
    "The car that asked feature queries was more intelligent than the one that asked only "
    "which drive I preferred.",
    "The car that asked feature queries was more effective than the one that asked only "
    "which drive I preferred.",
    "The car that asked feature queries was more trustworthy than the one that asked only "
    "which drive I preferred.",
)
"""The paper's Fig. 6(c) items (1-7). The paper names what they measure (the robot with
feature queries "more intelligent, effective and trustworthy" than the one that only asked
preferences) but not their wording; this is ours. The protocol template asks them after
Table 2's items."""

MAX_POST_ITEMS = 20
"""The most post-study items a protocol may ask."""

DEFAULT_BLOCKS: tuple[Block, ...] = (COMPARISON.name, RICH.name)
"""The paper's blocks: comparison-only queries, and rich queries."""

STATUSES = ("real", "pilot", "test")
"""What a participant is: a real participant (the default), a pilot run of the lab's, or a
test (a load test, a demonstration). Only real ones are analysed unless asked."""

LIKERT_POINTS = 7
MAX_COMMENT = 4000
"""Longest free-text comment accepted, in characters."""
CONTROL_CHARACTERS = r"\x00-\x08\x0b\x0c\x0e-\x1f\x7f"
"""The characters free text may not hold, as a regex class body: the C0 controls but tab,
line feed and carriage return, and DEL. PostgreSQL cannot store U+0000 in text at all, a CSV
reader may stop at one, and a participant types none of them."""
FREE_TEXT = f"^[^{CONTROL_CHARACTERS}]*$"
"""The pattern free text matches (the request schema's, and the service's check)."""


@dataclass(frozen=True)
class StudyConfig:
    """One study's settings.

    Attributes:
        queries_per_block: answered queries in each training block (the paper: 20).
        validation_items: test situations in the validation phase (the paper: 10), at most
            the domain's number of test situations; one per test environment first.
        blocks: the training blocks, by name (:mod:`~richpref.study.blocks`), at least two,
            each once: the paper's comparison-only and rich blocks by default. Participants
            meet them in rotated order (counterbalanced).
        models: the learner's model of the participant in each block, by block name; a block
            left out gets its kind's (:attr:`~richpref.study.blocks.BlockKind.model`: the
            paper's pilot, beta_c = 1.6 for comparisons, beta_c = 5.65 and beta_f = 2.5 for
            rich queries). An "I don't know" updates with the comparison only. After
            construction it holds every block's model.
        acquisition: how the next query is chosen in both blocks: ``"volume_removal"``
            (eq. 7, the paper's) or ``"information_gain"`` (which stays informative whatever
            the normalisation of the feature differences; see the README).
        min_separation: the study shows only pool queries whose two user cars are at some
            time at least this far apart (world units; default one car length); see
            :mod:`richpref.driving.perceptibility`.
        min_travel: ... and in which each user car ends at least this far from where it
            started (world units; default one car length).
        min_distance: on a domain other than driving, show only pool queries (and
            validation pairs) whose two trajectories are at least this far apart (the
            domain's ``distance``, in its own units). ``None`` (the default): the domain's
            own default, the median of its pool queries' distances
            (:data:`~richpref.study._domains.DEFAULT_DISTANCE_QUANTILE`); 0: all of them.
            Not part of the stored config while ``None``.
        beta_factors: ``None``: the learners model the participant with the block's betas,
            fixed (the paper); else they learn the participant's beta online, over the block
            model's betas times these factors (:class:`~richpref.learning.BetaGrid`, prior
            log-normal around them; :class:`~richpref.learning.OnlineBetaLearner`).
        seed: the study's seed; each participant's sides, order and validation situations
            come from it and the participant's number.
        synthesis: ``None``: the learners ask the perceptible pool queries (the paper); else
            they ask queries synthesised through the driving simulator with these settings
            (:class:`~richpref.driving.synthesis.QuerySynthesizer`, warm-started from the
            perceptible pool queries, each passing the same perceptibility criterion), or
            the best pool query when no synthesised one beats it. Needs an ``acquisition``
            with scores (not ``"random"``) and fixed betas (no ``beta_factors``).
    """

    queries_per_block: int = 20
    validation_items: int = 10
    blocks: tuple[Block, ...] = DEFAULT_BLOCKS
    models: Mapping[Block, ObservationModel] | None = field(default=None, hash=False)
    acquisition: AcquisitionName = "volume_removal"
    min_separation: float = CAR_LENGTH
    min_travel: float = CAR_LENGTH
    min_distance: float | None = None
    seed: int = 0
    beta_factors: tuple[float, ...] | None = None
    synthesis: SynthesisConfig | None = None

    def __post_init__(self) -> None:
        for name in ("queries_per_block", "validation_items"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")
        self._check_blocks()
        self.criterion()  # validates min_separation and min_travel
        distance = self.min_distance
        if distance is not None and not (
            isinstance(distance, (int, float))
            and not isinstance(distance, bool)
            and 0 <= distance < math.inf
        ):
            raise ValueError(
                f"min_distance must be a finite number >= 0, or None for the domain's "
                f"default, got {distance!r}."
            )
        if self.acquisition not in ACQUISITIONS:
            raise ValueError(
                f"acquisition must be one of {sorted(ACQUISITIONS)}, got {self.acquisition!r}."
            )
        for block, model in self.models.items():
            try:
                ACQUISITIONS[self.acquisition]().check(model)
            except ValueError as error:
                where = f"acquisition {self.acquisition!r}, {block} block"
                raise ValueError(f"{where}: {error}") from None
        if self.beta_factors is not None:
            object.__setattr__(self, "beta_factors", tuple(float(f) for f in self.beta_factors))
            for block in self.blocks:
                self.beta_grid(block)  # validates the factors against every block's model
        if self.synthesis is not None:
            self._check_synthesis()

    def _check_blocks(self) -> None:
        """Checks ``blocks`` and fills ``models`` with each block's (its kind's by default)."""
        blocks = self.blocks
        if isinstance(blocks, str) or not isinstance(blocks, Sequence):
            raise ValueError(f"blocks must be a list of block names, got {blocks!r}.")
        object.__setattr__(self, "blocks", tuple(blocks))
        for name in self.blocks:
            block_kind(name)
        if len(self.blocks) < 2 or len(set(self.blocks)) != len(self.blocks):
            raise ValueError(
                f"blocks must name at least two different blocks (the validation phase "
                f"compares their learners), got {list(self.blocks)}."
            )
        given = dict(self.models or {})
        unknown = sorted(set(given) - set(self.blocks))
        if unknown:
            raise ValueError(f"models names blocks the study does not run: {unknown}.")
        models = {name: given.get(name, block_kind(name).model) for name in self.blocks}
        for name, model in models.items():
            wanted = block_kind(name).model.query
            if not isinstance(model, ObservationModel) or model.query != wanted:
                raise ValueError(f"the {name} block's model must ask {wanted} queries.")
        object.__setattr__(self, "models", models)

    def _check_synthesis(self) -> None:
        """Refuses synthesis settings the study cannot run."""
        if not isinstance(self.synthesis, SynthesisConfig):
            raise ValueError(
                f"synthesis must be a SynthesisConfig or None, got {type(self.synthesis).__name__}."
            )
        if not ACQUISITIONS[self.acquisition].uses_scores:
            scored = ", ".join(sorted(n for n, a in ACQUISITIONS.items() if a.uses_scores))
            raise ValueError(
                f"synthesis needs an acquisition with scores to ascend; {self.acquisition!r} "
                f"has none: choose one of {scored}."
            )
        if self.beta_factors is not None:
            raise ValueError(
                "synthesis together with beta_factors (learning beta online) is not built: "
                "choose one of them."
            )

    def beta_grid(self, block: Block) -> BetaGrid | None:
        """The grid over the participant's beta in ``block``, or ``None`` for fixed betas.

        Raises:
            ValueError: for factors :meth:`BetaGrid.around` refuses.
        """
        if self.beta_factors is None:
            return None
        try:
            return BetaGrid.around(self.model(block), self.beta_factors)
        except ValueError as error:
            raise ValueError(f"beta_factors ({block} block): {error}") from None

    def criterion(self) -> PerceptibilityCriterion:
        """Which pool queries the study may show."""
        return PerceptibilityCriterion(self.min_separation, self.min_travel)

    def spec(self, block: Block) -> LearnerSpec:
        """The learner of ``block`` (:func:`~richpref.learning.make_learner`)."""
        return LearnerSpec(self.model(block), self.acquisition, self.beta_grid(block))

    def model(self, block: Block) -> ObservationModel:
        """The learner's model in ``block``.

        Raises:
            ValueError: for a block the study does not run.
        """
        if block not in self.models:
            raise ValueError(f"block must be one of {self.blocks}, got {block!r}.")
        return self.models[block]

    def to_json(self) -> str:
        """Canonical JSON (infinite betas written as strings)."""

        def clean(value):
            if isinstance(value, float) and value in (float("inf"), float("-inf")):
                return repr(value)
            return value

        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if data["synthesis"] is not None:
            data["synthesis"] = dataclasses.asdict(data["synthesis"])
        for block, model in data.pop("models").items():
            data[f"{block}_model"] = {k: clean(v) for k, v in dataclasses.asdict(model).items()}
        if data["blocks"] == DEFAULT_BLOCKS:  # as before blocks were data
            del data["blocks"]
        else:
            data["blocks"] = list(data["blocks"])
        if data["beta_factors"] is not None:
            data["beta_factors"] = list(data["beta_factors"])
        for key in ("beta_factors", "synthesis"):
            if data[key] is None:  # as before these options: older databases still match
                del data[key]
        if data["min_distance"] is None:  # likewise
            del data["min_distance"]
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> StudyConfig:
        """Inverse of :meth:`to_json`.

        Raises:
            ValueError: when ``text`` is not a study config.
        """
        try:
            data = json.loads(text)
            data["blocks"] = tuple(data.get("blocks", DEFAULT_BLOCKS))
            data["models"] = {}
            for block in data["blocks"]:
                stored = data.pop(f"{block}_model")
                model = {k: float(v) if v in ("inf", "-inf") else v for k, v in stored.items()}
                data["models"][block] = ObservationModel(**model)
            if data.get("synthesis") is not None:
                data["synthesis"] = SynthesisConfig(**data["synthesis"])
            return cls(**data)
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise ValueError(f"not a study config: {error}") from None


@dataclass(frozen=True)
class Completion:
    """How a finished participant is sent back to a recruitment platform (online studies).

    Not part of :class:`StudyConfig`: it changes no answer, so a server may be restarted with
    another completion code.

    Attributes:
        code: a completion code shown on the last page (e.g. Prolific's), or None.
        url: a URL the last page of a participant who came with a platform id links to and
            redirects to after a few seconds (e.g.
            ``https://app.prolific.com/submissions/complete?cc=CODE``), or None. Lab
            participants (no platform id) are never redirected.
    """

    code: str | None = None
    url: str | None = None

    def __post_init__(self) -> None:
        if self.code is not None and not (
            isinstance(self.code, str) and 0 < len(self.code) <= 64 and self.code.isprintable()
        ):
            raise ValueError(
                f"the completion code must be 1-64 printable characters: {self.code!r}."
            )
        if self.url is not None and not (
            isinstance(self.url, str)
            and self.url.startswith(("https://", "http://"))
            and len(self.url) <= 2000
            and not any(c.isspace() for c in self.url)
        ):
            raise ValueError(
                f"the completion URL must be an http(s):// URL without spaces, got {self.url!r}."
            )

    def to_dict(self) -> dict:
        """``{"code": ..., "url": ...}``, as the participant's last page gets it."""
        return {"code": self.code, "url": self.url}
