r"""Active query selection objectives (eqs. 6, 7, 9, 10, information gain, random, disagreement).

Also the authors' code's skip-aware objective (:class:`AuthorsCodeSkipVolumeRemoval`), only for
reproducing their runs: it is not the paper's eq. 9-10, and it is used only when named.

Every objective here is linear in the belief up to a cheap final step: it needs only belief
expectations of per-hypothesis quantities ("moments"),

.. math::

    \bar m_{r,q,k} = \sum_\theta b_r(\theta)\, M_{\theta,q,k},

followed by an elementwise ``score(m̄)``. An :class:`Acquisition` therefore says which moments
``M`` it needs (shape ``(num_hypotheses, num_queries, num_moments)``, computed once per pool
from :func:`~richpref.learning.observation.answer_probabilities`) and how to score them.
:class:`richpref.learning.scoring.PoolScorer` caches ``M`` and evaluates ``m̄`` for a batch of
beliefs as one matrix product. Where the table does not fit, an objective's streamed form
(:meth:`Acquisition.pair_terms`, built from :mod:`~richpref.learning.fused`'s primitives)
gives the same moments pair by pair. :data:`ACQUISITIONS` maps each objective's name to its
class.

One piece above 500 lines: one class per objective, each with all its forms (moments,
score, streamed form) beside its equation, so that an objective is read and checked in one
place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from richpref.learning import fused
from richpref.learning._math import errstate
from richpref.learning.observation import ObservationModel, answer_probabilities, answer_table


def _entropy_terms(p: np.ndarray, xp=np) -> np.ndarray:
    """Elementwise ``-p log p`` with ``0 log 0 = 0``."""
    p = xp.clip(p, 0.0, None)
    with errstate(xp, divide="ignore", invalid="ignore"):
        return xp.where(p > 0, -p * xp.log(xp.where(p > 0, p, 1.0)), 0.0)


def _require_epsilon(model: ObservationModel, objective: str) -> None:
    """Raises ``ValueError`` unless ``model`` is rich with an ``epsilon`` (skip objectives)."""
    if not model.is_rich or model.epsilon is None:
        raise ValueError(
            f"{objective} needs a rich model with epsilon set "
            "(ObservationModel(query='rich', epsilon=...))."
        )


def _flat(p: np.ndarray) -> np.ndarray:
    """``(num_hypotheses, num_queries, ...)`` to ``(num_hypotheses, num_queries, -1)``."""
    return p.reshape(p.shape[0], p.shape[1], -1)


class Acquisition:
    """Base class of a query-selection objective expressed through belief moments.

    Attributes:
        name: the objective's name in :data:`ACQUISITIONS`.
        uses_scores: whether a learner selects the best-scoring query (``True``) or draws
            uniformly among the unasked ones with each run's random stream (``False``).
    """

    name: ClassVar[str]
    uses_scores: ClassVar[bool] = True

    def check(self, model: ObservationModel) -> None:
        """Raises ``ValueError`` if this objective cannot be used with ``model``."""

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """Number ``K`` of moments per (hypothesis, query)."""
        raise NotImplementedError

    def moments(
        self, model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray, xp=np
    ) -> np.ndarray:
        """Per-hypothesis moments, shape ``(num_hypotheses, num_queries, K)``.

        Float64 with NumPy; ``xp=jax.numpy`` traces the same code in float32 for
        :class:`~richpref.learning.scoring.PoolScorer`'s compiled streaming path.
        """
        raise NotImplementedError

    def score(self, model: ObservationModel, expected: np.ndarray, xp=np) -> np.ndarray:
        """Scores from belief-expected moments ``(..., num_queries, K)``; ``(..., num_queries)``.

        ``xp=jax.numpy`` traces it (differentiably: :mod:`richpref.driving.synthesis` ascends
        its gradient).
        """
        raise NotImplementedError

    @property
    def streamed(self) -> bool:
        """Whether the objective has a streamed form (:meth:`pair_terms` is its own)."""
        return type(self).pair_terms is not Acquisition.pair_terms

    def pair_terms(self, model: ObservationModel, hypotheses_t, delta_phi, xp=np) -> list:
        """The streamed form: :meth:`moments` per (query, hypothesis) pair, as products.

        Moment ``k`` is ``base_k * factor_k`` (``factor_k`` None: one), each ``(num_queries,
        num_hypotheses)``, built from :mod:`richpref.learning.fused`'s primitives, equal to
        :meth:`moments` to rounding (tested); :func:`~richpref.learning.fused.supports` says
        for which models. An objective without one (this base) is scored by
        :meth:`moments` alone.

        Args:
            model: finite betas, no ``epsilon``.
            hypotheses_t: the hypotheses transposed, ``(num_features, num_hypotheses)``.
            delta_phi: ``(num_queries, num_features)``.
            xp: the array module.

        Raises:
            ValueError: for an objective without a streamed form.
        """
        raise ValueError(f"{self.name!r} has no streamed form.")


@dataclass(frozen=True)
class VolumeRemoval(Acquisition):
    r"""Expected volume removed, eq. 7 with eq. 6.

    With the volume ``V(q, a) = E_b[1 - P(a | theta, q)] = 1 - p̄_a`` left after answer ``a``
    (eq. 6), the expected volume removed is

    .. math::

        \mathbb{E}_{\theta \sim b} \sum_a P(a \mid \theta, q)\, V(q, a)
        = \sum_a \bar p_a (1 - \bar p_a),
        \qquad \bar p_a = \mathbb{E}_{\theta \sim b} P(a \mid \theta, q).

    The answers ``a`` are the model's: two choices for comparison queries (eq. 3),
    ``2 * num_features`` (choice, feature) pairs for rich queries (eq. 5). Skips are ignored.
    Moments: ``P(a | theta, q)``, shape ``(num_hypotheses, num_queries, 2 F)`` with ``F = 1``
    for comparison and ``num_features`` for rich models; scores ``(..., num_queries)``.

    Examples:
        Two hypotheses that disagree on query 0 and agree on query 1; a user with no noise:

        >>> import math
        >>> import numpy as np
        >>> from richpref.learning import ObservationModel, VolumeRemoval, score_queries
        >>> hypotheses = np.array([[1.0, 0.0], [0.0, 1.0]])  # (num_hypotheses, num_features)
        >>> pool = np.array([[1.0, -1.0], [1.0, 1.0]])  # (num_queries, num_features)
        >>> model = ObservationModel("comparison", beta_c=math.inf)
        >>> VolumeRemoval().moments(model, hypotheses, pool).shape
        (2, 2, 2)
        >>> score_queries(VolumeRemoval(), model, hypotheses, pool, np.array([0.5, 0.5]))
        array([0.5, 0. ])

    References:
        Basu, Singhal & Dragan, *Learning from Richer Human Guidance*, HRI 2018, eqs. 6-7;
        Sadigh et al., *Active Preference-Based Learning of Reward Functions*, RSS 2017.
    """

    name: ClassVar[str] = "volume_removal"

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 2 * model.num_answer_features(num_features)

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        return _flat(answer_probabilities(model, hypotheses, delta_phi, xp)[0])

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`: ``sum_a p̄_a - sum_a p̄_a^2`` (two passes, no copy)."""
        return xp.sum(expected, axis=-1) - xp.einsum("...k,...k->...", expected, expected)

    def pair_terms(self, model, hypotheses_t, delta_phi, xp=np):
        """See :meth:`Acquisition.pair_terms`: every answer's probability."""
        return fused.answer_terms(model, hypotheses_t, delta_phi, xp)[0]


@dataclass(frozen=True)
class SkipAwareVolumeRemoval(Acquisition):
    r"""The skip-aware objective of eq. 10, with P(skip) from eq. 8 and V^skip from eq. 9.

    .. math::

        \mathbb{E}_{\theta \sim b} \sum_c P(c \mid \theta, q) \Bigl[ S_c(\theta)\,
        V^{skip}(q, c) + \bigl(1 - S_c(\theta)\bigr) \sum_f P(f \mid c, \theta, q)\,
        V(q, c, f) \Bigr]

    with ``V^skip(q, c) = 1 - p̄_c`` and ``V(q, c, f) = 1 - p̄_{c,f}``, both from the
    unconditioned belief expectations as the paper writes them. ``S_c(theta)`` is eq. 8's skip
    indicator; it depends on the choice only for the ``"signed"`` feature score, otherwise
    this is eq. 10 exactly as printed. Needs a rich model with ``epsilon``. Moments: ``P(c,
    f)``, ``(1 - S_c) P(c, f)`` and ``S_c P(c)``, shape ``(num_hypotheses, num_queries, 4
    num_features + 2)``; scores ``(..., num_queries)``.

    Examples:
        Query 1's small difference makes every feature answer nearly uniform: the user says
        "I don't know" (eq. 8), so it removes less volume than plain volume removal expects.

        >>> import numpy as np
        >>> from richpref.learning import ObservationModel, score_queries
        >>> hypotheses = np.array([[0.6, 0.8], [0.8, -0.6]])
        >>> pool = np.array([[2.0, 0.5], [0.1, -0.1]])
        >>> model = ObservationModel("rich", beta_c=2.0, beta_f=2.0, epsilon=0.1)
        >>> belief = np.array([0.5, 0.5])
        >>> score_queries("skip_volume_removal", model, hypotheses, pool, belief).round(4)
        array([0.291 , 0.4982])
        >>> score_queries("volume_removal", model, hypotheses, pool, belief).round(4)
        array([0.291 , 0.7491])

    References:
        Basu, Singhal & Dragan, *Learning from Richer Human Guidance*, HRI 2018, eqs. 8-10.
    """

    name: ClassVar[str] = "skip_volume_removal"

    def check(self, model: ObservationModel) -> None:
        """See :meth:`Acquisition.check`."""
        _require_epsilon(model, "skip_volume_removal (eq. 10)")

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 4 * num_features + 2

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        p, skip = answer_probabilities(model, hypotheses, delta_phi, xp)
        answered = (1.0 - skip)[..., None] * p
        return xp.concatenate([_flat(p), _flat(answered), skip * p.sum(axis=-1)], axis=-1)

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`."""
        num_features = (expected.shape[-1] - 2) // 4
        n = 2 * num_features
        p_bar = expected[..., :n]
        answered = expected[..., n : 2 * n]
        skipped = expected[..., 2 * n :]
        p_choice_bar = p_bar.reshape(*p_bar.shape[:-1], 2, num_features).sum(axis=-1)
        return xp.sum(skipped * (1.0 - p_choice_bar), axis=-1) + xp.sum(
            answered * (1.0 - p_bar), axis=-1
        )


@dataclass(frozen=True)
class AuthorsCodeSkipVolumeRemoval(Acquisition):
    r"""The authors' code's skip-aware objective (``cirlf_eps.py:118-135``), not eqs. 9-10.

    For reproducing the authors' "I don't know" runs only; :class:`SkipAwareVolumeRemoval` is
    the paper's eq. 10. With ``z_c(theta) = P(c | theta, q)`` (eq. 3), ``d`` features and the
    authors' model skip indicator ``delta(theta)``,

    .. math::

        \mathbb{E}_b[\delta z_A]\, \mathbb{E}_b[\delta z_B]
        + \sum_c \mathbb{E}_b[(1 - \delta) z_c]\, \mathbb{E}_b[(1 - \delta)(d - z_c)] .

    ``delta(theta) = 1`` iff every feature probability ``P(f | theta, q)`` (eq. 4, the model's
    own softmax) satisfies ``1/d - epsilon < P <= 1/d + epsilon``: the lower bound is strict,
    unlike eq. 8's. Their code sums ``1 - z_c f_n`` over the features, and ``sum_n f_n = 1``
    makes that ``d - z_c``: the feature probabilities drop out of the non-skip term, which is
    therefore neither eq. 9's ``V(q, c, f)`` nor eq. 10's weighting of skipping against
    answering (see ``docs/authors-code.md``, section 4). For the ``"signed"`` feature score
    ``delta`` depends on the choice and each ``z_c`` is paired with its own ``delta_c``; their
    code uses the magnitude score, where it does not. Needs a rich model with ``epsilon``.
    Moments: ``delta z_A``, ``delta z_B``, ``(1 - delta) z_A``, ``(1 - delta) z_B``, ``(1 -
    delta)(d - z_A)``, ``(1 - delta)(d - z_B)``, shape ``(num_hypotheses, num_queries, 6)``;
    scores ``(..., num_queries)``.

    Examples:
        Query 1's feature answers are nearly uniform for both hypotheses (``delta = 1``), so
        only ``E[z_A] E[z_B]`` is left; query 0's are not (``delta = 0``), so its score is
        ``sum_c E[z_c] E[d - z_c]``. Eq. 10 ranks the two queries the other way round.

        >>> import numpy as np
        >>> from richpref.learning import ObservationModel, score_queries
        >>> hypotheses = np.array([[0.6, 0.8], [0.8, -0.6]])
        >>> pool = np.array([[2.0, 0.5], [0.1, -0.1]])
        >>> model = ObservationModel("rich", beta_c=2.0, beta_f=2.0, epsilon=0.1)
        >>> belief = np.array([0.5, 0.5])
        >>> name = "authors_code_skip_volume_removal"
        >>> score_queries(name, model, hypotheses, pool, belief).round(4)
        array([1.1024, 0.2491])
        >>> score_queries("skip_volume_removal", model, hypotheses, pool, belief).round(4)
        array([0.291 , 0.4982])

    References:
        Basu, Singhal & Dragan, *Learning from Richer Human Guidance*, HRI 2018, eqs. 8-10
        (what this is not); their code, ``Chandrayee/Learning-from-Richer-Guidance`` at commit
        ``25d9ef2``, ``cirlf_eps.py:118-135`` (``delta`` at 128-131); ``docs/authors-code.md``.
    """

    name: ClassVar[str] = "authors_code_skip_volume_removal"

    def check(self, model: ObservationModel) -> None:
        """See :meth:`Acquisition.check`."""
        _require_epsilon(
            model, "authors_code_skip_volume_removal (the authors' code's skip objective)"
        )

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 6

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        table = answer_table(model, hypotheses[:, None, :], delta_phi[None, :, :], xp)
        z = xp.exp(table.log_choice)  # (H, Q, 2)
        p = xp.exp(table.log_feature)  # (H, Q, C, d)
        num_features = p.shape[-1]
        centre = 1.0 / num_features
        inside = (p > centre - model.epsilon) & (p <= centre + model.epsilon)
        delta = xp.broadcast_to(xp.all(inside, axis=-1), z.shape).astype(z.dtype)  # (H, Q, 2)
        kept = 1.0 - delta
        return xp.concatenate([delta * z, kept * z, kept * (num_features - z)], axis=-1)

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`."""
        skipped = expected[..., 0] * expected[..., 1]
        return skipped + xp.sum(expected[..., 2:4] * expected[..., 4:6], axis=-1)


@dataclass(frozen=True)
class InformationGain(Acquisition):
    r"""Mutual information between the answer and theta.

    .. math::

        I(a; \theta) = H\bigl(\bar p\bigr) - \mathbb{E}_{\theta \sim b}\,
        H\bigl(P(\cdot \mid \theta, q)\bigr),
        \qquad H(p) = -\sum_a p_a \log p_a .

    The answers are the model's full answer distribution (eq. 3 or 5). For a rich model with
    ``epsilon``, "I don't know" is an answer of its own: ``P(c, f) (1 - S_c)`` and
    ``P(c, skip) = P(c) S_c`` (eq. 8). Moments: each answer's probability and the
    hypothesis' own answer entropy, shape ``(num_hypotheses, num_queries, num_answers + 1)``;
    scores ``(..., num_queries)``, in nats, between 0 and ``log(num_answers)``.

    Examples:
        Query 0 splits two equally likely hypotheses perfectly: one bit, ``log 2`` nats.

        >>> import math
        >>> import numpy as np
        >>> from richpref.learning import InformationGain, ObservationModel, score_queries
        >>> hypotheses = np.array([[1.0, 0.0], [0.0, 1.0]])
        >>> pool = np.array([[1.0, -1.0], [1.0, 1.0]])
        >>> model = ObservationModel("comparison", beta_c=math.inf)
        >>> score_queries(InformationGain(), model, hypotheses, pool, np.array([0.5, 0.5]))
        array([0.69314718, 0.        ])

    References:
        Houlsby et al., *Bayesian Active Learning for Classification and Preference
        Learning*, 2011; an alternative to the paper's eq. 7 (Basu et al., HRI 2018).
    """

    name: ClassVar[str] = "information_gain"

    def _num_answers(self, model: ObservationModel, num_features: int) -> int:
        extra = 2 if model.epsilon is not None else 0
        return 2 * model.num_answer_features(num_features) + extra

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return self._num_answers(model, num_features) + 1

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        p, skip = answer_probabilities(model, hypotheses, delta_phi, xp)  # (H,Q,2,F), (H,Q,2)
        if skip is not None:
            answers = xp.concatenate(
                [_flat((1.0 - skip)[..., None] * p), skip * p.sum(axis=-1)], axis=-1
            )
        else:
            answers = _flat(p)
        own_entropy = _entropy_terms(answers, xp).sum(axis=-1, keepdims=True)
        return xp.concatenate([answers, own_entropy], axis=-1)

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`."""
        return _entropy_terms(expected[..., :-1], xp).sum(axis=-1) - expected[..., -1]

    def pair_terms(self, model, hypotheses_t, delta_phi, xp=np):
        """See :meth:`Acquisition.pair_terms`: the answers, then each hypothesis' own entropy.

        Rich: ``H(c) + sum_c P(c) H(f | c)`` (the chain rule), with one logarithm per pair
        where the feature score does not depend on the choice.
        """
        terms, choice, softmaxes = fused.answer_terms(model, hypotheses_t, delta_phi, xp)
        if not softmaxes:
            own = choice.entropy()
        elif len(softmaxes) == 1:
            own = choice.entropy_with(softmaxes[0])
        else:
            soft_a, soft_b = softmaxes
            own = choice.entropy() + choice.p_a * soft_a.entropy() + choice.p_b * soft_b.entropy()
        return [*terms, (own, None)]


@dataclass(frozen=True)
class Disagreement(Acquisition):
    r"""The disagreement part of expected volume removed (eq. 7): an ablation objective.

    Eq. 7 as implemented, ``sum_a p̄_a (1 - p̄_a)``, splits exactly into the answer noise within
    hypotheses and the disagreement between them,

    .. math::

        \sum_a \bar p_a (1 - \bar p_a)
        = \underbrace{\mathbb{E}_{\theta \sim b}\Bigl[1 - \sum_a P(a \mid \theta, q)^2\Bigr]}
          _{\text{noise}}
        + \underbrace{\sum_a \mathrm{Var}_{\theta \sim b}\, P(a \mid \theta, q)}
          _{\text{disagreement}},

    and only the second is informative about theta: it is zero for a point-mass belief, while
    the noise part rewards queries every hypothesis answers at random. This objective is the
    disagreement part alone, ``sum_a (E_b[P(a | theta, q)^2] - p̄_a^2)``, over the same answers
    as :class:`VolumeRemoval` (skips ignored). Moments: ``P(a | theta, q)`` and ``sum_a P(a |
    theta, q)^2``, shape ``(num_hypotheses, num_queries, 2 F + 1)`` with ``F = 1`` for
    comparison and ``num_features`` for rich models; scores ``(..., num_queries)``, in
    ``[0, 1 - 1 / num_answers]``. :func:`richpref.learning.anatomy.objective_anatomy` gives
    both parts.

    Examples:
        Query 1 is a tie for both hypotheses: volume removal scores it as high as query 0,
        which splits them; its disagreement is 0.

        >>> import math
        >>> import numpy as np
        >>> from richpref.learning import Disagreement, ObservationModel, score_queries
        >>> hypotheses = np.array([[1.0, 0.0], [-1.0, 0.0]])
        >>> pool = np.array([[1.0, 0.3], [0.0, 1.0]])
        >>> model = ObservationModel("comparison", beta_c=math.inf)
        >>> belief = np.array([0.5, 0.5])
        >>> score_queries("volume_removal", model, hypotheses, pool, belief)
        array([0.5, 0.5])
        >>> score_queries(Disagreement(), model, hypotheses, pool, belief)
        array([0.5, 0. ])

    References:
        Basu, Singhal & Dragan, *Learning from Richer Human Guidance*, HRI 2018, eq. 7 (the
        objective it ablates); the variance decomposition of the Brier score (Murphy, 1973).
    """

    name: ClassVar[str] = "disagreement"

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 2 * model.num_answer_features(num_features) + 1

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        p = _flat(answer_probabilities(model, hypotheses, delta_phi, xp)[0])
        return xp.concatenate([p, xp.sum(p * p, axis=-1, keepdims=True)], axis=-1)

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`."""
        p_bar = expected[..., :-1]
        return expected[..., -1] - xp.sum(p_bar * p_bar, axis=-1)

    def pair_terms(self, model, hypotheses_t, delta_phi, xp=np):
        """See :meth:`Acquisition.pair_terms`: the answers, then ``sum_a P(a | theta)^2``."""
        terms, choice, softmaxes = fused.answer_terms(model, hypotheses_t, delta_phi, xp)
        squares_a, squares_b = choice.p_a * choice.p_a, choice.p_b * choice.p_b
        if not softmaxes:
            square = squares_a + squares_b
        elif len(softmaxes) == 1:
            square = (squares_a + squares_b) * softmaxes[0].square_sum()
        else:
            soft_a, soft_b = softmaxes
            square = squares_a * soft_a.square_sum() + squares_b * soft_b.square_sum()
        return [*terms, (square, None)]


@dataclass(frozen=True)
class RandomSelection(Acquisition):
    r"""Uniformly random selection among the queries a run has not been asked.

    .. math::

        q \sim \mathrm{Uniform}\{q : q \text{ not yet asked}\}

    It needs no moments (``K = 0``) and scores every query 0; a
    :class:`~richpref.learning.Learner` draws with each run's own random stream (its
    ``seed``), so a run's queries do not depend on the batch it is in.

    Examples:
        >>> import numpy as np
        >>> from richpref.learning import Learner, ObservationModel
        >>> hypotheses = np.array([[1.0, 0.0], [0.0, 1.0]])
        >>> pool = np.arange(10.0).reshape(5, 2)
        >>> model = ObservationModel("comparison", beta_c=1.0)
        >>> learner = Learner(hypotheses, pool, model, "random", seed=0)
        >>> learner.select() == Learner(hypotheses, pool, model, "random", seed=0).select()
        True

    References:
        The paper's random-selection baseline arm; Basu et al., HRI 2018, Section 5.
    """

    name: ClassVar[str] = "random"
    uses_scores: ClassVar[bool] = False

    def num_moments(self, model: ObservationModel, num_features: int) -> int:
        """See :meth:`Acquisition.num_moments`."""
        return 0

    def moments(self, model, hypotheses, delta_phi, xp=np):
        """See :meth:`Acquisition.moments`."""
        return xp.zeros((hypotheses.shape[0], delta_phi.shape[0], 0))

    def score(self, model, expected, xp=np):
        """See :meth:`Acquisition.score`."""
        return xp.zeros(expected.shape[:-1])


AcquisitionName = Literal[
    "volume_removal",
    "skip_volume_removal",
    "information_gain",
    "random",
    "disagreement",
    "authors_code_skip_volume_removal",
]
"""The objectives' names: the keys of :data:`ACQUISITIONS` (a test keeps them equal)."""

ACQUISITIONS: dict[str, type[Acquisition]] = {
    cls.name: cls
    for cls in (
        VolumeRemoval,
        SkipAwareVolumeRemoval,
        InformationGain,
        RandomSelection,
        Disagreement,
        AuthorsCodeSkipVolumeRemoval,
    )
}


def get_acquisition(acquisition: str | Acquisition) -> Acquisition:
    """Looks up an acquisition by name (a key of :data:`ACQUISITIONS`).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    if isinstance(acquisition, Acquisition):
        return acquisition
    try:
        return ACQUISITIONS[acquisition]()
    except (KeyError, TypeError):
        known = ", ".join(ACQUISITIONS)
        raise ValueError(f"unknown acquisition {acquisition!r}; choose one of: {known}.") from None


def score_queries(
    acquisition: str | Acquisition,
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    belief_probs: np.ndarray,
    xp=np,
) -> np.ndarray:
    """Scores every query for every belief, directly (no caching; float64 with NumPy).

    With ``xp=jax.numpy`` the same code is traced by JAX (float32 unless x64 is enabled), a
    differentiable function of ``delta_phi`` for finite betas: query synthesis
    (:mod:`richpref.driving.synthesis`) ascends its gradient. An oracle's objective (infinite
    betas) is piecewise constant in ``delta_phi``: its gradient is zero almost everywhere.

    Args:
        acquisition: an :class:`Acquisition` or its name.
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        belief_probs: shape ``(..., num_hypotheses)``.
        xp: the array module (``numpy``, or ``jax.numpy`` to trace or differentiate).

    Returns:
        Shape ``(..., num_queries)``; higher is better.
    """
    acquisition = get_acquisition(acquisition)
    acquisition.check(model)
    moments = acquisition.moments(model, hypotheses, delta_phi, xp)
    expected = xp.einsum("...h,hqk->...qk", belief_probs, moments)
    return acquisition.score(model, expected, xp)
