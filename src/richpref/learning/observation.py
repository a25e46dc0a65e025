"""Observation models: how a noisily rational user answers a query (paper eqs. 3, 4, 5, 8).

A query is summarised by its feature difference ``delta_phi = Phi(A) - Phi(B)``. An answer is a
pair ``(choice, feature)``: ``choice`` is :data:`CHOICE_A` or :data:`CHOICE_B`, ``feature`` is the
index of the feature most responsible for the preference, or :data:`NO_FEATURE` when none was
given (a comparison-only query, or "I don't know").

Conventions used throughout:

* Answer tables have shape ``(..., 2, num_answer_features)``: axis ``-2`` is the choice, axis
  ``-1`` the feature (``num_answer_features = 1`` for comparison-only queries, where the feature
  is not asked, and ``num_features`` for rich queries).
* ``beta = math.inf`` is the noise-free oracle, computed exactly: the likelihood is the indicator
  of the maximiser, with ties (within :data:`TIE_TOL`) split evenly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.special import log_expit

from richpref.learning._math import logsumexp
from richpref.learning._validation import check_beta

CHOICE_A = 0
CHOICE_B = 1
NO_FEATURE = -1
TIE_TOL = 1e-12
"""Two rewards (or feature scores) closer than this are a tie for an oracle (beta = inf)."""

QueryType = Literal["comparison", "rich"]
FeatureScore = Literal["magnitude", "paper", "signed"]
FEATURE_SCORES: tuple[str, ...] = ("magnitude", "paper", "signed")


@dataclass(frozen=True)
class ObservationModel:
    """A model of how a user answers queries; used both by learners and by simulated users.

    Attributes:
        query: ``"comparison"`` (which trajectory is preferred, eq. 3) or ``"rich"``
            (comparison and most responsible feature, eq. 5).
        beta_c: rationality of comparison answers, in [0, inf]; ``math.inf`` is an oracle.
        beta_f: rationality of feature answers, in [0, inf]; ignored for comparison queries.
        feature_score: the score g_i(theta, delta_phi) inside the softmax of eq. 4:

            * ``"magnitude"``: ``|theta_i delta_phi_i|``, the magnitude of feature i's
              contribution (the authors' implementation; the default).
            * ``"paper"``: ``theta_i |delta_phi_i|``, eq. 4 as printed.
            * ``"signed"``: ``s_c theta_i delta_phi_i`` with ``s_A = +1``, ``s_B = -1``: the
              sign-consistent variant described after eq. 5, where the feature answer is
              conditioned on the choice and a feature is probable only if its weighted
              difference favours the chosen trajectory.
        epsilon: skip threshold of eq. 8, or ``None`` when skipping is not modelled. A user
            with an ``epsilon`` says "I don't know" when every P(f | theta, q) lies within
            ``epsilon`` of ``1 / num_features``; a learner with one can use the skip-aware
            objective (eq. 10).
    """

    query: QueryType = "rich"
    beta_c: float = 1.0
    beta_f: float = 1.0
    feature_score: FeatureScore = "magnitude"
    epsilon: float | None = None

    def __post_init__(self) -> None:
        if self.query not in ("comparison", "rich"):
            raise ValueError(f"query must be 'comparison' or 'rich', got {self.query!r}.")
        object.__setattr__(self, "beta_c", check_beta("beta_c", self.beta_c))
        object.__setattr__(self, "beta_f", check_beta("beta_f", self.beta_f))
        if self.feature_score not in FEATURE_SCORES:
            raise ValueError(
                f"feature_score must be one of {FEATURE_SCORES}, got {self.feature_score!r}."
            )
        if self.epsilon is not None:
            epsilon = float(self.epsilon)
            if not 0.0 <= epsilon <= 1.0:
                raise ValueError(f"epsilon must be in [0, 1] or None, got {self.epsilon}.")
            if self.query == "comparison":
                raise ValueError(
                    "epsilon (skipping the feature answer) only applies to rich queries; "
                    "set query='rich' or epsilon=None."
                )
            object.__setattr__(self, "epsilon", epsilon)

    @property
    def is_rich(self) -> bool:
        """Whether the feature is asked."""
        return self.query == "rich"

    def num_answer_features(self, num_features: int) -> int:
        """Size of the feature axis of this model's answer tables (1 when not asked)."""
        return num_features if self.is_rich else 1


def utility_differences(hypotheses: np.ndarray, delta_phi: np.ndarray) -> np.ndarray:
    """Reward differences ``theta . delta_phi`` for every hypothesis and query.

    Args:
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.

    Returns:
        Shape ``(num_hypotheses, num_queries)``.
    """
    return hypotheses @ delta_phi.T


def comparison_log_probabilities(utility_diff: np.ndarray, beta_c: float) -> np.ndarray:
    """Log P(c | theta, q) for both choices, eq. 3: P(c = A) = sigmoid(beta_c theta . delta_phi).

    Args:
        utility_diff: ``theta . delta_phi``, any shape ``(...)``.
        beta_c: rationality in [0, inf]; ``inf`` gives indicators with ties split evenly.

    Returns:
        Shape ``(..., 2)``: ``[..., CHOICE_A]`` and ``[..., CHOICE_B]``.
    """
    z = np.asarray(utility_diff, dtype=np.float64)
    if math.isinf(beta_c):
        log_half = math.log(0.5)
        log_a = np.where(z > TIE_TOL, 0.0, np.where(z < -TIE_TOL, -np.inf, log_half))
        log_b = np.where(z < -TIE_TOL, 0.0, np.where(z > TIE_TOL, -np.inf, log_half))
    else:
        log_a = log_expit(beta_c * z)
        log_b = log_expit(-beta_c * z)
    return np.stack([log_a, log_b], axis=-1)


def feature_scores(
    hypotheses: np.ndarray, delta_phi: np.ndarray, kind: FeatureScore = "magnitude"
) -> np.ndarray:
    """The scores g_i(theta, q) of eq. 4, for each choice.

    Args:
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        kind: ``"magnitude"``, ``"paper"`` or ``"signed"`` (see :class:`ObservationModel`).

    Returns:
        Shape ``(num_hypotheses, num_queries, 2, num_features)``; axis 2 is the choice, which
        matters only for ``"signed"`` (the other kinds are broadcast, read-only views).
    """
    scores = _compact_feature_scores(hypotheses, delta_phi, kind)
    return np.broadcast_to(scores, (*scores.shape[:2], 2, scores.shape[3]))


def _compact_feature_scores(hypotheses, delta_phi, kind):
    """:func:`feature_scores` with a choice axis of size 1 unless the score is ``"signed"``."""
    theta = hypotheses[:, None, :]
    if kind == "magnitude":
        return np.abs(theta * delta_phi[None, :, :])[:, :, None, :]
    if kind == "paper":
        return (theta * np.abs(delta_phi)[None, :, :])[:, :, None, :]
    if kind == "signed":
        contribution = theta * delta_phi[None, :, :]
        return np.stack([contribution, -contribution], axis=2)
    raise ValueError(f"feature score must be one of {FEATURE_SCORES}, got {kind!r}.")


def _feature_probabilities(scores: np.ndarray, beta_f: float) -> np.ndarray:
    """``exp`` of :func:`feature_log_probabilities`, computed directly (one ``exp``)."""
    if math.isinf(beta_f):
        tied = scores >= scores.max(axis=-1, keepdims=True) - TIE_TOL
        return tied / tied.sum(axis=-1, keepdims=True)
    weights = np.exp(beta_f * (scores - scores.max(axis=-1, keepdims=True)))
    return weights / weights.sum(axis=-1, keepdims=True)


def answer_probabilities(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    *,
    with_skip: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """P(c, f | theta, q) (eq. 3 or 5) and, optionally, P(skip | theta, q, c) (eq. 8).

    The same numbers as ``exp`` of :func:`answer_log_probabilities` and
    :func:`skip_probabilities`, computed in one pass for building selection tables.

    Args:
        model: the observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        with_skip: also return the skip indicator (needs ``model.epsilon``).

    Returns:
        ``(probabilities, skip)``: shapes ``(num_hypotheses, num_queries, 2, F)`` and
        ``(num_hypotheses, num_queries, 2)`` (``None`` unless ``with_skip``).
    """
    p_choice = np.exp(
        comparison_log_probabilities(utility_differences(hypotheses, delta_phi), model.beta_c)
    )
    if not model.is_rich:
        return p_choice[..., None], None
    p_feature = _feature_probabilities(
        _compact_feature_scores(hypotheses, delta_phi, model.feature_score), model.beta_f
    )
    skip = None
    if with_skip:
        if model.epsilon is None:
            raise ValueError("skip probabilities need a model with epsilon set.")
        deviation = np.abs(p_feature - 1.0 / p_feature.shape[-1])
        skip = np.all(deviation <= model.epsilon, axis=-1).astype(np.float64)
        skip = np.broadcast_to(skip, p_choice.shape)
    return p_choice[..., None] * p_feature, skip


def feature_log_probabilities(scores: np.ndarray, beta_f: float) -> np.ndarray:
    """Log P(f | theta, q), eq. 4: a softmax of ``beta_f * scores`` over the feature axis.

    Args:
        scores: shape ``(..., num_features)``.
        beta_f: rationality in [0, inf]; ``inf`` is uniform over the maximisers (ties within
            :data:`TIE_TOL`).

    Returns:
        Shape ``(..., num_features)``, log probabilities that sum to one on the last axis.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if math.isinf(beta_f):
        tied = scores >= scores.max(axis=-1, keepdims=True) - TIE_TOL
        counts = tied.sum(axis=-1, keepdims=True)
        with np.errstate(divide="ignore"):
            return np.where(tied, -np.log(counts), -np.inf)
    logits = beta_f * scores
    return logits - logsumexp(logits, axis=-1, keepdims=True)


def skip_indicator(feature_log_probs: np.ndarray, epsilon: float) -> np.ndarray:
    """P(skip | theta, q) of eq. 8: one when every P(f | theta, q) is within epsilon of 1/d.

    Args:
        feature_log_probs: shape ``(..., num_features)``.
        epsilon: the threshold.

    Returns:
        Boolean array of shape ``(...)``.
    """
    num_features = feature_log_probs.shape[-1]
    deviation = np.abs(np.exp(feature_log_probs) - 1.0 / num_features)
    return np.all(deviation <= epsilon, axis=-1)


def answer_log_probabilities(
    model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray
) -> np.ndarray:
    """Log P(c, f | theta, q) for every hypothesis, query and answer (eq. 3, or eq. 5 if rich).

    Skipping is not part of this table; see :func:`skip_probabilities`.

    Args:
        model: the observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.

    Returns:
        Shape ``(num_hypotheses, num_queries, 2, F)`` with ``F = 1`` for comparison queries
        and ``F = num_features`` for rich queries; ``logsumexp`` over the last two axes is 0.
    """
    log_choice = comparison_log_probabilities(
        utility_differences(hypotheses, delta_phi), model.beta_c
    )[..., None]
    if not model.is_rich:
        return log_choice
    log_feature = feature_log_probabilities(
        feature_scores(hypotheses, delta_phi, model.feature_score), model.beta_f
    )
    return log_choice + log_feature


def skip_probabilities(
    model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray
) -> np.ndarray:
    """P(skip | theta, q, c) of eq. 8 under ``model`` (which must have an ``epsilon``).

    Args:
        model: a rich model with ``epsilon`` set.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.

    Returns:
        Shape ``(num_hypotheses, num_queries, 2)`` of zeros and ones. It depends on the choice
        only for the ``"signed"`` feature score.
    """
    if model.epsilon is None:
        raise ValueError("skip probabilities need a model with epsilon set.")
    return np.array(answer_probabilities(model, hypotheses, delta_phi, with_skip=True)[1])


def observation_log_likelihood(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    choices: np.ndarray,
    features: np.ndarray,
) -> np.ndarray:
    """Log-likelihood of observed answers for every hypothesis: the factor of eq. 2.

    A missing feature (:data:`NO_FEATURE`: a comparison-only query or "I don't know") updates
    with P(c | theta, q) only, as the paper does for skips.

    Args:
        model: the observation model; ``model.query`` decides whether features may be given.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: the asked queries' differences, shape ``(num_runs, num_features)``.
        choices: shape ``(num_runs,)``, each :data:`CHOICE_A` or :data:`CHOICE_B`.
        features: shape ``(num_runs,)``, each a feature index or :data:`NO_FEATURE`.

    Returns:
        Shape ``(num_runs, num_hypotheses)``.
    """
    num_runs = delta_phi.shape[0]
    runs = np.arange(num_runs)
    # theta . delta_phi summed feature by feature, not as one matrix product: BLAS rounds a
    # product differently for different numbers of runs, and a run's belief must not depend
    # on the batch it is in (a batched learner equals separate ones, bit for bit).
    utility = np.zeros((num_runs, hypotheses.shape[0]))  # (num_runs, num_hypotheses)
    for i in range(hypotheses.shape[1]):
        utility += delta_phi[:, i, None] * hypotheses[None, :, i]
    log_choice = comparison_log_probabilities(utility, model.beta_c)  # (R, H, 2)
    log_lik = log_choice[runs, :, choices]
    answered = np.flatnonzero(features != NO_FEATURE)
    if answered.size:
        scores = feature_scores(hypotheses, delta_phi[answered], model.feature_score)
        scores = scores[:, np.arange(answered.size), choices[answered], :]  # (H, n, d)
        log_feature = feature_log_probabilities(scores, model.beta_f)
        picked = log_feature[:, np.arange(answered.size), features[answered]]  # (H, n)
        log_lik[answered] += picked.T
    return log_lik


def sample_answer(
    model: ObservationModel,
    theta: np.ndarray,
    delta_phi: np.ndarray,
    rng: np.random.Generator,
) -> tuple[int, int]:
    """Draws one answer from ``model`` for a user with weights ``theta`` (a simulated user).

    The choice is drawn from eq. 3; for rich queries the feature from eq. 4 (given the choice
    for the ``"signed"`` score), or :data:`NO_FEATURE` when the model has an ``epsilon`` and
    eq. 8 says the user skips. Oracle ties are broken uniformly at random.

    Args:
        model: the user's own observation model (beta_s, epsilon_s).
        theta: the user's weights, shape ``(num_features,)``.
        delta_phi: the query's difference, shape ``(num_features,)``.
        rng: the source of randomness.

    Returns:
        ``(choice, feature)``.
    """
    theta = np.asarray(theta, dtype=np.float64)[None, :]
    delta_phi = np.asarray(delta_phi, dtype=np.float64)[None, :]
    p_choice = np.exp(
        comparison_log_probabilities(float((theta @ delta_phi.T)[0, 0]), model.beta_c)
    )
    choice = int(rng.choice(2, p=p_choice / p_choice.sum()))
    if not model.is_rich:
        return choice, NO_FEATURE
    scores = feature_scores(theta, delta_phi, model.feature_score)[0, 0, choice]
    log_feature = feature_log_probabilities(scores, model.beta_f)
    if model.epsilon is not None and skip_indicator(log_feature, model.epsilon):
        return choice, NO_FEATURE
    p_feature = np.exp(log_feature)
    return choice, int(rng.choice(p_feature.size, p=p_feature / p_feature.sum()))
