"""Active query selection objectives (paper eqs. 6, 7, 9, 10, and information gain).

Every objective here is linear in the belief up to a cheap final step: it needs only belief
expectations of per-hypothesis quantities ("moments"),

    m̄[r, q, k] = sum_theta b_r(theta) M[theta, q, k],

followed by an elementwise ``score(m̄)``. An :class:`Acquisition` therefore says which moments
``M`` it needs (shape ``(num_hypotheses, num_queries, num_moments)``, computed once per pool) and
how to score them. :class:`richpref.learning.scoring.PoolScorer` caches ``M`` and evaluates
``m̄`` for a batch of beliefs as one matrix product.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from richpref.learning.observation import ObservationModel, answer_probabilities


def _entropy_terms(p: np.ndarray) -> np.ndarray:
    """Elementwise ``-p log p`` with ``0 log 0 = 0``."""
    p = np.clip(p, 0.0, None)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0, -p * np.log(np.where(p > 0, p, 1.0)), 0.0)


class Acquisition:
    """Base class of a query-selection objective expressed through belief moments."""

    name: ClassVar[str]

    def check(self, model: ObservationModel) -> None:
        """Raises ``ValueError`` if this objective cannot be used with ``model``."""

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """Number ``K`` of moments per (hypothesis, query)."""
        raise NotImplementedError

    def moments(
        self, model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray
    ) -> np.ndarray:
        """Per-hypothesis moments, shape ``(num_hypotheses, num_queries, K)``, float64."""
        raise NotImplementedError

    def score(self, model: ObservationModel, expected: np.ndarray) -> np.ndarray:
        """Scores from belief-expected moments ``(..., num_queries, K)``; ``(..., num_queries)``."""
        raise NotImplementedError


@dataclass(frozen=True)
class VolumeRemoval(Acquisition):
    """Expected volume removed, eq. 7 with eq. 6: ``sum_a p̄_a (1 - p̄_a)``.

    With ``V(q, a) = E_theta[1 - P(a | theta, q)] = 1 - p̄_a``, the objective
    ``E_theta sum_a P(a | theta, q) V(q, a)`` equals ``sum_a p̄_a (1 - p̄_a)`` where
    ``p̄_a = E_b P(a | theta, q)``. The answers are the model's: two choices for comparison
    queries, ``2 * num_features`` (choice, feature) pairs for rich queries. Skips are ignored.
    """

    name: ClassVar[str] = "volume_removal"

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 2 * model.num_answer_features(num_features)

    def moments(self, model, hypotheses, delta_phi):
        """See :meth:`Acquisition.moments`."""
        p, _ = answer_probabilities(model, hypotheses, delta_phi)
        return p.reshape(p.shape[0], p.shape[1], -1)

    def score(self, model, expected):
        """See :meth:`Acquisition.score`."""
        return np.sum(expected * (1.0 - expected), axis=-1)


@dataclass(frozen=True)
class SkipAwareVolumeRemoval(Acquisition):
    """The skip-aware objective of eq. 10, with P(skip) from eq. 8 and V^skip from eq. 9.

    ``E_theta sum_c P(c|theta) [S_c(theta) V^skip(c) + (1 - S_c(theta)) sum_f P(f|c,theta) V(c,f)]``
    with ``V^skip(c) = 1 - p̄_c`` and ``V(c, f) = 1 - p̄_{c,f}``. ``S`` depends on the choice
    only for the ``"signed"`` feature score; otherwise this is eq. 10 exactly as printed. Both
    volumes use the unconditioned belief expectations, as the paper writes them.
    """

    name: ClassVar[str] = "skip_volume_removal"

    def check(self, model: ObservationModel) -> None:
        """See :meth:`Acquisition.check`."""
        if not model.is_rich or model.epsilon is None:
            raise ValueError(
                "skip_volume_removal (eq. 10) needs a rich model with epsilon set "
                "(ObservationModel(query='rich', epsilon=...))."
            )

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 4 * num_features + 2

    def moments(self, model, hypotheses, delta_phi):
        """See :meth:`Acquisition.moments`."""
        p, skip = answer_probabilities(model, hypotheses, delta_phi, with_skip=True)
        p_choice = p.sum(axis=-1)
        num_h, num_q = p.shape[:2]
        return np.concatenate(
            [
                p.reshape(num_h, num_q, -1),
                ((1.0 - skip)[..., None] * p).reshape(num_h, num_q, -1),
                skip * p_choice,
            ],
            axis=-1,
        )

    def score(self, model, expected):
        """See :meth:`Acquisition.score`."""
        num_features = (expected.shape[-1] - 2) // 4
        n = 2 * num_features
        p_bar = expected[..., :n]
        answered = expected[..., n : 2 * n]
        skipped = expected[..., 2 * n :]
        p_choice_bar = p_bar.reshape(*p_bar.shape[:-1], 2, num_features).sum(axis=-1)
        return np.sum(skipped * (1.0 - p_choice_bar), axis=-1) + np.sum(
            answered * (1.0 - p_bar), axis=-1
        )


@dataclass(frozen=True)
class InformationGain(Acquisition):
    """Mutual information between the answer and theta: ``H(p̄) - E_b H(P(. | theta, q))``.

    The answers are the model's full answer distribution. For a rich model with ``epsilon``,
    "I don't know" is an answer of its own: ``P(c, f) (1 - S_c)`` and ``P(c, skip) = P(c) S_c``.
    """

    name: ClassVar[str] = "information_gain"

    def _num_answers(self, model: ObservationModel, num_features: int) -> int:
        extra = 2 if model.epsilon is not None else 0
        return 2 * model.num_answer_features(num_features) + extra

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return self._num_answers(model, num_features) + 1

    def moments(self, model, hypotheses, delta_phi):
        """See :meth:`Acquisition.moments`."""
        p, skip = answer_probabilities(
            model, hypotheses, delta_phi, with_skip=model.epsilon is not None
        )  # (H, Q, 2, F), (H, Q, 2)
        num_h, num_q = p.shape[:2]
        if skip is not None:
            answers = np.concatenate(
                [
                    ((1.0 - skip)[..., None] * p).reshape(num_h, num_q, -1),
                    skip * p.sum(axis=-1),
                ],
                axis=-1,
            )
        else:
            answers = p.reshape(num_h, num_q, -1)
        own_entropy = _entropy_terms(answers).sum(axis=-1, keepdims=True)
        return np.concatenate([answers, own_entropy], axis=-1)

    def score(self, model, expected):
        """See :meth:`Acquisition.score`."""
        return _entropy_terms(expected[..., :-1]).sum(axis=-1) - expected[..., -1]


ACQUISITIONS: dict[str, type[Acquisition]] = {
    cls.name: cls for cls in (VolumeRemoval, SkipAwareVolumeRemoval, InformationGain)
}
RANDOM = "random"
"""Name of uniformly random selection, which needs no scores."""


def get_acquisition(acquisition: str | Acquisition) -> Acquisition:
    """Looks up an acquisition by name (``"random"`` is handled by the learner).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    if isinstance(acquisition, Acquisition):
        return acquisition
    if acquisition == RANDOM:
        raise ValueError(
            "'random' selection needs no scores: pass acquisition='random' to Learner instead."
        )
    try:
        return ACQUISITIONS[acquisition]()
    except (KeyError, TypeError):
        known = ", ".join([*ACQUISITIONS, RANDOM])
        raise ValueError(f"unknown acquisition {acquisition!r}; choose one of: {known}.") from None


def score_queries(
    acquisition: str | Acquisition,
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    belief_probs: np.ndarray,
) -> np.ndarray:
    """Scores every query for every belief, directly (no caching; float64).

    Args:
        acquisition: an :class:`Acquisition` or its name.
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        belief_probs: shape ``(..., num_hypotheses)``.

    Returns:
        Shape ``(..., num_queries)``; higher is better.
    """
    acquisition = get_acquisition(acquisition)
    acquisition.check(model)
    moments = acquisition.moments(model, hypotheses, delta_phi)
    expected = np.einsum("...h,hqk->...qk", belief_probs, moments)
    return acquisition.score(model, expected)
