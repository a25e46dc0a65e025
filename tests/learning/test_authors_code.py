"""The authors' code's skip-aware objective (cirlf_eps.py:118-135) against plain-Python loops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import (
    ACQUISITIONS,
    AuthorsCodeSkipVolumeRemoval,
    ObservationModel,
    PoolScorer,
    answer_table,
    get_acquisition,
    score_queries,
)

NAME = "authors_code_skip_volume_removal"
TOL = 1e-12

# A tiny problem: 3 unit hypotheses, 3 features, 4 queries, a non-uniform belief.
HYPOTHESES = [[0.6, 0.8, 0.0], [0.0, 0.6, -0.8], [0.48, 0.6, 0.64]]
QUERIES = [[0.1, -0.05, 0.08], [1.0, 0.5, -0.3], [0.3, 0.2, 0.1], [-0.8, 0.1, 0.6]]
BELIEF = [0.5, 0.3, 0.2]

# Two features; query 0 is so large that P(f) = (1, 0) exactly for hypotheses 0 and 2: with
# epsilon = 1/2 that is 1/d - epsilon = 0 exactly, inside eq. 8's band but not the strict one.
EDGE_HYPOTHESES = [[1.0, 0.0], [0.0, 1.0], [0.6, -0.8]]
EDGE_QUERIES = [[2000.0, 0.0], [0.3, -0.2], [-0.5, 0.4]]
EDGE_BELIEF = [0.2, 0.45, 0.35]


# ---------------------------------------------------------------- the brute-force reference


def _sigmoid(x):
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


def _choice_probs(theta, dphi, beta_c):
    u = sum(t * x for t, x in zip(theta, dphi, strict=True))
    if math.isinf(beta_c):
        return [1.0, 0.0] if u > 1e-9 else [0.0, 1.0] if u < -1e-9 else [0.5, 0.5]
    return [_sigmoid(beta_c * u), _sigmoid(-beta_c * u)]


def _feature_probs(theta, dphi, model, choice):
    if model.feature_score == "magnitude":
        g = [abs(t * x) for t, x in zip(theta, dphi, strict=True)]
    elif model.feature_score == "paper":
        g = [t * abs(x) for t, x in zip(theta, dphi, strict=True)]
    else:
        sign = 1.0 if choice == 0 else -1.0
        g = [sign * t * x for t, x in zip(theta, dphi, strict=True)]
    if math.isinf(model.beta_f):
        top = max(g)
        tied = [gi >= top - 1e-9 for gi in g]
        return [1.0 / sum(tied) if t else 0.0 for t in tied]
    top = max(model.beta_f * gi for gi in g)
    e = [math.exp(model.beta_f * gi - top) for gi in g]
    return [ei / sum(e) for ei in e]


def _delta(probs, epsilon, strict=True):
    low, high = 1.0 / len(probs) - epsilon, 1.0 / len(probs) + epsilon
    inside = [(low < p if strict else low <= p) and p <= high for p in probs]
    return 1.0 if all(inside) else 0.0


def reference_score(model, hypotheses, belief, dphi, strict=True):
    """E[δ z_A] E[δ z_B] + sum_c E[(1 - δ) z_c] E[(1 - δ)(d - z_c)], by loops over theta."""
    d = len(dphi)
    skipped = [0.0, 0.0]
    kept = [0.0, 0.0]
    rest = [0.0, 0.0]
    for b, theta in zip(belief, hypotheses, strict=True):
        z = _choice_probs(theta, dphi, model.beta_c)
        for c in (0, 1):
            delta = _delta(_feature_probs(theta, dphi, model, c), model.epsilon, strict)
            skipped[c] += b * delta * z[c]
            kept[c] += b * (1.0 - delta) * z[c]
            rest[c] += b * (1.0 - delta) * (d - z[c])
    return skipped[0] * skipped[1] + sum(kept[c] * rest[c] for c in (0, 1))


def reference_deltas(model, hypotheses, queries):
    return [
        [_delta(_feature_probs(theta, dphi, model, c), model.epsilon) for c in (0, 1)]
        for theta in hypotheses
        for dphi in queries
    ]


def min_distance_to_band_edges(model, hypotheses, queries):
    """How close any P(f) comes to 1/d -+ epsilon (the reference must not sit on an edge)."""
    gaps = []
    for theta in hypotheses:
        for dphi in queries:
            for c in (0, 1):
                for p in _feature_probs(theta, dphi, model, c):
                    d = len(dphi)
                    gaps += [abs(p - (1 / d - model.epsilon)), abs(p - (1 / d + model.epsilon))]
    return min(gaps)


# ---------------------------------------------------------------- (a) and (b): the formula

TINY_MODELS = {
    "magnitude": ObservationModel("rich", beta_c=2.0, beta_f=1.5, epsilon=0.08),
    "paper": ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="paper", epsilon=0.08),
    "signed": ObservationModel(
        "rich", beta_c=2.0, beta_f=1.5, feature_score="signed", epsilon=0.08
    ),
}


@pytest.mark.parametrize("kind", list(TINY_MODELS))
def test_tiny_case_matches_the_brute_force_loop(kind):
    model = TINY_MODELS[kind]
    # The case is informative: some (theta, q) skip, some do not, none on an edge of the band.
    deltas = [x for row in reference_deltas(model, HYPOTHESES, QUERIES) for x in row]
    assert 0 < sum(deltas) < len(deltas)
    assert min_distance_to_band_edges(model, HYPOTHESES, QUERIES) > 1e-6
    got = score_queries(NAME, model, np.array(HYPOTHESES), np.array(QUERIES), np.array(BELIEF))
    assert got.shape == (len(QUERIES),)
    for q, dphi in enumerate(QUERIES):
        assert got[q] == pytest.approx(reference_score(model, HYPOTHESES, BELIEF, dphi), abs=TOL)


def test_moments_by_hand_for_one_hypothesis():
    # Hypothesis 0 on query 0 skips (delta = 1) and on query 1 does not; d = 3.
    model = TINY_MODELS["magnitude"]
    moments = AuthorsCodeSkipVolumeRemoval().moments(model, np.array(HYPOTHESES), np.array(QUERIES))
    assert moments.shape == (3, 4, 6)
    deltas = [_delta(_feature_probs(HYPOTHESES[0], QUERIES[q], model, 0), 0.08) for q in (0, 1)]
    assert deltas == [1.0, 0.0]
    z0 = _choice_probs(HYPOTHESES[0], QUERIES[0], 2.0)
    np.testing.assert_allclose(moments[0, 0], [z0[0], z0[1], 0, 0, 0, 0], atol=TOL)
    z1 = _choice_probs(HYPOTHESES[0], QUERIES[1], 2.0)
    np.testing.assert_allclose(moments[0, 1], [0, 0, z1[0], z1[1], 3 - z1[0], 3 - z1[1]], atol=TOL)


def test_strict_lower_bound_at_the_edge():
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.5)
    hypotheses, pool = np.array(EDGE_HYPOTHESES), np.array(EDGE_QUERIES)
    probs = np.exp(answer_table(model, hypotheses[:, None], pool[None]).log_feature)[:, 0, 0]
    # P(f) = (1, 0) exactly: 0 = 1/d - epsilon, 1 = 1/d + epsilon.
    np.testing.assert_array_equal(probs[[0, 2]], [[1.0, 0.0], [1.0, 0.0]])
    # Eq. 8 (<= on both sides) counts these as skips; the authors' strict bound does not.
    eq8 = answer_table(model, hypotheses[:, None], pool[None]).skip[:, 0, 0]
    np.testing.assert_array_equal(eq8, [True, True, True])
    moments = AuthorsCodeSkipVolumeRemoval().moments(model, hypotheses, pool)
    delta = moments[:, 0, 0] / np.exp(answer_table(model, hypotheses, pool[0]).log_choice)[:, 0]
    np.testing.assert_array_equal(delta, [0.0, 1.0, 0.0])
    got = score_queries(NAME, model, hypotheses, pool, np.array(EDGE_BELIEF))
    for q, dphi in enumerate(EDGE_QUERIES):
        expected = reference_score(model, EDGE_HYPOTHESES, EDGE_BELIEF, dphi)
        assert got[q] == pytest.approx(expected, abs=TOL)
    # With <= on the lower bound as well, query 0 would score differently (the test can fail).
    loose = reference_score(model, EDGE_HYPOTHESES, EDGE_BELIEF, EDGE_QUERIES[0], strict=False)
    assert abs(got[0] - loose) > 0.1
    # Queries 1 and 2 are inside the band (0, 1] for every hypothesis: only E[z_A] E[z_B].
    for q in (1, 2):
        z = [_choice_probs(t, EDGE_QUERIES[q], 2.0) for t in EDGE_HYPOTHESES]
        z_a = sum(b * zt[0] for b, zt in zip(EDGE_BELIEF, z, strict=True))
        assert got[q] == pytest.approx(z_a * (1 - z_a), abs=TOL)


@pytest.mark.parametrize(
    ("hypotheses", "queries", "belief", "model"),
    [
        (HYPOTHESES, QUERIES, BELIEF, TINY_MODELS["magnitude"]),
        (HYPOTHESES, QUERIES, BELIEF, TINY_MODELS["signed"]),
        (
            EDGE_HYPOTHESES,
            EDGE_QUERIES,
            EDGE_BELIEF,
            ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.5),
        ),
    ],
    ids=["magnitude", "signed", "edge"],
)
def test_pool_scorer_agrees(hypotheses, queries, belief, model):
    hypotheses, queries = np.array(hypotheses), np.array(queries)
    beliefs = np.array([belief, [1 / 3, 1 / 3, 1 / 3], [0.1, 0.1, 0.8]])
    direct = score_queries(NAME, model, hypotheses, queries, beliefs)
    for r, row in enumerate(beliefs.tolist()):
        for q, dphi in enumerate(queries.tolist()):
            assert direct[r, q] == pytest.approx(
                reference_score(model, hypotheses.tolist(), row, dphi), abs=TOL
            )
    pooled32 = PoolScorer(hypotheses, queries, model, NAME).scores(beliefs)
    np.testing.assert_allclose(pooled32, direct, rtol=0, atol=1e-5)
    scorer64 = PoolScorer(hypotheses, queries, model, NAME, dtype=np.float64)
    np.testing.assert_allclose(scorer64.scores(beliefs), direct, rtol=0, atol=1e-13)
    exact = scorer64.exact_scores(beliefs[0], np.arange(len(queries)))
    np.testing.assert_allclose(exact, direct[0], rtol=0, atol=1e-13)


# ---------------------------------------------------------------- (c) model checks, lookups


@pytest.mark.parametrize(
    "model",
    [
        ObservationModel("comparison", beta_c=2.0),
        ObservationModel("rich", beta_c=2.0, beta_f=1.5),
    ],
    ids=["comparison", "rich-without-epsilon"],
)
def test_needs_a_rich_model_with_epsilon(model):
    hypotheses, queries, belief = np.array(HYPOTHESES), np.array(QUERIES), np.array(BELIEF)
    match = r"authors_code_skip_volume_removal .* needs a rich model with epsilon set"
    with pytest.raises(ValueError, match=match):
        score_queries(NAME, model, hypotheses, queries, belief)
    with pytest.raises(ValueError, match=match):
        PoolScorer(hypotheses, queries, model, NAME)


def test_registered_and_exported():
    assert ACQUISITIONS[NAME] is AuthorsCodeSkipVolumeRemoval
    assert isinstance(get_acquisition(NAME), AuthorsCodeSkipVolumeRemoval)
    assert AuthorsCodeSkipVolumeRemoval.uses_scores
    assert AuthorsCodeSkipVolumeRemoval().num_moments(TINY_MODELS["magnitude"], 3) == 6


# ---------------------------------------------------------------- (d) not eq. 10; epsilon = 0


def test_differs_from_the_papers_skip_objective():
    # The docstring's case: eq. 10 prefers query 1, the authors' code query 0.
    hypotheses = np.array([[0.6, 0.8], [0.8, -0.6]])
    pool = np.array([[2.0, 0.5], [0.1, -0.1]])
    model = ObservationModel("rich", beta_c=2.0, beta_f=2.0, epsilon=0.1)
    belief = np.array([0.5, 0.5])
    ours = score_queries("skip_volume_removal", model, hypotheses, pool, belief)
    theirs = score_queries(NAME, model, hypotheses, pool, belief)
    assert np.argmax(ours) == 1
    assert np.argmax(theirs) == 0
    # And on the tiny problem, value by value.
    model = TINY_MODELS["magnitude"]
    args = (model, np.array(HYPOTHESES), np.array(QUERIES), np.array(BELIEF))
    difference = score_queries(NAME, *args) - score_queries("skip_volume_removal", *args)
    assert np.max(np.abs(difference)) > 0.1


def test_epsilon_zero_by_hand():
    # With epsilon = 0 the band (1/d, 1/d] is empty: delta = 0 everywhere, even for the exactly
    # uniform feature answers of query 1 (delta_phi = 0), and the score is
    # sum_c E[z_c] E[d - z_c]. An oracle choice: z_A = (1, 0) on query 0, (1/2, 1/2) on query 1.
    model = ObservationModel("rich", beta_c=math.inf, beta_f=1.0, epsilon=0.0)
    hypotheses = np.array([[1.0, 0.0], [-1.0, 0.0]])
    pool = np.array([[1.0, 0.3], [0.0, 0.0]])
    got = score_queries(NAME, model, hypotheses, pool, np.array([0.25, 0.75]))
    # query 0: E[z_A] = 1/4, E[z_B] = 3/4: 1/4 (2 - 1/4) + 3/4 (2 - 3/4) = 7/16 + 15/16.
    # query 1: E[z_A] = E[z_B] = 1/2: 2 * 1/2 (2 - 1/2) = 3/2.
    np.testing.assert_allclose(got, [22 / 16, 3 / 2], rtol=0, atol=TOL)


def test_epsilon_zero_reduces_to_sum_of_products_on_a_random_problem():
    rng = np.random.default_rng(3)
    hypotheses = rng.normal(size=(7, 4))
    hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    pool = rng.normal(size=(5, 4)) * 0.3
    belief = rng.dirichlet(np.ones(7))
    model = ObservationModel("rich", beta_c=1.5, beta_f=2.0, epsilon=0.0)
    got = score_queries(NAME, model, hypotheses, pool, belief)
    for q, dphi in enumerate(pool.tolist()):
        z = [_choice_probs(t, dphi, 1.5) for t in hypotheses.tolist()]
        expected = 0.0
        for c in (0, 1):
            mean = sum(b * zt[c] for b, zt in zip(belief.tolist(), z, strict=True))
            expected += mean * (4 - mean)
        assert got[q] == pytest.approx(expected, abs=TOL)
    # while a wide band makes every hypothesis skip there (the reduction is not vacuous)
    wide = ObservationModel("rich", beta_c=1.5, beta_f=2.0, epsilon=0.75)
    assert np.max(np.abs(score_queries(NAME, wide, hypotheses, pool, belief) - got)) > 0.1
