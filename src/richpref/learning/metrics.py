"""The paper's four measures of a learned belief (Section 5, "Dependent Measures").

All functions take beliefs as probabilities of shape ``(..., num_hypotheses)`` and return one
number per belief, shape ``(...)``. The MAP estimate is the first most probable hypothesis.
"""

from __future__ import annotations

import numpy as np

from richpref.learning._validation import (
    as_float_array,
    check_hypotheses,
    check_indices,
    check_probabilities,
)

CLOSE_THRESHOLD = 0.9


def probability_of_truth(belief_probs: np.ndarray, truth_index: np.ndarray | int) -> np.ndarray:
    """P(theta_GT): the belief's mass on the ground truth hypothesis.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        truth_index: index of the ground truth in the hypothesis set, shape ``(...)`` (or
            one index for every belief).

    Returns:
        Shape ``(...)``.
    """
    truth_index = np.broadcast_to(truth_index, np.shape(belief_probs)[:-1])
    return np.take_along_axis(belief_probs, truth_index[..., None], axis=-1)[..., 0]


def close_mass(
    belief_probs: np.ndarray,
    hypotheses: np.ndarray,
    truth: np.ndarray,
    threshold: float = CLOSE_THRESHOLD,
) -> np.ndarray:
    """The mass on hypotheses close to the truth: sum of b(theta) over theta . theta_GT > 0.9.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        truth: theta_GT, shape ``(..., num_features)``.
        threshold: the dot-product threshold (0.9 in the paper).

    Returns:
        Shape ``(...)``.
    """
    close = np.asarray(truth)[..., None, :] @ hypotheses.T > threshold  # (..., 1, H)
    return np.sum(belief_probs * close[..., 0, :], axis=-1)


def map_alignment(
    belief_probs: np.ndarray, hypotheses: np.ndarray, truth: np.ndarray
) -> np.ndarray:
    """theta_GT . theta_hat for the MAP estimate theta_hat = argmax_theta b(theta).

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        truth: theta_GT, shape ``(..., num_features)``.

    Returns:
        Shape ``(...)``, in [-1, 1] for unit vectors.
    """
    theta_hat = hypotheses[np.argmax(belief_probs, axis=-1)]
    return np.sum(theta_hat * truth, axis=-1)


def best_stored_features(thetas: np.ndarray, test_features: np.ndarray) -> np.ndarray:
    """Each reward's best, in each test situation, of the trajectories stored for hypotheses.

    What a domain without an optimiser takes as the optimum of a reward that is not a
    hypothesis: regret against it is never negative among the stored trajectories.

    Args:
        thetas: rewards, ``(R, d)``.
        test_features: the hypotheses' optimal trajectories' features, ``(H, S, d)``.

    Returns:
        ``(R, S, d)``.
    """
    rewards = np.einsum("rd,hsd->rhs", thetas, test_features)
    situations = np.arange(test_features.shape[1])[None, :]
    return test_features[rewards.argmax(axis=1), situations]


def regret_losses(
    belief_probs: np.ndarray,
    test_features: np.ndarray,
    truth: np.ndarray,
    truth_features: np.ndarray,
) -> np.ndarray:
    """Each test environment's true reward lost by the MAP's trajectory, before any clip.

    ``theta_GT . (Phi_e(theta_GT) - Phi_e(theta_hat))``, negative where the trajectory found
    for ``theta_hat`` scores higher under theta_GT than the one found for theta_GT (an
    imperfect optimiser). :func:`regret` is the mean of these clipped at zero.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        test_features: ``(num_hypotheses, num_test_envs, num_features)``.
        truth: theta_GT, ``(..., num_features)``.
        truth_features: Phi_e(theta_GT), ``(..., num_test_envs, num_features)``.

    Returns:
        Shape ``(..., num_test_envs)``.
    """
    learned = test_features[np.argmax(belief_probs, axis=-1)]  # (..., E, d)
    truth = np.asarray(truth)[..., None, :]
    return np.sum(truth * (truth_features - learned), axis=-1)


def regret(
    belief_probs: np.ndarray,
    test_features: np.ndarray,
    truth: np.ndarray,
    truth_features: np.ndarray,
) -> np.ndarray:
    """Mean true reward lost in the test environments by driving the MAP's optimal trajectory.

    ``(1/|E|) sum_e max(0, theta_GT . (Phi_e(theta_GT) - Phi_e(theta_hat)))``: the paper's
    regret with the sign that makes it a loss. The clip at zero guards against an imperfect
    trajectory optimiser, whose "optimal" trajectory for theta_GT may be beaten by the one it
    found for theta_hat; it is zero when theta_hat = theta_GT.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        test_features: Phi_e(theta) for every hypothesis' optimal trajectory in every test
            environment, shape ``(num_hypotheses, num_test_envs, num_features)``.
        truth: theta_GT, shape ``(..., num_features)``.
        truth_features: Phi_e(theta_GT), shape ``(..., num_test_envs, num_features)``.

    Returns:
        Shape ``(...)``, non-negative.
    """
    loss = regret_losses(belief_probs, test_features, truth, truth_features)  # (..., E)
    return np.mean(np.maximum(loss, 0.0), axis=-1)


def normalised_return(
    belief_probs: np.ndarray,
    test_features: np.ndarray,
    truth: np.ndarray,
    truth_features: np.ndarray,
    random_features: np.ndarray,
) -> np.ndarray:
    """The MAP's true return between a random policy's (0) and the truth's own (1).

    ``(learned - random) / (true - random)``, each summed over the test environments.

    ``sum_e theta_GT . (Phi_e(theta_hat) - Phi_e^rand) / sum_e theta_GT . (Phi_e(theta_GT) -
    Phi_e^rand)``, with Phi_e^rand the mean features of random trajectories in environment e.
    1 is the truth's own optimum, 0 a random policy's; above 1 the optimiser found a better
    trajectory for theta_hat than for theta_GT. Sums over the environments rather than a mean
    of per-environment ratios, which an environment where every trajectory scores alike
    would blow up. Where the policy is a trajectory optimiser (driving, the CEM of other
    domains), this is the normalised return a roboticist reads, beside :func:`regret`.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        test_features: ``(num_hypotheses, num_test_envs, num_features)``.
        truth: theta_GT, ``(..., num_features)``.
        truth_features: Phi_e(theta_GT), ``(..., num_test_envs, num_features)``.
        random_features: Phi_e^rand, ``(num_test_envs, num_features)``.

    Returns:
        Shape ``(...)``; NaN where the truth's optimum is no better than random.
    """
    learned = test_features[np.argmax(belief_probs, axis=-1)]  # (..., E, d)
    truth = np.asarray(truth)[..., None, :]
    gained = np.sum(truth * (learned - random_features), axis=(-1, -2))
    best = np.sum(truth * (truth_features - random_features), axis=(-1, -2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(best > 0, gained / np.where(best > 0, best, 1.0), np.nan)


def truth_measures(
    belief_probs: np.ndarray,
    hypotheses: np.ndarray,
    truth: np.ndarray,
    truth_index: np.ndarray | None = None,
    test_features: np.ndarray | None = None,
    truth_features: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """All four measures for ground truths given as vectors, on the grid or off it.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        truth: theta_GT, shape ``(..., num_features)``.
        truth_index: the truths' indices in ``hypotheses``, shape ``(...)``; ``None`` for
            truths that are no hypothesis (P(theta_GT) is then NaN).
        test_features: as :func:`regret` takes them; ``None``: regret is NaN.
        truth_features: Phi_e(theta_GT), shape ``(..., num_test_envs, num_features)``.

    Returns:
        ``{"p_truth", "close_mass", "map_alignment", "regret"}``, each of shape ``(...)``.

    Raises:
        ValueError: for beliefs that are not probabilities over ``hypotheses`` (negative,
            not finite, or not summing to 1), or truths, indices or features of the wrong
            shape.
    """
    hypotheses = check_hypotheses(hypotheses)
    belief_probs = check_probabilities("belief_probs", belief_probs, hypotheses.shape[0])
    shape = belief_probs.shape[:-1]
    truth = as_float_array("truth", truth, max(np.ndim(truth), 1))
    if truth.shape[-1] != hypotheses.shape[1]:
        raise ValueError(
            f"truth must have {hypotheses.shape[1]} features (as the hypotheses), "
            f"got shape {truth.shape}."
        )
    if truth_index is not None:
        truth_index = check_indices(
            "truth_index", truth_index, hypotheses.shape[0], np.shape(truth_index)
        )
    if test_features is not None:
        test_features = as_float_array("test_features", test_features, 3)
        if test_features.shape[0] != hypotheses.shape[0] or (
            test_features.shape[2] != hypotheses.shape[1]
        ):
            raise ValueError(
                "test_features must have shape (num_hypotheses, num_test_envs, num_features) "
                f"= ({hypotheses.shape[0]}, E, {hypotheses.shape[1]}), got {test_features.shape}."
            )
    return {
        "p_truth": (
            np.full(shape, np.nan)
            if truth_index is None
            else probability_of_truth(belief_probs, truth_index)
        ),
        "close_mass": close_mass(belief_probs, hypotheses, truth),
        "map_alignment": map_alignment(belief_probs, hypotheses, truth),
        "regret": (
            np.full(shape, np.nan)
            if test_features is None
            else regret(belief_probs, test_features, truth, truth_features)
        ),
    }


def all_measures(
    belief_probs: np.ndarray,
    hypotheses: np.ndarray,
    truth_index: np.ndarray | int,
    test_features: np.ndarray | None = None,
) -> dict[str, np.ndarray | float]:
    """All four measures for ground truths taken from the hypothesis set.

    Args:
        belief_probs: shape ``(..., num_hypotheses)``.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        truth_index: shape ``(...)``, indices of the ground truths in ``hypotheses``.
        test_features: shape ``(num_hypotheses, num_test_envs, num_features)``; without it
            regret is left out.

    Returns:
        ``{"p_truth", "close_mass", "map_alignment"[, "regret"]}``, each of shape ``(...)``:
        arrays for a batch of beliefs, plain floats for one.

    Raises:
        ValueError: as :func:`truth_measures`, and for a truth index outside the hypotheses.
    """
    truth_index = check_indices(
        "truth_index", truth_index, np.shape(hypotheses)[0], np.shape(truth_index)
    )
    truth_features = None if test_features is None else np.asarray(test_features)[truth_index]
    out = truth_measures(
        belief_probs,
        hypotheses,
        hypotheses[truth_index],
        truth_index,
        test_features,
        truth_features,
    )
    if test_features is None:
        del out["regret"]
    return {name: float(value) if np.ndim(value) == 0 else value for name, value in out.items()}
