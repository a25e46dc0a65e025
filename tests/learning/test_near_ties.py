"""Near-tie re-scoring: best_queries against a per-run loop; pair scores equal to single runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from richpref.learning import Learner, ObservationModel, PoolScorer
from richpref.learning.learner import EXACT_TIE, best_queries

from .conftest import make_problem


def _loop(scores, near_tie, exact):
    """The rule written out run by run: candidates in the window, exact best, lowest index."""
    best = []
    for run, row in enumerate(scores):
        top = row.max()
        candidates = [q for q, s in enumerate(row) if s >= top - near_tie * max(1.0, abs(top))]
        if len(candidates) == 1:
            best.append(candidates[0])
            continue
        values = {q: exact[run, q] for q in candidates}
        peak = max(values.values())
        tied = [q for q in candidates if values[q] >= peak - EXACT_TIE * max(1, abs(peak))]
        best.append(min(tied) if tied else candidates[0])
    return np.array(best)


@pytest.mark.parametrize("seed", range(6))
def test_best_queries_follows_the_rule_run_by_run(seed):
    rng = np.random.default_rng(seed)
    runs, queries = 9, 40
    exact = rng.uniform(0.5, 0.6, size=(runs, queries))
    exact[:, rng.integers(0, queries, 5)] = 0.6  # exact ties: the lowest index must win
    exact[2, 7] = 0.6 + 0.3 * EXACT_TIE  # tied with 0.6 within EXACT_TIE
    scores = exact + rng.normal(scale=1e-7, size=exact.shape)  # float32-like rounding
    scores[3] = -np.inf
    scores[3, 11] = 0.1  # one query left: no re-scoring
    scores[4, :20] = -np.inf  # asked queries
    asked = []

    def exact_scores(r, q):
        asked.append((r.copy(), q.copy()))
        return exact[r, q]

    got = best_queries(scores, 1e-6, exact_scores)
    np.testing.assert_array_equal(got, _loop(scores, 1e-6, exact))
    ((r, q),) = asked
    assert 3 not in r and np.all(q[r == 4] >= 20)
    # no near-ties at all: no re-scoring
    spread = np.arange(queries, dtype=float)[None].repeat(2, 0)
    assert list(best_queries(spread, 1e-6, lambda r, q: pytest.fail("re-scored"))) == [39, 39]


def _beliefs(rng, num_runs, num_hypotheses):
    beliefs = rng.dirichlet(np.full(num_hypotheses, 0.5), size=num_runs)
    beliefs[1, 5:] = 0.0  # concentrated: read by gathering the few live hypotheses
    beliefs[1] /= beliefs[1].sum()
    beliefs[2, 3] = 1e-30  # negligible weights count as zero
    return beliefs


def test_pair_scores_are_the_single_run_scores_bit_for_bit():
    # 203 hypotheses and 15 moments: neither a multiple of the 8 doubles in 64 bytes
    model = ObservationModel("rich", beta_c=3.0, beta_f=2.0)
    p = make_problem(51, 203, 7, 60)
    scorer = PoolScorer(p.hypotheses, p.delta_phi, model, "information_gain")
    beliefs = _beliefs(np.random.default_rng(52), 5, 203)
    rng = np.random.default_rng(53)
    runs = np.repeat(np.arange(5), 12)
    queries = rng.integers(0, 60, runs.size)
    batch = scorer.exact_pair_scores(beliefs, runs, queries)
    for run in range(5):
        mine = runs == run
        alone = scorer.exact_scores(beliefs[run], queries[mine])
        np.testing.assert_array_equal(batch[mine], alone)
        # and whatever else shares the batch
        few = scorer.exact_pair_scores(beliefs, runs[mine][:3], queries[mine][:3])
        np.testing.assert_array_equal(few, alone[:3])
    # the float64 copies made a slice of the union at a time give the same bits
    from richpref.learning import scoring

    saved, scoring.EXACT_ROWS_BYTES = scoring.EXACT_ROWS_BYTES, 1
    try:
        np.testing.assert_array_equal(scorer.exact_pair_scores(beliefs, runs, queries), batch)
    finally:
        scoring.EXACT_ROWS_BYTES = saved
    exact = PoolScorer(p.hypotheses, p.delta_phi, model, "information_gain", dtype=np.float64)
    reference = [
        exact.exact_scores(beliefs[r], np.array([q])) for r, q in zip(runs, queries, strict=True)
    ]
    np.testing.assert_allclose(batch, np.concatenate(reference), rtol=0, atol=2e-7)


@pytest.mark.parametrize("kernel", ["numpy", "jax"])
def test_streamed_exact_scores_do_not_depend_on_the_other_queries(kernel):
    """Without a table, the fused float64 kernel sums each query in a fixed order."""
    if kernel == "jax":
        pytest.importorskip("jax")
    model = ObservationModel("rich", beta_c=3.0, beta_f=2.0, feature_score="signed")
    p = make_problem(54, 203, 7, 300)
    scorer = PoolScorer(p.hypotheses, p.delta_phi, model, "disagreement", memory_budget=0)
    assert scorer.stream_kernel in ("fused", "fused-numpy")
    belief = _beliefs(np.random.default_rng(55), 3, 203)[0]
    everything = scorer.exact_scores(belief, np.arange(300))
    for position in (0, 7, 150, 299):
        alone = scorer.exact_scores(belief, np.array([position]))
        assert alone[0] == everything[position]
    reversed_ = scorer.exact_scores(belief, np.arange(300)[::-1])
    np.testing.assert_array_equal(reversed_[::-1], everything)


def test_a_run_chooses_the_same_queries_alone_and_in_a_large_batch():
    """The batched path (union of candidates converted once, pairs query by query)."""
    from richpref.learning.observation import sample_answer

    model = ObservationModel("rich", beta_c=5.0, beta_f=2.5)
    p = make_problem(61, 301, 6, 150)
    # every query twice: exact ties at every step, so every run re-scores through the union
    pool = np.vstack([p.delta_phi, p.delta_phi[::-1]])
    truths = np.arange(24) * 12
    batch = Learner(p.hypotheses, pool, model, num_runs=24, seed=list(range(24)))
    alone = [Learner(p.hypotheses, pool, model, seed=s) for s in (0, 7, 23)]
    calls = []
    exact_pair_scores = batch._scorer.exact_pair_scores
    batch._scorer.exact_pair_scores = lambda *a: calls.append(a[1].size) or exact_pair_scores(*a)
    rng = [np.random.default_rng(100 + r) for r in range(24)]
    for _ in range(8):
        queries = batch.select()
        for learner, r in zip(alone, (0, 7, 23), strict=True):
            assert learner.select() == queries[r]
        answers = [
            sample_answer(model, p.hypotheses[truths[r]], pool[queries[r]], rng[r])
            for r in range(24)
        ]
        choices = np.array([int(a[0]) for a in answers])
        features = np.array([int(a[1]) for a in answers])
        batch.observe(choices, features)
        for learner, r in zip(alone, (0, 7, 23), strict=True):
            learner.observe(int(choices[r]), int(features[r]))
    assert len(calls) == 8 and min(calls) >= 24  # every step re-scores through the union


def test_best_queries_with_nan_exact_scores_takes_the_first_candidate():
    """As the per-run rule always did: a NaN peak ties nothing, the first candidate stays."""
    scores = np.array([[0.5, 0.5, 0.1, 0.5], [0.3, 0.3, 0.3, 0.0]])
    exact = np.array([[np.nan, 0.9, 0.0, 0.95], [0.1, 0.2, 0.2, 0.0]])
    got = best_queries(scores, 1e-6, lambda r, q: exact[r, q])
    np.testing.assert_array_equal(got, _loop(scores, 1e-6, exact))
    assert list(got) == [0, 1]
    every = np.full_like(exact, np.nan)
    assert list(best_queries(scores, 1e-6, lambda r, q: every[r, q])) == [0, 0]


def test_best_queries_with_infinite_and_equal_scores():
    scores = np.array([[0.5, 0.5, 0.5], [-math.inf, 0.2, 0.2]])
    got = best_queries(scores, 1e-6, lambda r, q: np.zeros(r.size))
    assert list(got) == [0, 1]
