"""PoolScorer: cached vs on-the-fly, chunking, pruning, float32 vs float64, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import ObservationModel, PoolScorer, scoring

from . import reference as ref
from .conftest import MODELS, make_problem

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
@pytest.mark.parametrize("memory_budget", [None, 0])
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


# ---------------------------------------------------------------- the compiled streaming path

COMPILED = ["volume_removal", "information_gain", "disagreement"]


@pytest.mark.parametrize("name", COMPILED)
@pytest.mark.parametrize(
    "model",
    [
        *(MODELS[k] for k in ("comparison", "rich-magnitude", "rich-paper", "rich-signed")),
        ObservationModel("rich", beta_c=100.0, beta_f=100.0),  # sharp: the authors' 100
        MODELS["rich-uniform-feature"],
    ],
    ids=["comparison", "magnitude", "paper", "signed", "sharp", "uniform-feature"],
)
def test_compiled_stream_agrees_with_the_float64_kernel(medium, name, model):
    p, beliefs = medium
    stream = PoolScorer(p.hypotheses, p.delta_phi, model, name, memory_budget=0, kernel="jax")
    assert not stream.cached and stream.kernel == "jax"
    exact = PoolScorer(p.hypotheses, p.delta_phi, model, name, dtype=np.float64)
    np.testing.assert_allclose(stream.scores(beliefs), exact.scores(beliefs), rtol=0, atol=2e-6)
    np.testing.assert_allclose(
        stream.expected_moments(beliefs), exact.expected_moments(beliefs), rtol=0, atol=2e-6
    )
    # the near-tie window covers what was measured, with the margin
    assert stream.near_tie >= scoring.NEAR_TIE


def test_compiled_stream_pads_hypotheses_and_queries_without_changing_scores():
    model = ObservationModel("rich", beta_c=3.0, beta_f=2.0)
    p = make_problem(3, 300, 4, 37)  # 300 hypotheses -> 512 padded; 37 queries -> 48
    beliefs = np.random.default_rng(4).dirichlet(np.ones(300), size=3)
    beliefs[:, 100:] = 0.0  # pruned: only 100 hypotheses active
    beliefs /= beliefs.sum(axis=1, keepdims=True)
    stream = PoolScorer(p.hypotheses, p.delta_phi, model, memory_budget=0, kernel="jax")
    exact = PoolScorer(p.hypotheses, p.delta_phi, model, dtype=np.float64)
    np.testing.assert_allclose(stream.scores(beliefs), exact.scores(beliefs), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", COMPILED)
def test_streaming_learner_chooses_what_the_cached_learner_chooses(name):
    from richpref.learning import Learner
    from richpref.learning.observation import sample_answer

    model = ObservationModel("rich", beta_c=4.0, beta_f=2.0)
    p = make_problem(11, 150, 5, 120)
    cached = Learner(p.hypotheses, p.delta_phi, model, name, num_runs=3)
    stream = Learner(p.hypotheses, p.delta_phi, model, name, num_runs=3, memory_budget=0)
    assert cached._scorer.cached and stream._scorer.kernel == "jax"
    rng = np.random.default_rng(12)
    truths = p.hypotheses[[3, 50, 99]]
    for _ in range(12):
        queries = cached.select()
        np.testing.assert_array_equal(stream.select(), queries)
        choices, features = sample_answer(model, truths, p.delta_phi[queries], rng)
        cached.observe(choices, features)
        stream.observe(choices, features)
    np.testing.assert_array_equal(stream.log_belief, cached.log_belief)


def test_kernel_choice():
    p = make_problem(1, 10, 3, 8)
    rich = ObservationModel("rich", beta_c=2.0, beta_f=1.0)
    skip = ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.05)
    oracle = ObservationModel("comparison", beta_c=math.inf)
    auto = {
        (rich, "volume_removal"): "jax",
        (skip, "skip_volume_removal"): "numpy",  # eq. 8's threshold: float32 would flip it
        (skip, "authors_code_skip_volume_removal"): "numpy",
        (oracle, "information_gain"): "numpy",  # indicators: exact in the NumPy kernel
    }
    for (model, name), kernel in auto.items():
        assert PoolScorer(p.hypotheses, p.delta_phi, model, name).kernel == kernel
    forced = PoolScorer(p.hypotheses, p.delta_phi, rich, kernel="numpy", memory_budget=0)
    assert forced.kernel == "numpy"
    with pytest.raises(ValueError, match="kernel must be"):
        PoolScorer(p.hypotheses, p.delta_phi, rich, kernel="gpu")
    with pytest.raises(ValueError, match="memory_budget must be"):
        PoolScorer(p.hypotheses, p.delta_phi, rich, memory_budget=-1)


def test_budget_follows_the_environment(monkeypatch):
    from richpref import resources

    p = make_problem(1, 10, 3, 8)
    rich = ObservationModel("rich", beta_c=2.0, beta_f=1.0)
    monkeypatch.setenv(resources.BUDGET_VARIABLE, "0")
    assert not PoolScorer(p.hypotheses, p.delta_phi, rich).cached
    monkeypatch.setenv(resources.BUDGET_VARIABLE, "1MiB")
    scorer = PoolScorer(p.hypotheses, p.delta_phi, rich)
    assert scorer.cached and scorer.memory_budget == 2**20
    monkeypatch.setenv(resources.BUDGET_VARIABLE, "lots")
    with pytest.raises(ValueError, match="RICHPREF_MEMORY_BUDGET: not a memory size"):
        PoolScorer(p.hypotheses, p.delta_phi, rich)
    # an explicit budget wins over the environment
    assert PoolScorer(p.hypotheses, p.delta_phi, rich, memory_budget=10**9).cached
