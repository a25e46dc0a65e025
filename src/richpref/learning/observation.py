"""Observation models: how a noisily rational user answers a query (paper eqs. 3, 4, 5, 8).

A query is summarised by its feature difference ``delta_phi = Phi(A) - Phi(B)``. An answer is a
pair ``(choice, feature)``: ``choice`` is :data:`CHOICE_A` or :data:`CHOICE_B`, ``feature`` is the
index of the feature most responsible for the preference, or :data:`NO_FEATURE` when none was
given (a comparison-only query, or "I don't know").

One kernel, :func:`answer_table`, computes the log-likelihood of every answer and the skip mask;
everything else is derived from it: the selection moments (:func:`answer_probabilities`), the
belief-update factors (:func:`observation_log_likelihood`) and simulated answers
(:func:`sample_answer`). ``beta = math.inf`` is the noise-free oracle, computed exactly: the
likelihood is the indicator of the maximiser, with ties (within :data:`TIE_TOL`) split evenly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple, get_args

import numpy as np

from richpref.learning._math import as_float, errstate, log_expit, logsumexp
from richpref.learning._validation import check_beta, check_literal, check_number

CHOICE_A = 0
CHOICE_B = 1
NO_FEATURE = -1
TIE_TOL = 1e-12
"""Two rewards (or feature scores) closer than this are a tie for an oracle (beta = inf)."""

QueryKind = Literal["comparison", "rich"]
FeatureScore = Literal["magnitude", "paper", "signed"]
QUERY_KINDS: tuple[str, ...] = get_args(QueryKind)
FEATURE_SCORES: tuple[str, ...] = get_args(FeatureScore)


@dataclass(frozen=True)
class ObservationModel:
    """A model of how a user answers queries; used both by learners and by simulated users.

    Attributes:
        query: the kind of query, ``"comparison"`` (which trajectory is preferred, eq. 3) or
            ``"rich"`` (comparison and most responsible feature, eq. 5).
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
        skip_likelihood: whether the belief update uses the skip itself as evidence (needs
            an ``epsilon``; off by default). The paper updates an "I don't know" with
            P(c | theta, q) alone, as if the feature question had not been asked; with this
            option the update multiplies in eq. 8's P(skip | theta, q, c), an indicator: an
            "I don't know" keeps only the hypotheses that would have skipped, and a named
            feature only those that would not. A learner whose epsilon differs from the
            user's can then lose the true theta for good (its probability becomes exactly 0).
            Selection (eqs. 7 and 10) and simulated answers do not change.
        skip_lapse: with ``skip_likelihood``, the probability that a user breaks eq. 8's
            rule (skips when it says answer, or answers when it says skip), in [0, 0.5): the
            indicator becomes ``lapse + (1 - 2 lapse) * indicator``. 0 (the default) is eq. 8
            exactly; a small lapse (say 1e-6) keeps a belief whose every hypothesis
            contradicts a skip from collapsing (the answer then moves nothing), while a
            hypothesis that contradicts it still loses a factor of ``1 / lapse``.

    Raises:
        ValueError: for a setting out of range, naming the valid values.
    """

    query: QueryKind = "rich"
    beta_c: float = 1.0
    beta_f: float = 1.0
    feature_score: FeatureScore = "magnitude"
    epsilon: float | None = None
    skip_likelihood: bool = False
    skip_lapse: float = 0.0

    def __post_init__(self) -> None:
        check_literal("query", self.query, QUERY_KINDS)
        object.__setattr__(self, "beta_c", check_beta("beta_c", self.beta_c))
        object.__setattr__(self, "beta_f", check_beta("beta_f", self.beta_f))
        check_literal("feature_score", self.feature_score, FEATURE_SCORES)
        if self.epsilon is not None:
            epsilon = check_number("epsilon", self.epsilon, "a number in [0, 1] or None")
            if not 0.0 <= epsilon <= 1.0:
                raise ValueError(f"epsilon must be in [0, 1] or None, got {self.epsilon}.")
            if self.query == "comparison":
                raise ValueError(
                    "epsilon (skipping the feature answer) only applies to rich queries; "
                    "set query='rich' or epsilon=None."
                )
            object.__setattr__(self, "epsilon", epsilon)
        if not isinstance(self.skip_likelihood, bool | np.bool_):
            raise TypeError(f"skip_likelihood must be True or False, got {self.skip_likelihood!r}.")
        object.__setattr__(self, "skip_likelihood", bool(self.skip_likelihood))
        lapse = check_number("skip_lapse", self.skip_lapse, "a number in [0, 0.5)")
        if not 0.0 <= lapse < 0.5:
            raise ValueError(f"skip_lapse must be in [0, 0.5), got {self.skip_lapse!r}.")
        if lapse and not self.skip_likelihood:
            raise ValueError("skip_lapse applies only with skip_likelihood=True.")
        object.__setattr__(self, "skip_lapse", lapse)
        if self.skip_likelihood and self.epsilon is None:
            raise ValueError(
                "skip_likelihood=True uses eq. 8's skip rule as evidence and needs its "
                "threshold: give epsilon=... (a rich model), or set skip_likelihood=False."
            )

    @property
    def is_rich(self) -> bool:
        """Whether the feature is asked."""
        return self.query == "rich"

    def num_answer_features(self, num_features: int) -> int:
        """Size of the feature axis of this model's answer tables (1 when not asked)."""
        return num_features if self.is_rich else 1


# ---------------------------------------------------------------- the pieces: eqs. 3 and 4


def utility_differences(theta: np.ndarray, delta_phi: np.ndarray, xp=np) -> np.ndarray:
    """Reward differences ``theta . delta_phi``, broadcast over the leading axes.

    Summed feature by feature, not by a matrix product: BLAS rounds a product differently for
    different batch sizes, and a run's likelihood must not depend on the batch it is in.

    Args:
        theta: shape ``(..., num_features)``.
        delta_phi: shape ``(..., num_features)``, broadcastable against ``theta``.
        xp: the array module (``numpy``, or ``jax.numpy`` when traced).

    Returns:
        The broadcast leading shape ``(...)``.
    """
    shape = np.broadcast_shapes(theta.shape[:-1], delta_phi.shape[:-1])
    utility = np.zeros(shape) if xp is np else xp.zeros(shape, theta.dtype)
    for i in range(theta.shape[-1]):
        utility += theta[..., i] * delta_phi[..., i]
    return utility


def comparison_log_probabilities(utility_diff: np.ndarray, beta_c: float, xp=np) -> np.ndarray:
    """Log P(c | theta, q) for both choices, eq. 3: P(c = A) = sigmoid(beta_c theta . delta_phi).

    Args:
        utility_diff: ``theta . delta_phi``, any shape ``(...)``.
        beta_c: rationality in [0, inf]; ``inf`` gives indicators with ties split evenly.
        xp: the array module (``numpy``, or ``jax.numpy`` when traced).

    Returns:
        Shape ``(..., 2)``: ``[..., CHOICE_A]`` and ``[..., CHOICE_B]``.
    """
    z = as_float(utility_diff, xp)
    if math.isinf(beta_c):
        log_half = math.log(0.5)
        log_a = xp.where(z > TIE_TOL, 0.0, xp.where(z < -TIE_TOL, -np.inf, log_half))
        log_b = xp.where(z < -TIE_TOL, 0.0, xp.where(z > TIE_TOL, -np.inf, log_half))
    else:
        log_a = log_expit(beta_c * z, xp)
        log_b = log_expit(-beta_c * z, xp)
    return xp.stack([log_a, log_b], axis=-1)


def feature_scores(
    theta: np.ndarray, delta_phi: np.ndarray, kind: FeatureScore = "magnitude", xp=np
) -> np.ndarray:
    """The scores g_i(theta, q) of eq. 4, broadcast over the leading axes.

    Args:
        theta: shape ``(..., num_features)``.
        delta_phi: shape ``(..., num_features)``, broadcastable against ``theta``.
        kind: ``"magnitude"``, ``"paper"`` or ``"signed"`` (see :class:`ObservationModel`).
        xp: the array module (``numpy``, or ``jax.numpy`` when traced).

    Returns:
        Shape ``(..., C, num_features)``: the choice axis has ``C = 2`` entries (A, B) for
        ``"signed"``, whose score depends on the choice, and ``C = 1`` (the same for both
        choices, to be broadcast) for the other kinds.

    Raises:
        ValueError: for an unknown ``kind``, listing the valid ones.
    """
    check_literal("feature_score", kind, FEATURE_SCORES)
    contribution = theta * delta_phi
    if kind == "magnitude":
        return xp.abs(contribution)[..., None, :]
    if kind == "paper":
        return (theta * xp.abs(delta_phi))[..., None, :]
    return xp.stack([contribution, -contribution], axis=-2)


def feature_log_probabilities(scores: np.ndarray, beta_f: float, xp=np) -> np.ndarray:
    """Log P(f | theta, q), eq. 4: a softmax of ``beta_f * scores`` over the feature axis.

    Args:
        scores: shape ``(..., num_features)``.
        beta_f: rationality in [0, inf]; ``inf`` is uniform over the maximisers (ties within
            :data:`TIE_TOL`).
        xp: the array module (``numpy``, or ``jax.numpy`` when traced).

    Returns:
        Shape ``(..., num_features)``, log probabilities that sum to one on the last axis.
    """
    scores = as_float(scores, xp)
    if math.isinf(beta_f):
        tied = scores >= scores.max(axis=-1, keepdims=True) - TIE_TOL
        counts = tied.sum(axis=-1, keepdims=True)
        with errstate(xp, divide="ignore"):
            return xp.where(tied, -xp.log(counts), -np.inf)
    logits = beta_f * scores
    return logits - logsumexp(logits, axis=-1, keepdims=True, xp=xp)


# ---------------------------------------------------------------- the kernel


class AnswerTable(NamedTuple):
    """Log-likelihood of every answer (eqs. 3-5) and the skip mask (eq. 8).

    The leading shape ``(...)`` is the broadcast of the leading shapes of ``theta`` and
    ``delta_phi`` given to :func:`answer_table`. ``C`` is 2 for the ``"signed"`` score and 1
    otherwise (broadcast over the choices); ``F`` is ``num_features`` for rich models and 1
    for comparison-only ones.

    Attributes:
        log_choice: log P(c | theta, q), eq. 3, shape ``(..., 2)``.
        log_feature: log P(f | theta, q, c), eq. 4, shape ``(..., C, F)``; zeros (a
            read-only broadcast) for comparison-only models, where no feature is asked.
        skip: eq. 8's indicator that the user says "I don't know", boolean of shape
            ``(..., C)``; ``None`` when the model has no ``epsilon``.
    """

    log_choice: np.ndarray
    log_feature: np.ndarray
    skip: np.ndarray | None

    @property
    def log_answer(self) -> np.ndarray:
        """Log P(c, f | theta, q) = log P(c) + log P(f | c), eq. 5, shape ``(..., 2, F)``."""
        return self.log_choice[..., None] + self.log_feature


def answer_table(
    model: ObservationModel, theta: np.ndarray, delta_phi: np.ndarray, xp=np
) -> AnswerTable:
    """The single likelihood kernel: every answer's log-likelihood and the skip mask.

    Args:
        model: the observation model.
        theta: weights, shape ``(..., num_features)`` (e.g. ``hypotheses[:, None, :]``).
        delta_phi: query differences, shape ``(..., num_features)``, broadcastable against
            ``theta`` (e.g. ``delta_phi[None, :, :]`` for a ``(num_hypotheses, num_queries)``
            table).
        xp: the array module: ``numpy`` (float64), or ``jax.numpy`` when the kernel is traced
            by ``jax.jit`` (float32; :class:`~richpref.learning.scoring.PoolScorer`'s
            streaming path).

    Returns:
        The :class:`AnswerTable`; ``logsumexp`` of ``log_answer`` over its last two axes is 0.
    """
    theta = as_float(theta, xp)
    delta_phi = as_float(delta_phi, xp)
    utility = utility_differences(theta, delta_phi, xp)
    log_choice = comparison_log_probabilities(utility, model.beta_c, xp)
    if not model.is_rich:
        zeros = xp.zeros((), log_choice.dtype)
        return AnswerTable(log_choice, xp.broadcast_to(zeros, (*log_choice.shape[:-1], 1, 1)), None)
    scores = feature_scores(theta, delta_phi, model.feature_score, xp)
    log_feature = feature_log_probabilities(scores, model.beta_f, xp)
    skip = None
    if model.epsilon is not None:
        deviation = xp.abs(xp.exp(log_feature) - 1.0 / log_feature.shape[-1])
        skip = xp.all(deviation <= model.epsilon, axis=-1)
    return AnswerTable(log_choice, log_feature, skip)


# ---------------------------------------------------------------- derived from the kernel


def answer_probabilities(
    model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray, xp=np
) -> tuple[np.ndarray, np.ndarray | None]:
    """P(c, f | theta, q) (eq. 3 or 5) and P(skip | theta, q, c) (eq. 8): the selection moments.

    Args:
        model: the observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        xp: the array module (see :func:`answer_table`).

    Returns:
        ``(probabilities, skip)``: shapes ``(num_hypotheses, num_queries, 2, F)`` and
        ``(num_hypotheses, num_queries, 2)`` of zeros and ones (``None`` unless the model has
        an ``epsilon``).
    """
    if xp is not np and model.epsilon is None and not _has_oracle(model):
        return _direct_probabilities(model, hypotheses[:, None, :], delta_phi[None, :, :], xp), None
    table = answer_table(model, hypotheses[:, None, :], delta_phi[None, :, :], xp)
    probabilities = xp.exp(table.log_choice)[..., None] * xp.exp(table.log_feature)
    if table.skip is None:
        return probabilities, None
    skip = xp.broadcast_to(table.skip, table.log_choice.shape)
    return probabilities, skip.astype(probabilities.dtype)


def _has_oracle(model: ObservationModel) -> bool:
    return math.isinf(model.beta_c) or (model.is_rich and math.isinf(model.beta_f))


def _direct_probabilities(model: ObservationModel, theta, delta_phi, xp) -> np.ndarray:
    """P(c, f | theta, q) of eqs. 3-5 formed in probability space, for float32 kernels.

    The same equations as :func:`answer_table`, whose log-space values lose ~``|log p|``
    ulps when exponentiated in float32 (3e-5 relative in information gain); here each choice's
    sigmoid is ``1 / (1 + exp(-z))`` (exact to an ulp at both ends, no NaN where ``exp``
    overflows) and the softmax is shifted by its maximum. Only for finite betas and traced
    modules (``jax.numpy``); the tests check it against the float64 kernel.

    Returns:
        Shape ``(..., 2, F)``.
    """
    utility = utility_differences(theta, delta_phi, xp) * model.beta_c
    p_choice = xp.stack([1.0 / (1.0 + xp.exp(-utility)), 1.0 / (1.0 + xp.exp(utility))], -1)
    if not model.is_rich:
        return p_choice[..., None]
    scores = feature_scores(theta, delta_phi, model.feature_score, xp)  # (..., C, F)
    if scores.shape[-2] == 1:  # the same for both choices: XLA fuses (..., F) far better
        scores = scores[..., 0, :]
    logits = model.beta_f * scores
    weights = xp.exp(logits - logits.max(axis=-1, keepdims=True))
    p_feature = weights / weights.sum(axis=-1, keepdims=True)
    if p_feature.ndim == p_choice.ndim:
        p_feature = p_feature[..., None, :]
    return p_choice[..., None] * p_feature


def observation_log_likelihood(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    choices: np.ndarray,
    features: np.ndarray,
) -> np.ndarray:
    """Log-likelihood of observed answers for every hypothesis: the factor of eq. 2.

    A missing feature (:data:`NO_FEATURE`: a comparison-only query or "I don't know") updates
    with P(c | theta, q) only, as the paper does for skips. With the model's
    ``skip_likelihood``, eq. 8's skip indicator multiplies in as well: log P(c | theta, q) +
    log P(skip | theta, q, c) for an "I don't know", log P(c, f | theta, q) + log P(no skip |
    theta, q, c) for a named feature (-inf where the indicator is 0, ``log(skip_lapse)`` with a
    lapse).

    Args:
        model: the observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: the asked queries' differences, shape ``(num_runs, num_features)``.
        choices: shape ``(num_runs,)``, each :data:`CHOICE_A` or :data:`CHOICE_B`.
        features: shape ``(num_runs,)``, each a feature index or :data:`NO_FEATURE`.

    Returns:
        Shape ``(num_runs, num_hypotheses)``.
    """
    table = answer_table(model, hypotheses[None, :, :], delta_phi[:, None, :])  # (R, H, ...)
    runs = np.arange(delta_phi.shape[0])
    log_choice = table.log_choice[runs, :, choices]  # (R, H)
    row = choices if table.log_feature.shape[-2] == 2 else 0
    log_feature = table.log_feature[runs, :, row, features]  # (R, H); garbage where skipped
    named = (features != NO_FEATURE)[:, None]
    log_likelihood = np.where(named, log_choice + log_feature, log_choice)
    if model.skip_likelihood:
        skips = table.skip[runs, :, row]  # (R, H): would theta say "I don't know"?
        consistent = np.where(named, ~skips, skips)
        lapse = model.skip_lapse
        with np.errstate(divide="ignore"):  # log(0) = -inf: eq. 8's indicator exactly
            log_rule = np.log1p(-lapse) if lapse else 0.0
            log_lapse = np.log(lapse)
        log_likelihood = log_likelihood + np.where(consistent, log_rule, log_lapse)
    return log_likelihood


def _draw(probabilities: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One index per row of ``probabilities`` ``(n, k)``, as ``rng.choice(k, p=row)`` draws it.

    The same uniform draws and the same cumulative sums as ``Generator.choice``, so that a
    batch of one gives exactly the answers of the unbatched call; shape ``(n,)``.
    """
    cdf = np.cumsum(probabilities / probabilities.sum(axis=-1, keepdims=True), axis=-1)
    cdf /= cdf[:, -1:]
    return (rng.random(cdf.shape[0])[:, None] >= cdf).sum(axis=-1)


def sample_answer(
    model: ObservationModel,
    theta: np.ndarray,
    delta_phi: np.ndarray,
    rng: np.random.Generator,
) -> tuple[int, int] | tuple[np.ndarray, np.ndarray]:
    """Draws answers from ``model`` for users with weights ``theta`` (simulated users).

    The choice is drawn from eq. 3; for rich queries the feature from eq. 4 (given the choice
    for the ``"signed"`` score), or :data:`NO_FEATURE` when the model has an ``epsilon`` and
    eq. 8 says the user skips. Oracle ties are broken uniformly at random. All choices are
    drawn first, then the features of the users who name one, in order.

    Args:
        model: the users' own observation model (beta_s, epsilon_s).
        theta: the users' weights, shape ``(num_features,)`` or ``(num_runs, num_features)``
            (any leading shape broadcastable against ``delta_phi``'s).
        delta_phi: the queries' differences, shape ``(num_features,)`` or ``(num_runs,
            num_features)``.
        rng: the source of randomness.

    Returns:
        ``(choice, feature)``: two ints for one user, else two int arrays of the broadcast
        leading shape, e.g. ``(num_runs,)``.
    """
    table = answer_table(model, theta, delta_phi)
    shape = table.log_choice.shape[:-1]
    log_choice = table.log_choice.reshape(-1, 2)
    choices = _draw(np.exp(log_choice), rng)
    features = np.full(choices.shape, NO_FEATURE, dtype=np.int64)
    if model.is_rich:
        num_c, num_f = table.log_feature.shape[-2:]
        rows = (np.arange(choices.size), choices if num_c == 2 else 0)
        log_feature = table.log_feature.reshape(-1, num_c, num_f)[rows]  # (n, num_features)
        named = (
            np.ones(choices.size, bool)
            if table.skip is None
            else ~table.skip.reshape(-1, num_c)[rows]
        )
        features[named] = _draw(np.exp(log_feature[named]), rng)
    if not shape:
        return int(choices[0]), int(features[0])
    return choices.reshape(shape), features.reshape(shape)


def check_answers(
    model: ObservationModel, choices: object, features: object, num_features: int, shape: tuple
) -> tuple[np.ndarray, np.ndarray]:
    """Validates answers and converts them to int arrays (``None`` features: NO_FEATURE).

    Args:
        model: the model the answers update; features are rejected for comparison queries.
        choices: :data:`CHOICE_A` (0) or :data:`CHOICE_B` (1) each, of shape ``shape``.
        features: feature indices in ``[0, num_features)``, ``None`` or :data:`NO_FEATURE`
            (-1) for none, of shape ``shape``; or ``None`` alone for no feature anywhere.
        num_features: the number of features.
        shape: the shape both must have, e.g. ``(num_runs,)``.

    Returns:
        ``(choices, features)``, int64 arrays of ``shape``.

    Raises:
        TypeError: for a choice or feature that is not a number (e.g. ``"A"``, a feature name).
        ValueError: for a wrong shape, a value out of range, or a feature answer to a
            comparison-only model.
    """
    choices = _answers("choice", "choice must be 0 (A) or 1 (B)", choices, shape, CHOICE_B)
    features = np.full(shape, None) if features is None else np.asarray(features, dtype=object)
    features = np.where(np.equal(features, None), NO_FEATURE, features)
    text = f"feature must be a feature index in [0, {num_features}) or None (no feature)"
    features = _answers("feature", text, features, shape, num_features - 1, low=NO_FEATURE)
    if not model.is_rich and np.any(features != NO_FEATURE):
        raise ValueError("the model asks comparison-only queries; feature must be None.")
    return choices, features


def _answers(name: str, text: str, value: object, shape: tuple, high: int, low: int = 0):
    """``value`` as an int64 array of ``shape`` with entries in ``[low, high]``, or an error."""
    values = np.asarray(value, dtype=object)
    for v in values.flat:
        if v is None or isinstance(v, str | bytes):
            hint = "" if v is None else " (answers are indices, not names)"
            raise TypeError(f"{text}, got {v!r}{hint}.")
    try:
        array = values.astype(np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{text}, got {value!r}.") from None
    if array.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {array.shape}.")
    bad = (array != np.round(array)) | (array < low) | (array > high)  # NaN: != is True
    if np.any(bad):
        raise ValueError(f"{text}; got {array[bad][0]:g}.")
    return array.astype(np.int64)
