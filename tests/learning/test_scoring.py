"""PoolScorer: cached vs on-the-fly, chunking, pruning, float32 vs float64, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import ObservationModel, PoolScorer, scoring

from . import reference as ref
from .conftest import make_problem

NAMES = ["volume_removal", "skip_volume_removal", "information_gain"]
MODEL = ObservationModel("rich", beta_c=2.0, beta_f=1.5, feature_score="signed", epsilon=0.08)


@pytest.fixture
def medium():
    """A larger problem (60 hypotheses, 5 features, 90 queries) and a batch of 4 beliefs."""
    p = make_problem(77, 60, 5, 90)
    rng = np.random.default_rng(78)
    beliefs = rng.dirichlet(np.full(60, 0.5), size=4)
    return p, beliefs


@pytest.mark.parametrize("name", NAMES)
def test_pool_scorer_matches_loops(name):
    p = make_problem(5, 9, 4, 7)
    rng = np.random.default_rng(6)
    beliefs = rng.dirichlet(np.ones(9), size=2)
    got = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=np.float64).scores(beliefs)
    fn = {
        "volume_removal": ref.volume_removal,
        "skip_volume_removal": ref.skip_volume_removal,
        "information_gain": ref.information_gain,
    }[name]
    for r in range(2):
        for q, dphi in enumerate(p.delta_phi.tolist()):
            expected = fn(MODEL, p.hyp_lists(), beliefs[r].tolist(), dphi)
            assert got[r, q] == pytest.approx(expected, abs=1e-9)


def test_expected_moments_of_volume_removal_are_mean_answer_probabilities():
    p = make_problem(5, 9, 4, 7)
    model = ObservationModel("rich", 2.0, 1.5, "paper")
    scorer = PoolScorer(p.hypotheses, p.delta_phi, model, dtype=np.float64)
    moments = scorer.expected_moments(p.belief[None])
    assert moments.shape == (1, 7, 8)
    for q, dphi in enumerate(p.delta_phi.tolist()):
        p_bar = ref.mean_answer_probs(model, p.hyp_lists(), p.belief.tolist(), dphi)
        np.testing.assert_allclose(moments[0, q], p_bar, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_float32_agrees_with_float64(medium, name):
    p, beliefs = medium
    s64 = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=np.float64)
    s32 = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=np.float32)
    a, b = s64.scores(beliefs), s32.scores(beliefs)
    assert b.dtype == np.float64
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-5)
    assert np.max(np.abs(a)) > 0.1  # non-trivial scores


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_tiny_memory_budget_recomputes_in_chunks(medium, name, dtype, monkeypatch):
    p, beliefs = medium
    cached = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=dtype)
    assert cached.cached
    expected = cached.scores(beliefs)
    # one query per chunk: the on-the-fly path must stitch the chunks back in order
    monkeypatch.setattr(scoring, "CHUNK_BYTES", 1)
    fly = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=dtype, memory_budget=1)
    assert not fly.cached
    tol = 1e-12 if dtype == np.float64 else 1e-6
    np.testing.assert_allclose(fly.scores(beliefs), expected, rtol=0, atol=tol)
    # a few queries per chunk, the last one shorter
    monkeypatch.setattr(scoring, "CHUNK_BYTES", 7 * 60 * fly.num_moments * 32)
    np.testing.assert_allclose(fly.scores(beliefs), expected, rtol=0, atol=tol)
    np.testing.assert_allclose(
        fly.expected_moments(beliefs), cached.expected_moments(beliefs), rtol=0, atol=tol
    )


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("memory_budget", [scoring.DEFAULT_MEMORY_BUDGET, 0])
@pytest.mark.parametrize("live", [50, 15, 3])  # dense product, and the gather path (<= 1/3)
def test_pruning_exact_zero_mass_changes_nothing(medium, name, memory_budget, live):
    p, _ = medium
    rng = np.random.default_rng(live)
    beliefs = np.zeros((2, 60))
    for r in range(2):
        idx = rng.choice(60, size=live, replace=False)
        beliefs[r, idx] = rng.dirichlet(np.ones(live))
    full = PoolScorer(p.hypotheses, p.delta_phi, MODEL, name, dtype=np.float64)
    pruned = PoolScorer(
        p.hypotheses,
        p.delta_phi,
        MODEL,
        name,
        dtype=np.float64,
        memory_budget=memory_budget,
        prune_tol=1e-300,
    )
    expected = full.scores(beliefs)
    np.testing.assert_allclose(pruned.scores(beliefs), expected, rtol=0, atol=1e-12)
    # and against the loops, for one run and a few queries
    fn = {
        "volume_removal": ref.volume_removal,
        "skip_volume_removal": ref.skip_volume_removal,
        "information_gain": ref.information_gain,
    }[name]
    for q in (0, 41, 89):
        dphi = p.delta_phi[q].tolist()
        assert expected[1, q] == pytest.approx(
            fn(MODEL, p.hyp_lists(), beliefs[1].tolist(), dphi), abs=1e-9
        )


def test_pruning_negligible_mass_is_close():
    p = make_problem(3, 40, 4, 30)
    rng = np.random.default_rng(0)
    belief = rng.dirichlet(np.ones(40))
    belief[:20] = 1e-15
    belief /= belief.sum()
    full = PoolScorer(p.hypotheses, p.delta_phi, MODEL, "volume_removal", dtype=np.float64)
    pruned = PoolScorer(
        p.hypotheses, p.delta_phi, MODEL, "volume_removal", dtype=np.float64, prune_tol=1e-12
    )
    np.testing.assert_allclose(pruned.scores(belief[None]), full.scores(belief[None]), atol=1e-12)


def test_scorer_properties():
    p = make_problem(5, 9, 4, 7)
    scorer = PoolScorer(p.hypotheses, p.delta_phi, MODEL, "skip_volume_removal")
    assert (scorer.num_hypotheses, scorer.num_features, scorer.num_queries) == (9, 4, 7)
    assert scorer.num_moments == 4 * 4 + 2
    assert scorer.table_bytes == 9 * 7 * 18 * 4


# ---------------------------------------------------------------- validation


def test_scorer_rejects_bad_input():
    p = make_problem(5, 9, 4, 7)
    model = ObservationModel("rich")
    with pytest.raises(ValueError, match="unit norm"):
        PoolScorer(p.hypotheses * 1.01, p.delta_phi, model)
    with pytest.raises(ValueError, match="2 dimension"):
        PoolScorer(p.hypotheses[0], p.delta_phi, model)
    with pytest.raises(ValueError, match="features per query"):
        PoolScorer(p.hypotheses, p.delta_phi[:, :3], model)
    bad = p.delta_phi.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        PoolScorer(p.hypotheses, bad, model)
    bad_h = p.hypotheses.copy()
    bad_h[1, 0] = math.inf
    with pytest.raises(ValueError, match="NaN or infinity"):
        PoolScorer(bad_h, p.delta_phi, model)
    with pytest.raises(ValueError, match="dtype"):
        PoolScorer(p.hypotheses, p.delta_phi, model, dtype=np.float16)
    with pytest.raises(ValueError, match="prune_tol"):
        PoolScorer(p.hypotheses, p.delta_phi, model, prune_tol=-1e-3)
    with pytest.raises(ValueError, match="unknown acquisition"):
        PoolScorer(p.hypotheses, p.delta_phi, model, "volume")
    scorer = PoolScorer(p.hypotheses, p.delta_phi, model)
    with pytest.raises(ValueError, match="belief_probs must have shape"):
        scorer.scores(p.belief)
    with pytest.raises(ValueError, match="belief_probs must have shape"):
        scorer.scores(p.belief[None, :5])
    with pytest.raises(ValueError, match="at least one query"):
        PoolScorer(p.hypotheses, p.delta_phi[:0], model)
