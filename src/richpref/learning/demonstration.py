"""Demonstrations as observations: a Boltzmann-rational choice among alternatives.

A demonstration is a trajectory the person produced themselves. Following APReL (Bıyık et al.,
2022), it is modelled as chosen from a set of ``K`` alternative trajectories (``choices``,
the demonstration among them) with probability

    P(chosen = k | theta) = exp(beta theta . Phi_k) / sum_j exp(beta theta . Phi_j),

the softmax of eq. 4 applied to rewards instead of feature scores (``beta = inf``: uniform
over the best alternatives, ties within :data:`~richpref.learning.observation.TIE_TOL`;
``beta = 0``: uniform). APReL leaves the normaliser out and samples around it; with a stated
set of alternatives it is exact, and a demonstration is then one more factor of the belief
(eq. 2). Given before any query, demonstrations are a prior: :func:`demonstration_prior`
gives the belief they leave, to pass as a learner's ``prior``.

The alternatives decide what a demonstration can say: against alternatives that differ only
in one feature, it says only how that feature is weighed. A natural set is the optima of a
few random rewards in the demonstration's situation (a domain's ``train_features[e]``), as
the pool's pairs are built from.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from richpref.learning import belief as belief_lib
from richpref.learning._validation import check_beta
from richpref.learning.observation import feature_log_probabilities


def _choices(choices: np.ndarray, chosen: int, num_features: int) -> np.ndarray:
    choices = np.asarray(choices, np.float64)
    if choices.ndim != 2 or choices.shape[1] != num_features or choices.shape[0] < 2:
        raise ValueError(
            f"choices must be (K, {num_features}) features of K >= 2 alternatives, got shape "
            f"{choices.shape}."
        )
    if isinstance(chosen, bool) or int(chosen) != chosen or not 0 <= chosen < choices.shape[0]:
        raise ValueError(
            f"chosen must index one of the {choices.shape[0]} choices, got {chosen!r}."
        )
    return choices


def choice_log_probabilities(
    hypotheses: np.ndarray, choices: np.ndarray, beta: float
) -> np.ndarray:
    """Log P(chosen = k | theta) for every hypothesis and alternative (module docstring).

    Args:
        hypotheses: ``(H, d)``.
        choices: ``(K, d)``: each alternative's features (in the learner's units).
        beta: the demonstrator's rationality, in [0, inf].

    Returns:
        ``(H, K)``; each row's probabilities sum to one.
    """
    hypotheses = np.asarray(hypotheses, np.float64)
    choices = _choices(choices, 0, hypotheses.shape[-1])
    rewards = hypotheses @ choices.T  # (H, K)
    return feature_log_probabilities(rewards, check_beta("beta", beta))


def demonstration_log_likelihood(
    hypotheses: np.ndarray, choices: np.ndarray, chosen: int, beta: float
) -> np.ndarray:
    """Log P(the demonstration ``choices[chosen]`` | theta) for every hypothesis, ``(H,)``.

    Raises:
        ValueError: for shapes that do not match, fewer than two alternatives, an index out
            of range, or a ``beta`` outside [0, inf].
    """
    _choices(choices, chosen, np.asarray(hypotheses).shape[-1])
    return choice_log_probabilities(hypotheses, choices, beta)[:, int(chosen)]


def demonstration_prior(
    hypotheses: np.ndarray,
    demonstrations: Iterable[tuple[np.ndarray, int]],
    beta: float,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """The belief that demonstrations leave, from ``prior`` (uniform by default).

    Args:
        hypotheses: ``(H, d)``.
        demonstrations: ``(choices (K, d), chosen)`` pairs, independent given theta (their
            order does not matter).
        beta: the demonstrator's rationality, in [0, inf].
        prior: ``(H,)`` probabilities before them; uniform if None.

    Returns:
        ``(H,)`` probabilities: a learner's ``prior``.

    Raises:
        ImpossibleObservationError: when no hypothesis explains every demonstration (an
            oracle, ``beta = inf``, shown contradicting choices).
    """
    hypotheses = np.asarray(hypotheses, np.float64)
    log_belief = (
        belief_lib.uniform(hypotheses.shape[0])
        if prior is None
        else belief_lib.from_probabilities(np.asarray(prior, np.float64))
    )
    for choices, chosen in demonstrations:
        log_belief = log_belief + demonstration_log_likelihood(hypotheses, choices, chosen, beta)
    return belief_lib.probabilities(belief_lib.normalize(log_belief))


def sample_demonstration(
    theta: np.ndarray, choices: np.ndarray, beta: float, rng: np.random.Generator
) -> int:
    """A simulated demonstrator's choice among ``choices`` ``(K, d)``, under weights ``theta``.

    Returns:
        The index of the alternative demonstrated, drawn by the module's Boltzmann rule.
    """
    log_probabilities = choice_log_probabilities(np.asarray(theta)[None, :], choices, beta)[0]
    return int(rng.choice(log_probabilities.size, p=np.exp(log_probabilities)))
