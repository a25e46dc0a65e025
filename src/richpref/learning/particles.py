r"""A particle belief over reward weights on the unit sphere, for any number of features.

The exact belief (:mod:`richpref.learning.belief`) lives on a fixed grid of hypotheses, which
covers the sphere well only in a few dimensions; it stays the default and the reference. Here
the belief is ``num_particles`` weighted unit vectors ``theta_n`` with normalised log weights,
drawn uniformly on the sphere (the paper's uniform prior) and updated with each answer by
Bayes' rule (eq. 2) applied to the weights,

.. math::

    w_n' \propto w_n\, P(a \mid \theta_n, q).

When the weights degenerate, the effective sample size ``1 / sum_n w_n^2`` falling below
``resample_threshold * num_particles``, the particles are resampled systematically and then
rejuvenated by Metropolis–Hastings sweeps on the sphere that target the exact posterior of
every answer so far, under the uniform prior,

.. math::

    \log p(\theta \mid a_1, \dots, a_R) = \sum_{r=1}^R \log P(a_r \mid \theta, q_r) + C,

so the set keeps describing the posterior instead of collapsing onto a few points. Every
likelihood is :func:`~richpref.learning.observation.observation_log_likelihood`.

The math is pure functions of a :class:`ParticleBelief` (a NamedTuple) with explicit random
generators; :class:`~richpref.learning.particle_learner.ParticleLearner` is the active learner
over it, with :class:`~richpref.learning.Learner`'s unbatched API.

One piece above 500 lines: the state, its Bayes reweighting, resampling and the
Metropolis-Hastings moves are one algorithm, and each step's pure function keeps the
invariants the next one relies on (weights normalised in log space, particles unit, the
answer history the target of every move).

Example:
    >>> import numpy as np
    >>> from richpref.learning import ObservationModel, particles
    >>> model = ObservationModel("rich", beta_c=2.0, beta_f=2.0)
    >>> rng = np.random.default_rng(0)
    >>> state = particles.init(500, 3, rng=rng)  # 500 particles in R^3
    >>> state = particles.update(model, state, np.array([1.0, -1.0, 0.0]), 0, 0, rng=rng)
    >>> state.particles.shape, state.num_answers
    ((500, 3), 1)
    >>> bool(state.mean[0] > 0)  # the user preferred A, mostly because of feature 0
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from richpref.learning import belief as belief_lib
from richpref.learning._math import logsumexp
from richpref.learning._validation import (
    as_float_array,
    check_hypotheses,
)
from richpref.learning.belief import ImpossibleObservationError
from richpref.learning.metrics import CLOSE_THRESHOLD, close_mass, map_alignment
from richpref.learning.observation import (
    NO_FEATURE,
    ObservationModel,
    check_answers,
    observation_log_likelihood,
)

DEFAULT_NUM_PARTICLES = 2000
MIN_STEP_SIZE = 1e-4
MAX_STEP_SIZE = 4.0
"""Bounds of the adapted proposal scale; at 4 a proposal is nearly uniform on the sphere."""
MAX_STEP_FACTOR = 4.0
"""The proposal scale changes by at most this factor (or its inverse) between sweeps."""


@dataclass(frozen=True)
class ParticleConfig:
    """Settings of the particle filter.

    Attributes:
        resample_threshold: resample when the effective sample size falls below this fraction
            of ``num_particles``; in (0, 1].
        mh_steps: Metropolis–Hastings sweeps over all particles after each resampling (0:
            resampling only, no rejuvenation).
        step_size: the initial proposal scale ``sigma`` of ``normalise(theta + sigma z)``.
        target_acceptance: the acceptance rate the scale is adapted toward, in (0, 1).

    Raises:
        ValueError: for a setting out of range.
    """

    resample_threshold: float = 0.5
    mh_steps: int = 5
    step_size: float = 0.3
    target_acceptance: float = 0.3

    def __post_init__(self) -> None:
        if not 0.0 < self.resample_threshold <= 1.0:
            raise ValueError(
                f"resample_threshold must be in (0, 1], got {self.resample_threshold}."
            )
        if isinstance(self.mh_steps, bool) or int(self.mh_steps) != self.mh_steps:
            raise ValueError(f"mh_steps must be a non-negative integer, got {self.mh_steps!r}.")
        if self.mh_steps < 0:
            raise ValueError(f"mh_steps must be a non-negative integer, got {self.mh_steps!r}.")
        if not MIN_STEP_SIZE <= self.step_size <= MAX_STEP_SIZE:
            raise ValueError(
                f"step_size must be in [{MIN_STEP_SIZE}, {MAX_STEP_SIZE}], got {self.step_size}."
            )
        if not 0.0 < self.target_acceptance < 1.0:
            raise ValueError(f"target_acceptance must be in (0, 1), got {self.target_acceptance}.")


class AnswerHistory(NamedTuple):
    """The answers so far: their queries' differences and the answers.

    Attributes:
        delta_phi: shape ``(num_answers, num_features)``.
        choices: ``CHOICE_A`` (0) or ``CHOICE_B`` (1), shape ``(num_answers,)``.
        features: a feature index or ``NO_FEATURE`` (-1), shape ``(num_answers,)``.
    """

    delta_phi: np.ndarray
    choices: np.ndarray
    features: np.ndarray

    @classmethod
    def empty(cls, num_features: int) -> AnswerHistory:
        """No answers yet, for weights of ``num_features`` features."""
        none = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, num_features)), none, none.copy())

    def append(self, delta_phi: np.ndarray, choice: int, feature: int) -> AnswerHistory:
        """A new history with one answer more; ``delta_phi`` has shape ``(num_features,)``."""
        return AnswerHistory(
            np.concatenate([self.delta_phi, delta_phi[None, :]]),
            np.append(self.choices, np.int64(choice)),
            np.append(self.features, np.int64(feature)),
        )


class ParticleBelief(NamedTuple):
    """A weighted particle approximation of the belief over unit weight vectors.

    Attributes:
        particles: unit vectors, shape ``(num_particles, num_features)``.
        log_weights: normalised log weights (``logsumexp`` 0), shape ``(num_particles,)``;
            ``-inf`` for particles an oracle answer ruled out.
        log_posterior: each particle's unnormalised log posterior, the sum of the log
            likelihoods of every answer so far, shape ``(num_particles,)``.
        answers: the answers so far, which rejuvenation targets.
        step_size: the current (adapted) scale of the Metropolis–Hastings proposal.
        num_resamples: how many times the particles have been resampled.
    """

    particles: np.ndarray
    log_weights: np.ndarray
    log_posterior: np.ndarray
    answers: AnswerHistory
    step_size: float
    num_resamples: int = 0

    @property
    def num_particles(self) -> int:
        """Number of particles ``N``."""
        return self.particles.shape[0]

    @property
    def num_features(self) -> int:
        """Number of features ``d``."""
        return self.particles.shape[1]

    @property
    def num_answers(self) -> int:
        """Number of answers observed."""
        return self.answers.choices.shape[0]

    @property
    def weights(self) -> np.ndarray:
        """The normalised weights, shape ``(num_particles,)``."""
        return np.exp(self.log_weights)

    @property
    def effective_sample_size(self) -> float:
        """``1 / sum_n w_n^2``, between 1 and ``num_particles``."""
        return float(belief_lib.effective_sample_size(self.log_weights))

    @property
    def mean(self) -> np.ndarray:
        """Weighted posterior mean ``sum_n w_n theta_n``, shape ``(num_features,)`` (not unit)."""
        return self.weights @ self.particles

    @property
    def map_index(self) -> int:
        """Index of the particle with the highest posterior density (the first among ties).

        Not the highest weight: after resampling all weights are equal.
        """
        return int(np.argmax(self.log_posterior))

    @property
    def map_estimate(self) -> np.ndarray:
        """The MAP particle, shape ``(num_features,)``, a unit vector."""
        return self.particles[self.map_index]

    @property
    def posterior_density(self) -> np.ndarray:
        """Each particle's posterior density relative to the MAP's, in [0, 1], shape ``(N,)``.

        Its argmax is the MAP particle, so it can stand for ``belief_probs`` in
        :func:`~richpref.learning.metrics.map_alignment`; it is not a distribution.
        """
        return np.exp(self.log_posterior - self.log_posterior.max())


# ---------------------------------------------------------------- initialisation


def sample_sphere(num_points: int, num_features: int, *, rng: np.random.Generator) -> np.ndarray:
    """Uniform draws on the unit sphere in ``R^num_features`` (normalised Gaussians).

    Args:
        num_points: how many, at least 1.
        num_features: the dimension, at least 1.
        rng: the source of randomness.

    Returns:
        Shape ``(num_points, num_features)``, rows of unit norm.

    Raises:
        ValueError: for a count below 1.
    """
    for name, value in (("num_points", num_points), ("num_features", num_features)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    points = rng.standard_normal((int(num_points), int(num_features)))
    norms = np.linalg.norm(points, axis=1, keepdims=True)
    while np.any(norms == 0.0):  # probability zero; redraw rather than divide by zero
        zero = norms[:, 0] == 0.0
        points[zero] = rng.standard_normal((int(zero.sum()), int(num_features)))
        norms = np.linalg.norm(points, axis=1, keepdims=True)
    return points / norms


def from_particles(particles: np.ndarray, config: ParticleConfig | None = None) -> ParticleBelief:
    """A belief with equal weights on given particles, taken as draws from the uniform prior.

    Args:
        particles: unit vectors, shape ``(num_particles, num_features)``.
        config: the filter's settings (for the initial step size).

    Returns:
        The belief before any answer.

    Raises:
        ValueError: for a wrong rank, an empty set, a non-finite entry or a row that is not of
            unit norm.
    """
    config = config or ParticleConfig()
    particles = check_hypotheses(particles, "particles")
    num = particles.shape[0]
    return ParticleBelief(
        particles=particles.copy(),
        log_weights=np.full(num, -math.log(num)),
        log_posterior=np.zeros(num),
        answers=AnswerHistory.empty(particles.shape[1]),
        step_size=float(config.step_size),
    )


def init(
    num_particles: int,
    num_features: int,
    *,
    rng: np.random.Generator,
    config: ParticleConfig | None = None,
) -> ParticleBelief:
    """The prior: ``num_particles`` uniform draws on the sphere with equal weights.

    Args:
        num_particles: ``N``, at least 1.
        num_features: ``d``, at least 1.
        rng: the source of randomness.
        config: the filter's settings.

    Returns:
        The belief before any answer.

    Raises:
        ValueError: for ``num_particles`` or ``num_features`` below 1.
    """
    if isinstance(num_particles, bool) or int(num_particles) != num_particles or num_particles < 1:
        raise ValueError(f"num_particles must be a positive integer, got {num_particles!r}.")
    return from_particles(sample_sphere(num_particles, num_features, rng=rng), config)


# ---------------------------------------------------------------- the posterior and eq. 2


def log_posterior(
    model: ObservationModel, particles: np.ndarray, answers: AnswerHistory
) -> np.ndarray:
    """The unnormalised log posterior under the uniform prior: ``sum_r log P(a_r | theta)``.

    Args:
        model: the learner's observation model.
        particles: shape ``(num_particles, num_features)``.
        answers: the answers, ``num_answers`` of them.

    Returns:
        Shape ``(num_particles,)``; zeros without answers, ``-inf`` where an oracle answer is
        impossible.
    """
    if answers.choices.shape[0] == 0:
        return np.zeros(particles.shape[0])
    log_likelihood = observation_log_likelihood(
        model, particles, answers.delta_phi, answers.choices, answers.features
    )  # (num_answers, num_particles)
    return log_likelihood.sum(axis=0)


def reweight(
    model: ObservationModel,
    belief: ParticleBelief,
    delta_phi: np.ndarray,
    choice: int,
    feature: int | None = NO_FEATURE,
) -> ParticleBelief:
    """Bayes' rule on the weights, eq. 2: ``w_n' ∝ w_n P(a | theta_n, q)``; no resampling.

    Args:
        model: the learner's observation model.
        belief: the current belief.
        delta_phi: the query's difference, shape ``(num_features,)``.
        choice: ``CHOICE_A`` (0) or ``CHOICE_B`` (1).
        feature: the most responsible feature, or ``None`` / ``NO_FEATURE`` for none.

    Returns:
        The new belief, with the answer added to its history.

    Raises:
        ValueError: for a wrong shape or an answer out of range.
        ImpossibleObservationError: if every particle gives the answer zero likelihood
            (possible only with beta = inf); nothing is changed.
    """
    delta_phi = as_float_array("delta_phi", delta_phi, 1)
    if delta_phi.shape != (belief.num_features,):
        raise ValueError(
            f"delta_phi must have shape ({belief.num_features},), got {delta_phi.shape}."
        )
    choices, features = check_answers(
        model, [choice], None if feature is None else [feature], belief.num_features, (1,)
    )
    log_likelihood = observation_log_likelihood(
        model, belief.particles, delta_phi[None, :], choices, features
    )[0]  # (num_particles,)
    try:
        log_weights = belief_lib.update(belief.log_weights, log_likelihood)
    except ImpossibleObservationError:
        raise ImpossibleObservationError(
            "every particle gives this answer zero likelihood: it contradicts the observation "
            "model at every particle (beta = inf rules out all of them). Use a finite beta, "
            "or more particles if the answer is truly possible."
        ) from None
    return belief._replace(
        log_weights=log_weights,
        log_posterior=belief.log_posterior + log_likelihood,
        answers=belief.answers.append(delta_phi, int(choices[0]), int(features[0])),
    )


# ---------------------------------------------------------------- resampling and MH moves


def systematic_resample(log_weights: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: ``N`` evenly spaced positions ``(u + n) / N`` through the weights.

    Particle ``n`` gets ``floor(N w_n)`` or ``ceil(N w_n)`` copies, ``N w_n`` in expectation;
    particles of zero weight none.

    Args:
        log_weights: log weights (normalised or not), shape ``(num_particles,)``.
        rng: the source of the one uniform ``u``.

    Returns:
        Indices of the chosen particles in increasing order, shape ``(num_particles,)``.

    Raises:
        ValueError: for a wrong rank, no particle, or no particle of positive weight.
    """
    log_weights = np.asarray(log_weights, dtype=np.float64)
    if log_weights.ndim != 1 or log_weights.size == 0:
        raise ValueError(f"log_weights must have shape (num_particles,), got {log_weights.shape}.")
    total = logsumexp(log_weights)
    if not np.isfinite(total):
        raise ValueError("log_weights must have a finite entry and no +inf or NaN.")
    weights = np.exp(log_weights - total)
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    num = weights.size
    positions = (rng.random() + np.arange(num)) / num
    indices = np.searchsorted(cdf, positions, side="right")
    # Rounding can put the last position at 1.0: it belongs to the last particle of weight > 0.
    return np.minimum(indices, np.flatnonzero(weights > 0)[-1])


def _log_acceptance_ratio(log_target_new: np.ndarray, log_target: np.ndarray) -> np.ndarray:
    """``log pi(theta') - log pi(theta)``: ``-inf`` into an impossible region, ``+inf`` out."""
    with np.errstate(invalid="ignore"):
        ratio = log_target_new - log_target
    return np.where(
        np.isneginf(log_target_new), -np.inf, np.where(np.isneginf(log_target), np.inf, ratio)
    )


def mh_sweep(
    model: ObservationModel,
    particles: np.ndarray,
    log_target: np.ndarray,
    answers: AnswerHistory,
    step_size: float,
    *,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Metropolis–Hastings step for every particle, targeting the posterior of ``answers``.

    The proposal ``theta' = normalise(theta + step_size z)``, ``z ~ N(0, I_d)``, has a density
    that depends only on ``theta . theta'``, so it is symmetric, and with the uniform prior the
    acceptance probability is the likelihood ratio ``min(1, p(a | theta') / p(a | theta))``.
    A proposal with zero likelihood (an oracle model) is always rejected.

    Args:
        model: the learner's observation model.
        particles: shape ``(num_particles, num_features)``.
        log_target: :func:`log_posterior` of ``particles``, shape ``(num_particles,)``.
        answers: the answers whose posterior is the target.
        step_size: the proposal scale ``sigma > 0``.
        rng: the source of randomness.

    Returns:
        ``(particles, log_target, accepted)``: the new particles ``(num_particles,
        num_features)``, their log targets ``(num_particles,)``, and which moved
        ``(num_particles,)``, boolean.
    """
    num = particles.shape[0]
    proposal = particles + step_size * rng.standard_normal(particles.shape)
    norms = np.linalg.norm(proposal, axis=1)
    valid = norms > 0.0  # a zero vector has probability zero; it is rejected
    proposal = np.where(valid[:, None], proposal / np.where(valid, norms, 1.0)[:, None], particles)
    log_target_new = log_posterior(model, proposal, answers)
    log_u = np.log1p(-rng.random(num))  # log of a uniform on (0, 1]
    accepted = valid & (log_u <= _log_acceptance_ratio(log_target_new, log_target))
    return (
        np.where(accepted[:, None], proposal, particles),
        np.where(accepted, log_target_new, log_target),
        accepted,
    )


def adapt_step_size(step_size: float, acceptance: float, target: float) -> float:
    """The next sweep's proposal scale, from the last sweep's acceptance rate.

    ``sigma' = sigma (a + 0.05) / (a* + 0.05)``, the factor clipped to
    ``[1 / MAX_STEP_FACTOR, MAX_STEP_FACTOR]`` and the scale to
    ``[MIN_STEP_SIZE, MAX_STEP_SIZE]``: it shrinks fast when nothing is accepted (a sharp
    posterior) and grows when nearly everything is.

    Args:
        step_size: the scale of the last sweep.
        acceptance: its acceptance rate, in [0, 1].
        target: the target rate ``a*``, in (0, 1).

    Returns:
        The new scale.
    """
    factor = np.clip((acceptance + 0.05) / (target + 0.05), 1 / MAX_STEP_FACTOR, MAX_STEP_FACTOR)
    return float(np.clip(step_size * factor, MIN_STEP_SIZE, MAX_STEP_SIZE))


def rejuvenate(
    model: ObservationModel,
    belief: ParticleBelief,
    *,
    rng: np.random.Generator,
    config: ParticleConfig | None = None,
    num_steps: int | None = None,
) -> tuple[ParticleBelief, np.ndarray]:
    """``num_steps`` Metropolis–Hastings sweeps (:func:`mh_sweep`) over all particles.

    The proposal scale is adapted between sweeps only (:func:`adapt_step_size`), from the
    previous sweep's acceptance rate, so each sweep is a valid MH kernel for the posterior of
    ``belief.answers``; the scale depends on the particles only through the mean acceptance,
    by ``O(1 / num_particles)`` on any one of them. The weights are left as they are (MH moves
    keep a posterior sample a posterior sample; call it after resampling).

    Args:
        model: the learner's observation model.
        belief: the belief to move.
        rng: the source of randomness.
        config: the filter's settings.
        num_steps: the number of sweeps; ``config.mh_steps`` by default.

    Returns:
        ``(belief, acceptance)``: the moved belief, with the adapted step size, and each
        sweep's acceptance rate, shape ``(num_steps,)``.
    """
    config = config or ParticleConfig()
    steps = config.mh_steps if num_steps is None else int(num_steps)
    particles, log_target, step_size = belief.particles, belief.log_posterior, belief.step_size
    acceptance = np.zeros(steps)
    for step in range(steps):
        particles, log_target, accepted = mh_sweep(
            model, particles, log_target, belief.answers, step_size, rng=rng
        )
        acceptance[step] = accepted.mean()
        step_size = adapt_step_size(step_size, acceptance[step], config.target_acceptance)
    moved = belief._replace(particles=particles, log_posterior=log_target, step_size=step_size)
    return moved, acceptance


def resample_move(
    model: ObservationModel,
    belief: ParticleBelief,
    *,
    rng: np.random.Generator,
    config: ParticleConfig | None = None,
) -> ParticleBelief:
    """Systematic resampling to equal weights, then :func:`rejuvenate`.

    Args:
        model: the learner's observation model.
        belief: the belief to resample.
        rng: the source of randomness.
        config: the filter's settings.

    Returns:
        The resampled and moved belief, equal weights, ``num_resamples`` one higher.
    """
    indices = systematic_resample(belief.log_weights, rng=rng)
    num = belief.num_particles
    resampled = belief._replace(
        particles=belief.particles[indices],
        log_weights=np.full(num, -math.log(num)),
        log_posterior=belief.log_posterior[indices],
        num_resamples=belief.num_resamples + 1,
    )
    return rejuvenate(model, resampled, rng=rng, config=config)[0]


def update(
    model: ObservationModel,
    belief: ParticleBelief,
    delta_phi: np.ndarray,
    choice: int,
    feature: int | None = NO_FEATURE,
    *,
    rng: np.random.Generator,
    config: ParticleConfig | None = None,
) -> ParticleBelief:
    """One answer: :func:`reweight` (eq. 2), then :func:`resample_move` if the weights degenerate.

    Resampling happens when the effective sample size is below
    ``config.resample_threshold * num_particles``.

    Args:
        model: the learner's observation model.
        belief: the current belief.
        delta_phi: the query's difference, shape ``(num_features,)``.
        choice: ``CHOICE_A`` (0) or ``CHOICE_B`` (1).
        feature: the most responsible feature, or ``None`` / ``NO_FEATURE`` for none.
        rng: the source of randomness (used only when resampling).
        config: the filter's settings.

    Returns:
        The new belief.

    Raises:
        ValueError: for a wrong shape or an answer out of range.
        ImpossibleObservationError: if every particle gives the answer zero likelihood;
            nothing is changed.
    """
    config = config or ParticleConfig()
    belief = reweight(model, belief, delta_phi, choice, feature)
    if belief.effective_sample_size < config.resample_threshold * belief.num_particles:
        belief = resample_move(model, belief, rng=rng, config=config)
    return belief


def measures(
    belief: ParticleBelief, truth: np.ndarray, threshold: float = CLOSE_THRESHOLD
) -> dict[str, float]:
    """The paper's belief measures for a particle belief and a known truth.

    ``close_mass`` is :func:`~richpref.learning.metrics.close_mass` of the weights and
    particles; ``map_alignment`` is :func:`~richpref.learning.metrics.map_alignment` with the
    particle MAP (:attr:`ParticleBelief.map_estimate`); ``mean_alignment`` is ``theta_GT .
    mean / |mean|``.

    Args:
        belief: the particle belief.
        truth: theta_GT, shape ``(num_features,)``.
        threshold: the dot-product threshold of ``close_mass``.

    Returns:
        ``{"close_mass", "map_alignment", "mean_alignment"}``.
    """
    truth = as_float_array("truth", truth, 1)
    mean = belief.mean
    norm = np.linalg.norm(mean)
    return {
        "close_mass": float(close_mass(belief.weights, belief.particles, truth, threshold)),
        "map_alignment": float(map_alignment(belief.posterior_density, belief.particles, truth)),
        "mean_alignment": float(truth @ mean / norm) if norm > 0 else 0.0,
    }
