"""Exact Bayesian belief over a finite hypothesis set, kept in log space (paper eq. 2).

A belief is a float64 array of normalised log probabilities of shape
``(..., num_hypotheses)`` (``logsumexp`` over the last axis is 0); a leading batch axis
``num_runs`` holds many independent runs. Eliminated hypotheses (an oracle model) hold
``-inf``. Normalising after every update keeps the numbers in range however many answers come
in, with any beta. :func:`replay` rebuilds a belief from stored answers, the one code path
for a learner's updates and for analyses of recorded runs.

A learner's whole state over a finite hypothesis set is a :class:`BeliefState` (its belief
and the pool queries it asked), made by :func:`init_state` and advanced by :func:`observe`:
pure functions of data, as optax keeps an optimiser's state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from richpref.errors import ImpossibleObservationError
from richpref.learning._math import logsumexp
from richpref.learning._validation import check_indices
from richpref.learning.observation import (
    ObservationModel,
    check_answers,
    observation_log_likelihood,
)

# ImpossibleObservationError: defined in richpref.errors (the one error root), re-exported here.


def uniform(num_hypotheses: int, num_runs: int | None = None) -> np.ndarray:
    """The uniform prior.

    Args:
        num_hypotheses: size of the hypothesis set.
        num_runs: if given, a batch of that many identical beliefs.

    Returns:
        Shape ``(num_hypotheses,)`` or ``(num_runs, num_hypotheses)``.
    """
    shape = (num_hypotheses,) if num_runs is None else (num_runs, num_hypotheses)
    return np.full(shape, -np.log(num_hypotheses))


def from_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """A log belief from (unnormalised) non-negative weights of shape ``(..., num_hypotheses)``.

    Raises:
        ValueError: if a weight is negative or not finite, or a row sums to zero.
    """
    probabilities = np.asarray(probabilities, dtype=np.float64)
    if not np.all(np.isfinite(probabilities)) or np.any(probabilities < 0):
        raise ValueError("prior weights must be finite and non-negative.")
    if np.any(probabilities.sum(axis=-1) <= 0):
        raise ValueError("prior weights must not all be zero.")
    with np.errstate(divide="ignore"):
        return normalize(np.log(probabilities))


def initial(num_hypotheses: int, num_runs: int, prior: np.ndarray | None = None) -> np.ndarray:
    """The log belief a batch of runs starts from: uniform, or a given prior.

    Args:
        num_hypotheses: ``H``.
        num_runs: ``R``.
        prior: probabilities, shape ``(H,)`` (every run) or ``(R, H)``; None for uniform.

    Returns:
        Shape ``(R, H)``, normalised.

    Raises:
        ValueError: for a prior of another shape.
    """
    if prior is None:
        return uniform(num_hypotheses, num_runs)
    prior = np.asarray(prior, dtype=np.float64)
    if prior.shape not in ((num_hypotheses,), (num_runs, num_hypotheses)):
        raise ValueError(
            f"prior must have shape ({num_hypotheses},) or ({num_runs}, {num_hypotheses}), "
            f"got {prior.shape}."
        )
    return from_probabilities(np.broadcast_to(prior, (num_runs, num_hypotheses)))


def normalize(log_weights: np.ndarray) -> np.ndarray:
    """Normalises log weights of shape ``(..., num_hypotheses)`` so each row sums to one.

    Raises:
        ImpossibleObservationError: if a row has no finite entry.
    """
    total = logsumexp(log_weights, axis=-1, keepdims=True)
    if not np.all(np.isfinite(total)):
        rows = np.argwhere(~np.isfinite(total[..., 0]))
        raise ImpossibleObservationError(
            "every hypothesis has zero probability"
            + (f" in run {tuple(rows[0].tolist())}" if rows.size else "")
            + ": the answers contradict the observation model (for instance a noisy user "
            "answering a learner that models an oracle, beta = inf). Use a finite beta."
        )
    return log_weights - total


def update(log_belief: np.ndarray, log_likelihood: np.ndarray) -> np.ndarray:
    """Bayes' rule, eq. 2: b'(theta) ∝ b(theta) P(a | theta, q), in log space.

    Args:
        log_belief: shape ``(..., num_hypotheses)``.
        log_likelihood: log P(a | theta, q), same shape.

    Returns:
        The normalised posterior, same shape.
    """
    with np.errstate(invalid="ignore"):
        return normalize(log_belief + log_likelihood)


def replay(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    queries: np.ndarray,
    choices: np.ndarray,
    features: np.ndarray,
    log_prior: np.ndarray | None = None,
) -> np.ndarray:
    """The belief after answers, eq. 2 applied answer by answer and normalised after each.

    Args:
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: the pool, shape ``(num_queries, num_features)``.
        queries: pool indices of the answered queries in order, shape ``(num_answers,)`` for
            one run or ``(num_runs, num_answers)``.
        choices: :data:`~richpref.learning.observation.CHOICE_A` (0) or ``CHOICE_B`` (1),
            same shape.
        features: feature indices or
            :data:`~richpref.learning.observation.NO_FEATURE` (-1), same shape.
        log_prior: a normalised log belief, shape ``(num_hypotheses,)`` or ``(num_runs,
            num_hypotheses)``; uniform by default.

    Returns:
        The log belief, shape ``(num_hypotheses,)`` or ``(num_runs, num_hypotheses)`` as
        ``queries``; a run's belief does not depend on the other runs of the batch.

    Raises:
        ValueError: for answers of the wrong shape or range.
        ImpossibleObservationError: if an answer has zero likelihood under every hypothesis
            still in the belief (possible only with beta = inf).

    Example:
        >>> import numpy as np
        >>> from richpref.learning import ObservationModel, belief
        >>> hypotheses = np.array([[1.0, 0.0], [0.0, 1.0]])
        >>> pool = np.array([[1.0, -1.0]])
        >>> model = ObservationModel("comparison", beta_c=1.0)
        >>> np.exp(belief.replay(model, hypotheses, pool, [0, 0], [0, 0], [-1, -1])).round(4)
        array([0.8808, 0.1192])
    """
    queries = np.asarray(queries)
    if queries.ndim not in (1, 2):
        raise ValueError(
            f"queries must be (num_answers,) or (num_runs, num_answers), not {queries.shape}."
        )
    queries = check_indices("queries", queries, delta_phi.shape[0], queries.shape)
    choices, features = check_answers(model, choices, features, hypotheses.shape[1], queries.shape)
    runs = [np.atleast_2d(a) for a in (queries, choices, features)]  # (num_runs, num_answers)
    log_belief = uniform(hypotheses.shape[0]) if log_prior is None else log_prior
    log_belief = np.array(np.broadcast_to(log_belief, (runs[0].shape[0], hypotheses.shape[0])))
    for step, choice, feature in zip(*(a.T for a in runs), strict=True):
        log_likelihood = observation_log_likelihood(
            model, hypotheses, delta_phi[step], choice, feature
        )
        log_belief = update(log_belief, log_likelihood)
    return log_belief if queries.ndim == 2 else log_belief[0]


def probabilities(log_belief: np.ndarray) -> np.ndarray:
    """The belief as probabilities, same shape ``(..., num_hypotheses)``."""
    return np.exp(log_belief)


def map_index(log_belief: np.ndarray) -> np.ndarray:
    """Index of the most probable hypothesis (the first among ties), shape ``(...)``."""
    return np.argmax(log_belief, axis=-1)


def mean(log_belief: np.ndarray, hypotheses: np.ndarray) -> np.ndarray:
    """Posterior mean weight vector E_b[theta], shape ``(..., num_features)`` (not unit norm)."""
    return probabilities(log_belief) @ hypotheses


def entropy(log_belief: np.ndarray) -> np.ndarray:
    """Shannon entropy of the belief in nats, shape ``(...)``."""
    p = probabilities(log_belief)
    return -np.sum(np.where(p > 0, p * np.where(p > 0, log_belief, 0.0), 0.0), axis=-1)


def effective_sample_size(log_belief: np.ndarray) -> np.ndarray:
    """Effective number of hypotheses ``1 / sum_theta b(theta)^2``, shape ``(...)``."""
    return 1.0 / np.sum(probabilities(log_belief) ** 2, axis=-1)


# ----------------------------------------------------------- a learner's state, as data


class BeliefState(NamedTuple):
    """What an exact learner knows after its answers: its belief and the pool queries asked.

    The state of every learner over a finite hypothesis set (the pool learner, a synthesising
    one, the study's synthesis belief), kept as data in optax's shape: :func:`init_state`
    makes it and :func:`observe` returns the next one, without mutating its argument; the
    learner classes are thin shells that hold one and add selection.

    Attributes:
        log_belief: normalised log probabilities, ``(num_runs, num_hypotheses)``.
        asked: which pool queries each run has asked, ``(num_runs, num_queries)`` booleans.
        num_observed: answers observed in each run.
    """

    log_belief: np.ndarray
    asked: np.ndarray
    num_observed: int = 0

    @property
    def num_runs(self) -> int:
        """``R``."""
        return self.log_belief.shape[0]

    @property
    def probabilities(self) -> np.ndarray:
        """The belief as probabilities, ``(num_runs, num_hypotheses)``."""
        return probabilities(self.log_belief)


def init_state(
    num_hypotheses: int, num_queries: int, num_runs: int = 1, prior: np.ndarray | None = None
) -> BeliefState:
    """The state before any answer: the prior (:func:`initial`) and no query asked.

    Args:
        num_hypotheses: ``H``.
        num_queries: ``Q``, the size of the pool whose asked queries are tracked.
        num_runs: ``R``.
        prior: probabilities, shape ``(H,)`` or ``(R, H)``; None for uniform.

    Returns:
        A state with ``log_belief`` ``(R, H)`` and ``asked`` ``(R, Q)`` all False.
    """
    return BeliefState(
        initial(num_hypotheses, num_runs, prior), np.zeros((num_runs, num_queries), dtype=bool)
    )


def observe(
    state: BeliefState,
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    queries: np.ndarray,
    choices: np.ndarray,
    features: np.ndarray,
    *,
    asked: np.ndarray | None = None,
) -> BeliefState:
    """The state after one answer in each run (eq. 2, by :func:`replay`).

    Args:
        state: the state before.
        model: the learner's observation model.
        hypotheses: ``(H, d)``.
        delta_phi: the answered queries' differences are ``delta_phi[queries]``, ``(n, d)``
            (the pool, or the stacked differences of queries outside it).
        queries: each run's answered query, an index into ``delta_phi``, ``(R,)``.
        choices: each run's choice, ``(R,)``.
        features: each run's feature index or ``NO_FEATURE``, ``(R,)``.
        asked: each run's pool query to mark as asked, ``(R,)``, -1 for none (a query from
            outside the pool); by default ``queries``.

    Returns:
        The new state; ``state`` is unchanged.

    Raises:
        ValueError: for answers of the wrong shape or range.
        ImpossibleObservationError: if an answer has zero likelihood under every hypothesis
            still in the belief; nothing is returned, so the caller's state stands.
    """
    queries = np.asarray(queries)
    log_belief = replay(
        model,
        hypotheses,
        delta_phi,
        queries[:, None],
        np.asarray(choices)[:, None],
        np.asarray(features)[:, None],
        log_prior=state.log_belief,
    )
    marks = queries if asked is None else np.asarray(asked)
    runs = np.flatnonzero(marks >= 0)
    was_asked = state.asked.copy()
    was_asked[runs, marks[runs]] = True
    return BeliefState(log_belief, was_asked, state.num_observed + 1)
