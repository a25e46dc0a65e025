"""The types of an experiment: an :class:`Arm` (a condition), a :class:`Scale`, a :class:`Preset`.

An :class:`Arm` says how the simulated user answers (its own noise: the paper's beta_s,
epsilon_s) and how the learner models it (beta_m, epsilon_m, and the selection objective): its
learner is a :class:`~richpref.learning.LearnerSpec` (:meth:`Arm.spec`). A :class:`Preset` is
a set of arms run on the same ground truths, seeds and number of queries, at a ``quick`` scale
or the ``paper`` scale. The paper's presets themselves are :mod:`richpref.experiments.presets`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Literal, get_args

from richpref.driving.synthesis import SynthesisConfig
from richpref.experiments.users import SKIP_RULES, SkipRule
from richpref.learning import AcquisitionName, BetaGrid, LearnerSpec, ObservationModel

SCALES = ("quick", "paper")
TruthSource = Literal["hypotheses", "sphere", "cone"]
"""Where a preset's ground truths come from: the grid's truths, uniform on the sphere, or
uniform on the part of it where each weight has the sign every hypothesis gives it."""
Reading = Literal["ours", "authors"]
"""Which driving domain a preset runs on: ours (:func:`~richpref.experiments.presets.
domain_config`) or the authors' code's units, scales and reverse feature
(:func:`~richpref.experiments.presets.authors_domain`)."""
READINGS: tuple[str, ...] = get_args(Reading)


@dataclass(frozen=True)
class Arm:
    """One condition of an experiment.

    Attributes:
        name: short label used in tables and figures, e.g. ``"rich"``.
        user: the simulated user's model (``math.inf`` betas: an oracle).
        learner: the learner's model of the user.
        acquisition: the selection objective (see :class:`richpref.learning.Learner`).
        user_skip_rule: ``"eq8"`` (the default) or ``"authors-code"``: how the simulated
            user decides to skip (:data:`SkipRule`); only for users with an ``epsilon``.
        beta_factors: ``None`` for a learner whose betas are ``learner``'s, fixed; else the
            learner learns beta online over ``learner``'s betas times these factors
            (:meth:`richpref.learning.BetaGrid.around`, prior log-normal around the pilot).
        num_particles: ``None`` for the exact belief over the domain's hypotheses; else a
            :class:`~richpref.learning.ParticleLearner` with this many particles on the
            sphere (regret is then not measured: it would need the optimiser at every step).
        synthesis: ``None`` to ask pool queries; else every query is synthesised through the
            simulator with these settings (:class:`~richpref.driving.synthesis.
            SynthesisLearner`, the pool as warm starts; needs a driving domain).
    """

    name: str
    user: ObservationModel
    learner: ObservationModel
    acquisition: AcquisitionName = "volume_removal"
    user_skip_rule: SkipRule = "eq8"
    beta_factors: tuple[float, ...] | None = None
    num_particles: int | None = None
    synthesis: SynthesisConfig | None = None

    def __post_init__(self) -> None:
        if self.user_skip_rule not in SKIP_RULES:
            raise ValueError(
                f"user_skip_rule must be 'eq8' or 'authors-code', got {self.user_skip_rule!r}."
            )
        if self.user_skip_rule != "eq8" and self.user.epsilon is None:
            raise ValueError(
                f"arm {self.name!r}: user_skip_rule={self.user_skip_rule!r} needs a user "
                "model with an epsilon (a rich ObservationModel with epsilon=...)."
            )
        if self.beta_factors is not None:
            object.__setattr__(self, "beta_factors", tuple(float(f) for f in self.beta_factors))
            self.beta_grid()  # validates the factors and the learner's betas
        if self.num_particles is not None:
            if int(self.num_particles) != self.num_particles or self.num_particles < 1:
                raise ValueError(
                    f"arm {self.name!r}: num_particles must be a positive integer or None, "
                    f"got {self.num_particles!r}."
                )
            if self.beta_factors is not None:
                raise ValueError(f"arm {self.name!r}: particles with online beta: not built.")
        if self.synthesis is not None:
            if not isinstance(self.synthesis, SynthesisConfig):
                raise TypeError(f"arm {self.name!r}: synthesis must be a SynthesisConfig or None.")
            if self.acquisition == "random":
                raise ValueError(f"arm {self.name!r}: random selection has nothing to synthesise.")
            if self.beta_factors is not None or self.num_particles is not None:
                raise ValueError(
                    f"arm {self.name!r}: synthesis with online beta or particles: not built."
                )

    def beta_grid(self) -> BetaGrid | None:
        """The online learner's grid over beta, or ``None`` for fixed betas."""
        if self.beta_factors is None:
            return None
        try:
            return BetaGrid.around(self.learner, self.beta_factors)
        except ValueError as error:
            raise ValueError(f"arm {self.name!r}: beta_factors: {error}") from None

    def spec(self) -> LearnerSpec:
        """The arm's learner, as :func:`~richpref.learning.make_learner` builds it.

        A synthesising arm's learner is the driving domain's
        :class:`~richpref.driving.synthesis_learner.SynthesisLearner` instead.
        """
        return LearnerSpec(self.learner, self.acquisition, self.beta_grid(), self.num_particles)

    @property
    def query_type(self) -> str:
        """``"comparison"`` or ``"rich"``: what the learner asks."""
        return self.learner.query

    def describe(self) -> dict:
        """Flat, JSON-able fields for result tables (infinite betas as ``inf``)."""
        out = {"arm": self.name, "query_type": self.query_type, "acquisition": self.acquisition}
        for who, model in (("user", self.user), ("model", self.learner)):
            out[f"beta_c_{who}"] = model.beta_c
            out[f"beta_f_{who}"] = model.beta_f if model.is_rich else math.nan
            out[f"epsilon_{who}"] = math.nan if model.epsilon is None else model.epsilon
            out[f"feature_score_{who}"] = model.feature_score
            if model.skip_likelihood:  # only when set: the other arms keep their seeds
                out[f"skip_likelihood_{who}"] = True
                out[f"skip_lapse_{who}"] = model.skip_lapse
        if self.user_skip_rule != "eq8":  # only when set: the default arms keep their seeds
            out["user_skip_rule"] = self.user_skip_rule
        if self.beta_factors is not None:  # likewise
            out["beta_factors"] = ",".join(f"{f:g}" for f in self.beta_factors)
        if self.num_particles is not None:
            out["num_particles"] = int(self.num_particles)
        if self.synthesis is not None:
            out["queries"] = "synthesised"
            out["synthesis"] = json.dumps(dataclasses.asdict(self.synthesis), sort_keys=True)
        return out


@dataclass(frozen=True)
class Scale:
    """How big a preset runs.

    Attributes:
        num_truths: ground truths used (the first of the domain's).
        seeds_per_truth: repetitions of each (arm, truth) with different seeds.
        num_queries: answers per run (the paper: 40).
        domains: independent draws of the domain (its config's ``seed`` + 0, 1, ...), each
            with its own ground truths; 1 (the default) runs on the scale's domain alone.
            With several, the domain is the unit the claims are judged by.
    """

    num_truths: int
    seeds_per_truth: int
    num_queries: int = 40
    domains: int = 1

    def __post_init__(self) -> None:
        for name in ("num_truths", "seeds_per_truth", "num_queries", "domains"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"Scale.{name} must be a positive integer, got {value!r}.")


@dataclass(frozen=True)
class Preset:
    """A named experiment: arms, their sizes at each scale, and the domain it runs on.

    Attributes:
        name: the preset's name (``authors_*`` for the authors' code's reading).
        description: one sentence for manifests and reports.
        arms: the conditions, all run on the same truths and seeds.
        scales: sizes by scale name.
        reading: ``"ours"`` or ``"authors"``: the driving domain (:data:`Reading`).
        truths: ``"hypotheses"``: the domain's ground truths, hypotheses of the grid (the
            paper's design); ``"sphere"``: ground truths drawn uniformly on the unit sphere,
            which no hypothesis equals (P(theta_GT) is then not measured); ``"cone"``: the
            same on the part of the sphere where each weight has the sign every hypothesis
            gives it (the driving grid fixes four signs: lanes, road > 0; cars, reverse < 0).
        reproduce: the scales at which ``richpref reproduce`` runs the preset (all of them by
            default; ``richpref simulate`` runs any preset at any scale).
        truth_weights: ground truths given by their raw weights, ``(K, d)`` as nested tuples
            (``truths`` must be ``"hypotheses"``): each is replaced by the domain's hypothesis
            nearest to it in direction (:func:`~richpref.experiments.runner.nearest_hypotheses`),
            so that P(theta_GT) stays defined; every scale's ``num_truths`` must be ``K``.
            Empty (the default): the domain's own first ``num_truths`` truths.
    """

    name: str
    description: str
    arms: tuple[Arm, ...]
    scales: dict[str, Scale] = field(hash=False)
    reading: Reading = "ours"
    truths: TruthSource = "hypotheses"
    reproduce: tuple[str, ...] = SCALES
    truth_weights: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        if self.truths not in get_args(TruthSource):
            raise ValueError(
                f"preset {self.name!r}: truths must be 'hypotheses', 'sphere' or 'cone', "
                f"got {self.truths!r}."
            )
        if not self.truth_weights:
            return
        if self.truths != "hypotheses":
            raise ValueError(
                f"preset {self.name!r}: truth_weights picks hypotheses of the grid; it needs "
                f"truths='hypotheses', not {self.truths!r}."
            )
        for weights in self.truth_weights:
            if not any(w != 0 for w in weights):
                raise ValueError(f"preset {self.name!r}: a truth's weights are all zero.")
        for name, sizes in self.scales.items():
            if sizes.num_truths != len(self.truth_weights):
                raise ValueError(
                    f"preset {self.name!r}: scale {name!r} asks for {sizes.num_truths} ground "
                    f"truths but truth_weights gives {len(self.truth_weights)}; make them equal."
                )

    def scale(self, scale: str) -> Scale:
        """The sizes at ``scale``.

        Raises:
            ValueError: for an unknown scale.
        """
        if scale not in self.scales:
            raise ValueError(f"unknown scale {scale!r}; choose one of {sorted(self.scales)}.")
        return self.scales[scale]

    def not_on_artifact(self, scale: str, kind: str) -> str | None:
        """Why ``richpref reproduce --domain DIR`` leaves this preset out, or None.

        A built artifact is one domain, of kind ``kind`` (:attr:`Domain.kind
        <richpref.domains.domain.Domain.kind>`). Presets that need more than that one domain
        say so; on any other domain than the driving one, so do those that need its simulator
        (query synthesis) or read the driving code of the paper's authors.

        Returns:
            A reason that completes "not run on DIR: ...", or None when the preset runs there.
        """
        if self.scale(scale).domains > 1:
            return "they run on several domain draws, and an artifact is one"
        if kind == "driving":
            return None
        if any(arm.synthesis is not None for arm in self.arms):
            return "they synthesise queries with the driving simulator"
        if self.reading == "authors":
            return "they read the authors' driving code"
        if self.truth_weights:
            return "their ground truths are driving weights"
        return None


def stable_hash(data: object) -> str:
    """SHA-256 of the canonical JSON of ``data`` (infinities and NaN written as strings)."""

    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return repr(value)
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        return value

    return hashlib.sha256(json.dumps(clean(data), sort_keys=True).encode()).hexdigest()
