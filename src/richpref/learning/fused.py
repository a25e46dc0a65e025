r"""Belief-weighted selection moments, evaluated feature by feature: the streamed scorer's kernel.

When :class:`~richpref.learning.scoring.PoolScorer` cannot cache its moment table it
recomputes, at every step, the belief expectations

.. math::

    \bar m_{r,q,k} = \sum_\theta b_r(\theta)\, M_{\theta,q,k}

of the moments ``M`` of volume removal (eq. 7), information gain and the disagreement
objective. The reference (:func:`~richpref.learning.observation.answer_probabilities` and
:meth:`Acquisition.moments <richpref.learning.acquisition.Acquisition.moments>`) forms
``(num_hypotheses, num_queries, 2, num_features)`` arrays whose feature axis is innermost;
XLA's CPU backend vectorises that 7-wide axis badly and materialises every temporary. Here the
same equations are laid out as one ``(num_queries, num_hypotheses)`` array per feature (the
feature loop unrolled), and every moment is a product ``base * factor`` whose per-pair
``factor`` absorbs the belief weight once, so one pass per moment reads only ``base`` and the
weighted factor (in ``BENCHMARKS.md``: 4.7x faster than the traced reference kernel).

Per (query, hypothesis) pair, with ``u = theta . delta_phi``, ``z = beta_c u``, ``t =
exp(-|z|)``:

* eq. 3 in probability space, exact to an ulp at both ends: the likelier choice has ``1 / (1 +
  t)``, the other ``t / (1 + t)``; its entropy is ``log1p(t) + |z| t / (1 + t)``;
* eq. 4's softmax over ``beta_f g_i`` (``g`` the model's feature score), shifted by the
  per-query bound ``s_q = beta_f max_i |delta_phi_qi| max_theta |theta_i|`` rather than by each
  pair's maximum: every logit is ``<= 0`` and the largest ``>= -2 s_q``, so nothing overflows
  and, where :func:`supports` allows it (``2 s_q`` within :data:`EXP_RANGE`), nothing
  underflows (squares are formed from ``e_i / S``, never from ``e_i``); with ``e_i = exp(beta_f
  g_i - s_q)`` and ``S = sum_i e_i``, ``P(f = i) = e_i / S``
  and the feature entropy is ``log S - sum_i e_i (beta_f g_i - s_q) / S``;
* eq. 5: ``P(c, i) = P(c) e_i / S`` (the ``"signed"`` score has one softmax per choice); a
  hypothesis' own answer entropy is ``H(c) + sum_c P(c) H(f | c)`` (the chain rule), the sum of
  squares ``sum_c P(c)^2 sum_i e_i^2 / S^2``.

Models with an infinite beta (indicators), eq. 8's ``epsilon`` (a threshold) and the skip
objectives are not covered (:func:`supports`): the scorer keeps the reference kernel for them.
The tests compare every covered (acquisition, model) with the reference in float64 and float32.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from richpref.learning._math import errstate
from richpref.learning.observation import ObservationModel

if TYPE_CHECKING:
    from richpref.learning.acquisition import Acquisition

FUSED_ACQUISITIONS = ("volume_removal", "information_gain", "disagreement")
"""The acquisitions whose moments :func:`expected_moments` computes: those with a streamed
form (``Acquisition.streamed``; a test keeps this list equal to the registry's)."""
EXP_RANGE = {np.dtype(np.float32): 80.0, np.dtype(np.float64): 700.0}
"""The most negative exponent each precision evaluates without underflow to zero."""


def supports(
    acquisition: Acquisition,
    model: ObservationModel,
    hypotheses: np.ndarray,
    delta_phi: np.ndarray,
    dtype: np.dtype | type = np.float32,
) -> bool:
    """Whether :func:`expected_moments` computes this acquisition's moments for this problem.

    Args:
        acquisition: the objective (one of :data:`FUSED_ACQUISITIONS`).
        model: finite betas and no ``epsilon``.
        hypotheses: shape ``(num_hypotheses, num_features)``.
        delta_phi: shape ``(num_queries, num_features)``.
        dtype: the precision it will run in: the logits' range ``2 s_q`` must stay within
            :data:`EXP_RANGE` (for float32, ``beta_f`` times the largest weighted difference
            up to 40).
    """
    if not acquisition.streamed or model.epsilon is not None:
        return False
    if math.isinf(model.beta_c) or (model.is_rich and math.isinf(model.beta_f)):
        return False
    if not model.is_rich or delta_phi.size == 0 or hypotheses.size == 0:
        return True
    bound = np.abs(delta_phi) * np.abs(hypotheses).max(axis=0)
    return bool(2.0 * model.beta_f * bound.max() <= EXP_RANGE[np.dtype(dtype)])


def expected_moments(
    acquisition: Acquisition,
    model: ObservationModel,
    hypotheses_t: np.ndarray,
    delta_phi: np.ndarray,
    weights: np.ndarray,
    xp=np,
) -> np.ndarray:
    """The belief expectations of the acquisition's moments, ``sum_theta b_r(theta) M``.

    Equal (to rounding) to ``einsum("rh,hqk->rqk", weights, acquisition.moments(model,
    hypotheses_t.T, delta_phi))``, in the same moment order. With NumPy it computes in float64;
    for one run (``num_runs == 1``, the exact re-scoring's case) each sum runs over the
    hypotheses row by row in NumPy's fixed pairwise order, so a query's value does not depend
    on the other queries of the call (several runs use a matrix product, which does not promise
    that). ``xp=jax.numpy`` traces it (float32) for :class:`~richpref.learning.scoring.
    PoolScorer`'s compiled streaming path.

    Args:
        acquisition: one of :data:`FUSED_ACQUISITIONS` (check :func:`supports` first).
        model: the learner's model, finite betas, no ``epsilon``.
        hypotheses_t: the hypotheses **transposed**, shape ``(num_features, num_hypotheses)``.
        delta_phi: shape ``(num_queries, num_features)``.
        weights: belief weights, shape ``(num_runs, num_hypotheses)``.
        xp: the array module.

    Returns:
        Shape ``(num_runs, num_queries, K)`` with ``K = acquisition.num_moments(model,
        num_features)``.
    """
    terms = pair_moments(acquisition, model, hypotheses_t, delta_phi, xp)
    if weights.shape[0] == 1:
        # One run: fold the belief into each distinct factor once, then one pass per moment.
        weight = weights[0][None, :]
        folded: dict[int, object] = {}
        sums = []
        for base, factor in terms:
            if factor is None:
                scaled = weight
            else:
                if id(factor) not in folded:
                    folded[id(factor)] = factor * weight
                scaled = folded[id(factor)]
            sums.append(xp.sum(base * scaled, axis=-1))
        return xp.stack(sums, axis=-1)[None]
    columns = [(base if factor is None else base * factor) @ weights.T for base, factor in terms]
    return xp.moveaxis(xp.stack(columns, axis=-1), 1, 0)


def pair_moments(
    acquisition: Acquisition,
    model: ObservationModel,
    hypotheses_t: np.ndarray,
    delta_phi: np.ndarray,
    xp=np,
) -> list[tuple[object, object]]:
    """The acquisition's moments per (query, hypothesis) pair, as ``(base, factor)`` products.

    The acquisition's own streamed form (:meth:`Acquisition.pair_terms
    <richpref.learning.acquisition.Acquisition.pair_terms>`), built from this module's
    primitives (:func:`answer_terms`). Moment ``k`` is ``base_k * factor_k`` (``factor_k`` may
    be ``None``: one), each of shape ``(num_queries, num_hypotheses)``, in the order of
    :meth:`Acquisition.moments`; several moments share a factor (the same object), so a
    weighted sum folds it once.

    Args:
        acquisition: one with a streamed form (``acquisition.streamed``).
        model: the learner's model (finite betas, no ``epsilon``).
        hypotheses_t: shape ``(num_features, num_hypotheses)``.
        delta_phi: shape ``(num_queries, num_features)``.
        xp: the array module.

    Returns:
        ``K`` pairs ``(base, factor)``.

    Raises:
        ValueError: for an acquisition without a streamed form.
    """
    if not acquisition.streamed:
        raise ValueError(
            f"no fused kernel for {acquisition.name!r}; it covers {FUSED_ACQUISITIONS}."
        )
    return acquisition.pair_terms(model, hypotheses_t, delta_phi, xp)


def answer_terms(model: ObservationModel, hypotheses_t, delta_phi, xp=np):
    """Every answer's probability per pair, and the pieces the other moments are made of.

    Eq. 3 (comparison) or eq. 5 (rich) as ``(base, factor)`` products, the answers in
    :func:`~richpref.learning.observation.answer_probabilities`' order: ``(A, B)``, or ``(A,
    f_1), ..., (A, f_F), (B, f_1), ..., (B, f_F)``.

    Args:
        model: finite betas, no ``epsilon``.
        hypotheses_t: shape ``(num_features, num_hypotheses)``.
        delta_phi: shape ``(num_queries, num_features)``.
        xp: the array module.

    Returns:
        ``(terms, choice, softmaxes)``: the answers' ``(base, factor)`` pairs, eq. 3's
        :class:`Choice`, and eq. 4's :class:`Softmax` per choice (one when the feature score
        does not depend on the choice; none for a comparison model).
    """
    choice = choice_of(model, hypotheses_t, delta_phi, xp)
    if not model.is_rich:
        return [(choice.p_a, None), (choice.p_b, None)], choice, []
    softmaxes = feature_softmaxes(model, hypotheses_t, delta_phi, choice.products, xp)
    soft_a, soft_b = softmaxes[0], softmaxes[-1]
    factor_a, factor_b = choice.p_a * soft_a.inverse, choice.p_b * soft_b.inverse
    terms = [(e, factor_a) for e in soft_a.exps] + [(e, factor_b) for e in soft_b.exps]
    return terms, choice, softmaxes


class Choice:
    """Eq. 3 per pair: both choices' probabilities, the products ``theta_i delta_phi_i``."""

    def __init__(self, products: list, z, xp) -> None:
        self.products = products
        self._xp = xp
        self._z_abs = xp.abs(z)
        self._t = xp.exp(-self._z_abs)
        likelier = 1.0 / (1.0 + self._t)
        self._other = self._t * likelier
        positive = z >= 0
        self.p_a = xp.where(positive, likelier, self._other)
        self.p_b = xp.where(positive, self._other, likelier)

    def _surprise(self):
        """``|z| t / (1 + t)``, zero where ``t`` underflows (``inf * 0`` for a huge ``beta_c``)."""
        with errstate(self._xp, invalid="ignore"):
            return self._xp.where(self._t > 0, self._z_abs * self._other, 0.0)

    def entropy(self):
        """``-sum_c P(c) log P(c) = log1p(t) + |z| t / (1 + t)``."""
        return self._xp.log1p(self._t) + self._surprise()

    def entropy_with(self, softmax: Softmax):
        """This entropy plus a choice-independent softmax's, with one logarithm per pair.

        ``log1p(t) + log S = log((1 + t) S)``: a logarithm is as dear as an exponential here.
        """
        xp = self._xp
        return (
            xp.log((1.0 + self._t) * softmax.total)
            + self._surprise()
            - softmax.weighted_logits() * softmax.inverse
        )


def choice_of(model: ObservationModel, hypotheses_t, delta_phi, xp) -> Choice:
    """Eq. 3 per (query, hypothesis) pair (:class:`Choice`)."""
    num_features = delta_phi.shape[-1]
    products = [delta_phi[:, i, None] * hypotheses_t[i][None, :] for i in range(num_features)]
    utility = functools.reduce(lambda a, b: a + b, products)
    return Choice(products, model.beta_c * utility, xp)


class Softmax:
    """Eq. 4 per pair for one choice: shifted exponentials ``e_i``, ``1 / S`` and the logits."""

    def __init__(self, logits: list, xp) -> None:
        self._xp = xp
        self.logits = logits
        self.exps = [xp.exp(logit) for logit in logits]
        self.total = functools.reduce(lambda a, b: a + b, self.exps)
        self.inverse = 1.0 / self.total

    def weighted_logits(self):
        """``sum_i e_i l_i``."""
        products = [e * logit for e, logit in zip(self.exps, self.logits, strict=True)]
        return functools.reduce(lambda a, b: a + b, products)

    def entropy(self):
        """``-sum_i p_i log p_i = log S - sum_i e_i l_i / S``."""
        return self._xp.log(self.total) - self.weighted_logits() * self.inverse

    def square_sum(self):
        """``sum_i p_i^2``, squared from the probabilities.

        Squaring ``e_i`` itself would need twice the exponent range :func:`supports` guarantees.
        """
        squares = [(e * self.inverse) * (e * self.inverse) for e in self.exps]
        return functools.reduce(lambda a, b: a + b, squares)


def feature_softmaxes(model: ObservationModel, hypotheses_t, delta_phi, products, xp) -> list:
    """One :class:`Softmax` (the score does not depend on the choice) or two (``"signed"``)."""
    beta_f = model.beta_f
    magnitude = xp.abs(delta_phi)
    reach = xp.max(xp.abs(hypotheses_t), axis=1)  # (F,)
    shift = beta_f * xp.max(magnitude * reach[None, :], axis=1, keepdims=True)  # (Q, 1)
    if model.feature_score == "magnitude":
        scores = [[xp.abs(p) for p in products]]
    elif model.feature_score == "paper":
        scores = [[hypotheses_t[i][None, :] * magnitude[:, i, None] for i in range(len(products))]]
    else:  # signed: P(f | c) favours features whose weighted difference favours the choice
        scores = [products, [-p for p in products]]
    return [Softmax([beta_f * s - shift for s in choice], xp) for choice in scores]
