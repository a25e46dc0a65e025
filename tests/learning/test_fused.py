"""The fused (feature-by-feature) moment kernel against the brute-force loops and the reference."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from richpref.learning import Learner, ObservationModel, PoolScorer, fused, get_acquisition

from . import reference as ref
from .conftest import make_problem

FINITE = {
    "comparison": ObservationModel("comparison", beta_c=1.7),
    "comparison-flat": ObservationModel("comparison", beta_c=0.0),
    "magnitude": ObservationModel("rich", beta_c=2.0, beta_f=1.5),
    "paper": ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="paper"),
    "signed": ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="signed"),
    "uniform-feature": ObservationModel("rich", beta_c=1.0, beta_f=0.0),
    "sharp": ObservationModel("rich", beta_c=30.0, beta_f=9.0, feature_score="signed"),
}


def _loops(name, model, hypotheses, beliefs, delta_phi):
    """Belief expectations of each moment, by loops over runs, queries and hypotheses."""
    out = np.zeros((len(beliefs), len(delta_phi), 0)).tolist()
    for r, belief in enumerate(beliefs):
        for q, dphi in enumerate(delta_phi):
            tables = [ref.answer_probs(model, theta, dphi) for theta in hypotheses]
            answers = list(tables[0])
            moments = [sum(b * t[a] for b, t in zip(belief, tables, strict=True)) for a in answers]
            if name == "information_gain":
                own = [ref.entropy([t[a] for a in answers]) for t in tables]
                moments.append(sum(b * h for b, h in zip(belief, own, strict=True)))
            elif name == "disagreement":
                squares = [sum(p * p for p in t.values()) for t in tables]
                moments.append(sum(b * s for b, s in zip(belief, squares, strict=True)))
            out[r][q] = moments
    return np.array(out)


@pytest.mark.parametrize("name", fused.FUSED_ACQUISITIONS)
@pytest.mark.parametrize("model_id", list(FINITE))
def test_fused_moments_equal_the_brute_force_loops(name, model_id):
    model = FINITE[model_id]
    p = make_problem(31, 7, 4, 5)
    beliefs = np.random.default_rng(32).dirichlet(np.ones(7), size=3)
    acquisition = get_acquisition(name)
    assert fused.supports(acquisition, model, p.hypotheses, p.delta_phi, np.float64)
    expected = _loops(name, model, p.hypotheses, beliefs, p.delta_phi)
    got = fused.expected_moments(acquisition, model, p.hypotheses.T, p.delta_phi, beliefs)
    assert got.shape == expected.shape == (3, 5, acquisition.num_moments(model, 4))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13)
    # one run (the folded path) is the same as the batch's first
    one = fused.expected_moments(acquisition, model, p.hypotheses.T, p.delta_phi, beliefs[:1])
    np.testing.assert_allclose(one, got[:1], rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("name", "model_id"), list(itertools.product(fused.FUSED_ACQUISITIONS, list(FINITE)))
)
def test_fused_moments_equal_the_reference_kernel(name, model_id):
    """On a larger problem, against Acquisition.moments, in the moments' own order."""
    model = FINITE[model_id]
    p = make_problem(33, 80, 6, 50)
    beliefs = np.random.default_rng(34).dirichlet(np.full(80, 0.3), size=4)
    acquisition = get_acquisition(name)
    moments = acquisition.moments(model, p.hypotheses, p.delta_phi)
    expected = np.einsum("rh,hqk->rqk", beliefs, moments)
    got = fused.expected_moments(acquisition, model, p.hypotheses.T, p.delta_phi, beliefs)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", fused.FUSED_ACQUISITIONS)
@pytest.mark.parametrize("model_id", ["comparison", "magnitude", "paper", "signed", "sharp"])
def test_fused_float32_kernel_is_accurate_when_compiled(name, model_id):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    model = FINITE[model_id]
    p = make_problem(35, 300, 7, 64)
    beliefs = np.random.default_rng(36).dirichlet(np.ones(300), size=2)
    acquisition = get_acquisition(name)
    expected = fused.expected_moments(acquisition, model, p.hypotheses.T, p.delta_phi, beliefs)

    def kernel(hypotheses_t, delta_phi, weights):
        return fused.expected_moments(acquisition, model, hypotheses_t, delta_phi, weights, jnp)

    compiled = jax.jit(kernel)
    args = [a.astype(np.float32) for a in (p.hypotheses.T, p.delta_phi)]
    for weights in (beliefs, beliefs[:1]):
        got = np.asarray(compiled(*args, weights.astype(np.float32)))
        np.testing.assert_allclose(got, expected[: len(weights)], rtol=0, atol=3e-6)


@pytest.mark.parametrize("name", fused.FUSED_ACQUISITIONS)
def test_logits_at_the_edge_of_the_range_neither_overflow_nor_underflow(name):
    """The shift keeps every exponent in [-2 s_q, 0]: finite and exact up to the bound."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    acquisition = get_acquisition(name)
    hypotheses = np.vstack([np.eye(3), -np.ones((1, 3)) / math.sqrt(3)])
    # beta_f max |delta_phi| = 39.5 = s_0, and for the last hypothesis (every weighted
    # difference against it under eq. 4 as printed) the largest logit of query 0 is -62
    delta_phi = np.array([[39.5, 39.5, 39.5], [3.0, -2.0, 1.0]])
    model = ObservationModel("rich", beta_c=0.5, beta_f=1.0, feature_score="paper")
    assert fused.supports(acquisition, model, hypotheses, delta_phi, np.float32)
    weights = np.full((1, 4), 1 / 4)
    moments = acquisition.moments(model, hypotheses, delta_phi)
    expected = np.einsum("rh,hqk->rqk", weights, moments)
    got = jax.jit(lambda h, d, w: fused.expected_moments(acquisition, model, h, d, w, jnp))(
        hypotheses.T.astype(np.float32), delta_phi.astype(np.float32), weights.astype(np.float32)
    )
    assert np.all(np.isfinite(np.asarray(got)))
    np.testing.assert_allclose(np.asarray(got), expected, rtol=0, atol=5e-6)
    # beyond the float32 range (2 x 43.5 > 80): not covered there (the scorer then traces
    # the reference kernel), still in float64
    wider = ObservationModel("rich", beta_c=0.5, beta_f=1.1, feature_score="paper")
    assert not fused.supports(acquisition, wider, hypotheses, delta_phi, np.float32)
    assert fused.supports(acquisition, wider, hypotheses, delta_phi, np.float64)


@pytest.mark.parametrize("feature_score", ["paper", "signed"])
@pytest.mark.parametrize("name", fused.FUSED_ACQUISITIONS)
def test_every_moment_is_exact_where_the_largest_logit_is_far_below_zero(name, feature_score):
    """Squares, entropies and products hold to the edge of the range supports() allows.

    The last hypothesis has every weighted difference of query 0 against it: its largest
    shifted logit is -1.58 s_q = -548, beyond the -372 where e_i^2 underflows in float64.
    """
    acquisition = get_acquisition(name)
    hypotheses = np.vstack([np.eye(3), -np.ones((1, 3)) / math.sqrt(3)])
    delta_phi = np.array([[39.5, 39.5, 39.5], [3.0, -2.0, 1.0]])
    model = ObservationModel("rich", beta_c=0.0, beta_f=8.8, feature_score=feature_score)
    assert fused.supports(acquisition, model, hypotheses, delta_phi, np.float64)
    weights = np.full((1, 4), 1 / 4)
    expected = np.einsum("rh,hqk->rqk", weights, acquisition.moments(model, hypotheses, delta_phi))
    got = fused.expected_moments(acquisition, model, hypotheses.T, delta_phi, weights)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_a_huge_beta_c_gives_no_nan():
    acquisition = get_acquisition("information_gain")
    hypotheses = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, -0.8]])
    delta_phi = np.array([[3.0, 0.0], [0.0, -2.0], [0.5, 0.5]])  # beta_c u overflows to inf
    belief = np.array([0.2, 0.3, 0.5])
    model = ObservationModel("comparison", beta_c=1e308)
    with np.errstate(over="ignore"):
        got = fused.expected_moments(acquisition, model, hypotheses.T, delta_phi, belief[None])
        expected = np.einsum("h,hqk->qk", belief, acquisition.moments(model, hypotheses, delta_phi))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got[0], expected, rtol=0, atol=1e-12)


def test_what_the_fused_kernel_does_not_cover():
    p = make_problem(37, 6, 3, 4)
    finite = ObservationModel("rich", beta_c=2.0, beta_f=1.0)
    uncovered = [
        ("volume_removal", ObservationModel("rich", beta_c=math.inf, beta_f=1.0)),
        ("volume_removal", ObservationModel("rich", beta_c=1.0, beta_f=math.inf)),
        ("information_gain", ObservationModel("comparison", beta_c=math.inf)),
        ("information_gain", ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.05)),
        ("skip_volume_removal", ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.05)),
        ("random", finite),
    ]
    for name, model in uncovered:
        assert not fused.supports(get_acquisition(name), model, p.hypotheses, p.delta_phi)
    with pytest.raises(ValueError, match="no fused kernel for 'random'"):
        fused.pair_moments(get_acquisition("random"), finite, p.hypotheses.T, p.delta_phi)


@pytest.mark.parametrize("kernel", ["jax", "numpy"])
def test_streaming_scorer_uses_the_fused_kernel_and_agrees_with_the_table(kernel):
    if kernel == "jax":
        pytest.importorskip("jax")
    model = ObservationModel("rich", beta_c=4.0, beta_f=2.0)
    p = make_problem(39, 400, 6, 150)
    beliefs = np.random.default_rng(40).dirichlet(np.full(400, 0.5), size=3)
    for name in fused.FUSED_ACQUISITIONS:
        stream = PoolScorer(p.hypotheses, p.delta_phi, model, name, memory_budget=0, kernel=kernel)
        assert stream.stream_kernel == ("fused" if kernel == "jax" else "fused-numpy")
        cached = PoolScorer(p.hypotheses, p.delta_phi, model, name, dtype=np.float64)
        assert cached.stream_kernel is None
        atol = 2e-6 if kernel == "jax" else 1e-8  # float32 belief weights (dtype)
        np.testing.assert_allclose(stream.scores(beliefs), cached.scores(beliefs), atol=atol)
        queries = np.array([5, 0, 149, 5])
        exact = stream.exact_scores(beliefs[0], queries)
        np.testing.assert_allclose(exact, cached.exact_scores(beliefs[0], queries), atol=1e-6)
        assert exact[0] == exact[3]  # a query's exact score does not depend on the others
        np.testing.assert_array_equal(stream.exact_scores(beliefs[0], queries[:1]), exact[:1])


def test_streamed_learners_choose_what_cached_learners_choose_with_sharp_models():
    """The fused kernel and the traced reference both re-score near-ties exactly."""
    pytest.importorskip("jax")
    from richpref.learning.observation import sample_answer

    model = ObservationModel("rich", beta_c=12.0, beta_f=6.0, feature_score="signed")
    p = make_problem(41, 200, 5, 90)
    cached = Learner(p.hypotheses, p.delta_phi, model, "information_gain", num_runs=2)
    stream = Learner(
        p.hypotheses, p.delta_phi, model, "information_gain", num_runs=2, memory_budget=0
    )
    assert stream._scorer.stream_kernel == "fused"
    rng = np.random.default_rng(42)
    truths = p.hypotheses[[7, 120]]
    for _ in range(10):
        queries = cached.select()
        np.testing.assert_array_equal(stream.select(), queries)
        choices, features = sample_answer(model, truths, p.delta_phi[queries], rng)
        cached.observe(choices, features)
        stream.observe(choices, features)


def test_each_streamed_form_is_its_acquisitions_own():
    """No second registry: the fused kernel covers exactly the objectives with a streamed form."""
    from richpref.learning.acquisition import ACQUISITIONS, Acquisition

    streamed = [name for name in ACQUISITIONS if get_acquisition(name).streamed]
    assert tuple(streamed) == fused.FUSED_ACQUISITIONS
    p = make_problem(11, 5, 3, 2)
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.0)
    for name in streamed:
        acquisition = get_acquisition(name)
        terms = acquisition.pair_terms(model, p.hypotheses.T, p.delta_phi)
        assert len(terms) == acquisition.num_moments(model, 3)
        assert type(acquisition).pair_terms is not Acquisition.pair_terms
    with pytest.raises(ValueError, match="no streamed form"):
        get_acquisition("skip_volume_removal").pair_terms(model, p.hypotheses.T, p.delta_phi)
