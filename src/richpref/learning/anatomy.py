r"""The objective's anatomy: expected volume removed split into answer noise and disagreement.

Expected volume removed as implemented (eq. 7 with eq. 6, skips ignored) is
``sum_a p̄_a (1 - p̄_a)`` with ``p̄_a = E_b[P(a | theta, q)]``. Since ``sum_a P(a | theta, q)
= 1`` for every hypothesis, it splits exactly into

.. math::

    \underbrace{\mathbb{E}_{\theta \sim b}\Bigl[1 - \sum_a P(a \mid \theta, q)^2\Bigr]}
    _{\text{noise within hypotheses}}
    \; + \;
    \underbrace{\sum_a \mathrm{Var}_{\theta \sim b}\, P(a \mid \theta, q)}
    _{\text{disagreement between hypotheses}},

of which only the disagreement tells hypotheses apart. Both parts, and the mutual information
between the answer and theta (:class:`~richpref.learning.acquisition.InformationGain`), are
scores of belief-expected moments, so they come from one table of per-hypothesis moments:
:func:`anatomy_moments` (``(num_hypotheses, num_queries, K)``) and :func:`anatomy_scores`.
:func:`objective_anatomy` scores a whole pool for a batch of beliefs; :func:`asked_anatomy`
scores one query per belief (the query each run asked).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from richpref.learning.acquisition import Disagreement, InformationGain
from richpref.learning.observation import ObservationModel


class Anatomy(NamedTuple):
    """The parts of expected volume removed, and the information gain, of some queries.

    Every field has the same shape, e.g. ``(..., num_queries)``.

    Attributes:
        noise: answer noise within hypotheses, ``E_b[1 - sum_a P(a | theta, q)^2]``, in [0, 1].
        disagreement: disagreement between hypotheses, ``sum_a Var_b P(a | theta, q)``, >= 0.
        information: mutual information between the answer and theta, in nats (for a model
            with ``epsilon``, "I don't know" counts as an answer, as in
            :class:`~richpref.learning.acquisition.InformationGain`).
    """

    noise: np.ndarray
    disagreement: np.ndarray
    information: np.ndarray

    @property
    def volume_removal(self) -> np.ndarray:
        """Expected volume removed (eq. 7), ``noise + disagreement``."""
        return self.noise + self.disagreement


def anatomy_moments(
    model: ObservationModel, hypotheses: np.ndarray, delta_phi: np.ndarray
) -> np.ndarray:
    """Per-hypothesis moments of both parts and of the information gain.

    Args:
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.

    Returns:
        :class:`~richpref.learning.acquisition.Disagreement`'s moments followed by
        :class:`~richpref.learning.acquisition.InformationGain`'s, shape ``(num_hypotheses,
        num_queries, K)``, float64.
    """
    return np.concatenate(
        [
            Disagreement().moments(model, hypotheses, delta_phi),
            InformationGain().moments(model, hypotheses, delta_phi),
        ],
        axis=-1,
    )


def anatomy_scores(model: ObservationModel, expected: np.ndarray, num_features: int) -> Anatomy:
    """The anatomy from belief-expected :func:`anatomy_moments`.

    Args:
        model: the learner's observation model.
        expected: belief expectations of :func:`anatomy_moments`, shape ``(..., K)``.
        num_features: the hypotheses' number of features.

    Returns:
        The :class:`Anatomy`, each field of shape ``(...)``.
    """
    split = Disagreement().num_moments(model, num_features)
    first, rest = expected[..., :split], expected[..., split:]
    return Anatomy(
        noise=1.0 - first[..., -1],
        disagreement=Disagreement().score(model, first),
        information=InformationGain().score(model, rest),
    )


def objective_anatomy(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    belief_probs: np.ndarray,
) -> Anatomy:
    """Both parts of expected volume removed and the information gain of every query.

    Args:
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        belief_probs: shape ``(..., num_hypotheses)``.

    Returns:
        The :class:`Anatomy`, each field of shape ``(..., num_queries)``.

    Example:
        Query 0 splits two hypotheses, query 1 is a tie for both: same volume removed (1/2),
        all of it disagreement for query 0 and all of it noise for query 1.

        >>> import math
        >>> import numpy as np
        >>> from richpref.learning import ObservationModel
        >>> from richpref.learning.anatomy import objective_anatomy
        >>> hypotheses = np.array([[1.0, 0.0], [-1.0, 0.0]])
        >>> pool = np.array([[1.0, 0.3], [0.0, 1.0]])
        >>> model = ObservationModel("comparison", beta_c=math.inf)
        >>> parts = objective_anatomy(model, hypotheses, pool, np.array([0.5, 0.5]))
        >>> parts.noise, parts.disagreement, parts.volume_removal
        (array([0. , 0.5]), array([0.5, 0. ]), array([0.5, 0.5]))
        >>> parts.information.round(4)
        array([0.6931, 0.    ])
    """
    moments = anatomy_moments(model, hypotheses, delta_phi)
    expected = np.einsum("...h,hqk->...qk", belief_probs, moments)
    return anatomy_scores(model, expected, hypotheses.shape[1])


def asked_anatomy(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    belief_probs: np.ndarray,
) -> Anatomy:
    """The anatomy of one query per belief: run ``r``'s query ``delta_phi[r]`` under ``b_r``.

    The same as the diagonal of :func:`objective_anatomy` over the runs' queries, without
    scoring every query under every belief.

    Args:
        model: the learner's observation model.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: each run's query, shape ``(num_runs, num_features)``.
        belief_probs: each run's belief, shape ``(num_runs, num_hypotheses)``.

    Returns:
        The :class:`Anatomy`, each field of shape ``(num_runs,)``.
    """
    moments = anatomy_moments(model, hypotheses, delta_phi)  # (H, R, K)
    expected = np.einsum("rh,hrk->rk", belief_probs, moments)
    return anatomy_scores(model, expected, hypotheses.shape[1])


def feature_evidence(
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    choices: np.ndarray,
    belief_probs: np.ndarray,
    truths: np.ndarray,
) -> np.ndarray:
    r"""What a feature answer would tell about the true theta, given the choice made.

    The expected log Bayes factor for the true theta that the feature answer adds after the
    choice ``c``, under the belief ``b`` of the time:

    .. math::

        \sum_f P(f \mid \theta_{GT}, q, c)\,
        \log \frac{P(f \mid \theta_{GT}, q, c)}{\sum_\theta b(\theta) P(f \mid \theta, q, c)}

    in nats (a Kullback-Leibler divergence, so >= 0): how much the answer would raise log
    b(theta_GT) on average. Computed for every asked query whether or not the user skipped
    it, it says whether skips fall where the feature answer would have said little (eq. 8's
    premise) or not.

    Args:
        model: the learner's rich model (eq. 4's feature likelihood).
        hypotheses: ``(num_hypotheses, num_features)``.
        delta_phi: the asked queries, ``(num_runs, num_features)``.
        choices: the choices made, ``(num_runs,)``.
        belief_probs: each run's belief when the query was asked, ``(num_runs,
            num_hypotheses)``.
        truths: each run's true theta as a hypothesis index, ``(num_runs,)``.

    Returns:
        ``(num_runs,)`` nats.
    """
    from richpref.learning.observation import answer_table

    if not model.is_rich:
        raise ValueError("feature evidence needs a rich model (query='rich').")
    table = answer_table(model, hypotheses[None, :, :], delta_phi[:, None, :])
    runs = np.arange(delta_phi.shape[0])
    row = choices if table.log_feature.shape[-2] == 2 else 0
    log_feature = table.log_feature[runs, :, row]  # (R, H, F)
    mixture = np.einsum("rh,rhf->rf", belief_probs, np.exp(log_feature))
    log_truth = log_feature[runs, truths]  # (R, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.exp(log_truth) * (log_truth - np.log(mixture))
    return np.where(np.exp(log_truth) > 0, terms, 0.0).sum(axis=-1)
