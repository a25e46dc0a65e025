"""The one learner interface, and the one factory that makes a learner from its spec.

Every active learner of richpref is an :class:`ActiveLearner`: the exact
:class:`~richpref.learning.Learner`, the :class:`~richpref.learning.OnlineBetaLearner` (which
learns beta too), the :class:`~richpref.learning.ParticleLearner` (a particle belief), the
driving domain's :class:`~richpref.driving.synthesis_learner.SynthesisLearner` (it synthesises its
queries) and the study's :class:`~richpref.study._synthesis.SynthesisBelief` (a belief the
study synthesises from; its ``select`` refuses). What a learner is (its model, objective,
beta grid or particles) is one :class:`LearnerSpec`, and :func:`make_learner` builds it:
the experiments' runner and the study both make their learners here.

The four measures are not the learner's: they are pure functions of what every learner
exposes, its :attr:`~ActiveLearner.probabilities` over its :attr:`~ActiveLearner.hypotheses`
(:func:`~richpref.learning.metrics.truth_measures`, :func:`~richpref.learning.metrics.
close_mass`), so that one evaluation serves every belief.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from richpref.learning.acquisition import Acquisition, get_acquisition
from richpref.learning.learner import Learner
from richpref.learning.observation import ObservationModel
from richpref.learning.online_beta import BetaGrid, OnlineBetaLearner
from richpref.learning.particle_learner import ParticleLearner
from richpref.learning.scoring import Kernel, PoolScorer


@runtime_checkable
class ActiveLearner(Protocol):
    """What every learner provides (module docstring).

    Attributes:
        hypotheses: the belief's support, ``(H, d)`` (a particle learner's particles).
        asked: which pool queries each run has asked, ``(num_runs, P)`` (``(P,)`` for a
            learner of one unbatched run).
    """

    hypotheses: np.ndarray
    asked: np.ndarray

    @property
    def probabilities(self) -> np.ndarray:
        """The belief over :attr:`hypotheses`, ``(H,)`` or ``(num_runs, H)``."""

    @property
    def num_observed(self) -> int:
        """Answers observed so far (in each run)."""

    def select(self):
        """The next query of each run (a pool index, or a synthesised query)."""

    def observe(self, choice, feature=None, query_index=None) -> None:
        """Updates the belief with the answers to the queries :meth:`select` chose."""


@dataclass(frozen=True)
class LearnerSpec:
    """What a learner is, independent of the pool it runs on.

    Attributes:
        model: the learner's model of the user (betas, epsilon, query kind).
        acquisition: the objective (any key of
            :data:`~richpref.learning.acquisition.ACQUISITIONS`).
        beta_grid: a grid over beta to learn it online (:class:`OnlineBetaLearner`), or None.
        num_particles: a particle belief of this many particles (:class:`ParticleLearner`),
            or None for the exact belief over the hypotheses.

    Raises:
        ValueError: for both a beta grid and particles, or an objective the model cannot use.
    """

    model: ObservationModel
    acquisition: str = "volume_removal"
    beta_grid: BetaGrid | None = None
    num_particles: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, ObservationModel):
            raise TypeError(f"model must be an ObservationModel, got {type(self.model).__name__}.")
        if self.beta_grid is not None and self.num_particles is not None:
            raise ValueError("a learner learns beta online or has particles, not both.")
        get_acquisition(self.acquisition).check(self.model)

    @property
    def kind(self) -> str:
        """``"exact"``, ``"online_beta"`` or ``"particles"``: which learner it makes."""
        if self.num_particles is not None:
            return "particles"
        return "exact" if self.beta_grid is None else "online_beta"

    @property
    def models(self) -> tuple[ObservationModel, ...]:
        """The models whose scorers the learner selects with (a beta grid's, or its own)."""
        return (self.model,) if self.beta_grid is None else tuple(self.beta_grid.models)


def make_learner(
    spec: LearnerSpec,
    hypotheses: np.ndarray | None,
    delta_phi: np.ndarray | None,
    *,
    num_runs: int | None = None,
    seed: int | np.random.SeedSequence | Sequence | None = 0,
    scorers: Sequence[PoolScorer] | None = None,
    kernel: Kernel = "auto",
) -> ActiveLearner:
    """The learner ``spec`` describes, on a pool.

    Args:
        spec: what the learner is.
        hypotheses: ``(H, d)``; None to take the scorers' (an exact learner with a scorer).
            A particle learner draws its own particles.
        delta_phi: the pool, ``(P, d)``; None to take the scorers'.
        num_runs: None for one run, or the size of a batch of runs (a particle learner has
            one run).
        seed: each run's random streams (see :class:`~richpref.learning.Learner`).
        scorers: one :class:`PoolScorer` per model of :attr:`LearnerSpec.models`, to share
            their tables; None builds them (a random objective needs none).
        kernel: the scorers' kernel where the learner builds them.

    Returns:
        A :class:`~richpref.learning.Learner`, :class:`~richpref.learning.OnlineBetaLearner`
        or :class:`~richpref.learning.ParticleLearner`.

    Raises:
        ValueError: for a particle learner of a batch, or scorers that do not fit the spec.
    """
    acquisition: str | Acquisition = spec.acquisition
    if spec.kind == "particles":
        if num_runs is not None:
            raise ValueError("a particle learner advances one run: make one per run.")
        return ParticleLearner(
            delta_phi,
            spec.model,
            acquisition,
            num_particles=spec.num_particles,
            seed=seed,
            kernel=kernel,
        )
    if scorers is not None and len(scorers) != len(spec.models):
        raise ValueError(f"give one scorer per model of the spec ({len(spec.models)}).")
    common = {"num_runs": num_runs, "seed": seed}
    if spec.kind == "online_beta":
        return OnlineBetaLearner(
            hypotheses, delta_phi, spec.beta_grid, acquisition, scorers=scorers, **common
        )
    if scorers is None:
        return Learner(hypotheses, delta_phi, spec.model, acquisition, kernel=kernel, **common)
    return Learner(None, None, spec.model, acquisition, scorer=scorers[0], **common)
