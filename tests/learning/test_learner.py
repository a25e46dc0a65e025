"""The learner end to end: selection, batching, oracle and noisy users, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from richpref.learning import (
    NO_FEATURE,
    ImpossibleObservationError,
    Learner,
    ObservationModel,
    PoolScorer,
    sample_answer,
)

from . import reference as ref
from .conftest import make_problem, unit_rows

SELECTORS = ["volume_removal", "skip_volume_removal", "information_gain", "disagreement"]
SKIP_MODEL = ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.08)


def _toy(seed=0, num_h=30, num_f=4, num_q=40):
    rng = np.random.default_rng(seed)
    return unit_rows(rng, num_h, num_f), rng.normal(size=(num_q, num_f)) * rng.uniform(
        0.1, 1.5, size=(num_q, 1)
    )


# ---------------------------------------------------------------- selection


@pytest.mark.parametrize(
    "name, model",
    [
        ("volume_removal", ObservationModel("comparison", beta_c=1.5)),
        ("volume_removal", ObservationModel("rich", beta_c=2.0, beta_f=1.5)),
        ("skip_volume_removal", SKIP_MODEL),
        ("information_gain", ObservationModel("rich", 2.0, 1.5, "signed", epsilon=0.08)),
        ("information_gain", ObservationModel("rich", math.inf, math.inf)),
    ],
)
def test_select_is_the_argmax_of_the_reference_score_among_unasked(name, model):
    p = make_problem(40, 10, 4, 12)
    learner = Learner(p.hypotheses, p.delta_phi, model, name, prior=p.belief, dtype=np.float64)
    fn = {
        "volume_removal": ref.volume_removal,
        "skip_volume_removal": ref.skip_volume_removal,
        "information_gain": ref.information_gain,
    }[name]
    rng = np.random.default_rng(0)
    asked = []
    for _ in range(6):
        belief = learner.probabilities.tolist()
        scores = [fn(model, p.hyp_lists(), belief, d) for d in p.delta_phi.tolist()]
        unasked = [q for q in range(len(scores)) if q not in asked]
        best = max(unasked, key=lambda q: (scores[q], -q))
        np.testing.assert_allclose(
            learner.scores()[unasked], [scores[q] for q in unasked], rtol=0, atol=1e-9
        )
        q = learner.select()
        assert q == best
        asked.append(q)
        c, f = sample_answer(model, p.hypotheses[3], p.delta_phi[q], rng)
        learner.observe(c, f if model.is_rich else None)
    assert np.all(learner.scores()[asked] == -np.inf)


@pytest.mark.parametrize("acquisition", [*SELECTORS, "random"])
def test_never_reasks_and_raises_when_exhausted(acquisition):
    hypotheses, pool = _toy(num_q=7)
    model = SKIP_MODEL
    for num_runs in (None, 3):
        learner = Learner(hypotheses, pool, model, acquisition, num_runs=num_runs)
        seen = []
        for step in range(7):
            q = np.atleast_1d(learner.select())
            seen.append(q)
            runs = len(q)
            choice = np.zeros(runs, dtype=int) if num_runs else 0
            learner.observe(choice, None)
            assert learner.num_observed == step + 1
        seen = np.array(seen)  # (7, runs)
        for r in range(seen.shape[1]):
            assert sorted(seen[:, r].tolist()) == list(range(7))
        assert learner.asked.all()
        with pytest.raises(RuntimeError, match="exhausted"):
            learner.select()


def test_equal_scores_pick_the_lowest_index():
    hypotheses, pool = _toy(num_q=10)
    scorer_model = ObservationModel("rich", 2.0, 2.0)
    best = int(np.argmax(Learner(hypotheses, pool, scorer_model, dtype=np.float64).scores()))
    # duplicate the best query at a lower and a higher index: identical scores
    pool2 = np.vstack([pool[:2], pool[best], pool])
    learner = Learner(hypotheses, pool2, scorer_model, dtype=np.float64)
    assert learner.select() == 2
    learner.observe(0, 1)
    assert learner.asked[0, 2] and not learner.asked[0, 3 + best]  # the copy is a new query


def test_random_selection_is_reproducible_for_a_seed():
    hypotheses, pool = _toy(num_q=50)
    model = ObservationModel("rich", 2.0, 2.0)

    def run(seed, num_runs=None):
        learner = Learner(hypotheses, pool, model, "random", seed=seed, num_runs=num_runs)
        out = []
        for _ in range(12):
            q = learner.select()
            out.append(np.atleast_1d(q).tolist())
            learner.observe(np.zeros(len(out[-1]), int) if num_runs else 0, None)
        return out

    assert run(5) == run(5)
    assert run(5) != run(6)
    batch = np.array(run(5, num_runs=4))
    assert batch.tolist() == np.array(run(5, num_runs=4)).tolist()
    assert len({tuple(batch[:, r]) for r in range(4)}) == 4  # independent streams per run
    with pytest.raises(ValueError, match="no scores"):
        Learner(hypotheses, pool, model, "random").scores()


# ---------------------------------------------------------------- batching


@pytest.mark.parametrize("name", SELECTORS)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_batched_learner_equals_separate_learners(name, dtype):
    hypotheses, pool = _toy(seed=3, num_h=25, num_q=30)
    model = SKIP_MODEL
    num_runs = 5
    rng = np.random.default_rng(1)
    priors = rng.dirichlet(np.ones(25), size=num_runs)
    truths = [0, 4, 9, 4, 17]
    batch = Learner(hypotheses, pool, model, name, num_runs=num_runs, prior=priors, dtype=dtype)
    singles = [
        Learner(hypotheses, pool, model, name, prior=priors[r], dtype=dtype)
        for r in range(num_runs)
    ]
    users = [np.random.default_rng(100 + r) for r in range(num_runs)]
    for _ in range(12):
        qb = batch.select()
        qs = [s.select() for s in singles]
        assert qb.tolist() == qs
        answers = [
            sample_answer(model, hypotheses[truths[r]], pool[qs[r]], users[r])
            for r in range(num_runs)
        ]
        choices = np.array([a[0] for a in answers])
        features = np.array([a[1] for a in answers])
        batch.observe(choices, features)
        for r, s in enumerate(singles):
            s.observe(int(choices[r]), None if features[r] == NO_FEATURE else int(features[r]))
        for r, s in enumerate(singles):
            np.testing.assert_array_equal(batch.log_belief[r], s.log_belief[0])
            np.testing.assert_array_equal(batch.asked[r], s.asked[0])
    assert batch.probabilities.shape == (num_runs, 25)
    assert singles[0].probabilities.shape == (25,)


def test_shared_scorer_gives_the_same_run():
    hypotheses, pool = _toy(seed=2)
    model = ObservationModel("rich", 2.0, 2.0)
    scorer = PoolScorer(hypotheses, pool, model, "information_gain")
    a = Learner(None, None, model, "information_gain", scorer=scorer)
    b = Learner(hypotheses, pool, model, "information_gain")
    for _ in range(5):
        q = a.select()
        assert q == b.select()
        a.observe(1, 2)
        b.observe(1, 2)
    np.testing.assert_array_equal(a.log_belief, b.log_belief)
    with pytest.raises(ValueError, match="scorer is for"):
        Learner(None, None, model, "volume_removal", scorer=scorer)
    with pytest.raises(ValueError, match="scorer models"):
        Learner(None, None, ObservationModel("rich", 1.0, 2.0), "information_gain", scorer=scorer)


def test_observe_with_explicit_query_and_prior_matches_loops():
    p = make_problem(9, 8, 3, 6)
    model = ObservationModel("rich", 1.5, 2.5, "paper")
    learner = Learner(p.hypotheses, p.delta_phi, model, "random", prior=p.belief * 3.0)
    answers = [(4, 0, 2), (1, 1, None), (4, 1, 0), (0, 0, NO_FEATURE)]
    for q, c, f in answers:
        learner.observe(c, f, query_index=q)
    ref_answers = [
        (p.delta_phi[q].tolist(), c, NO_FEATURE if f is None else f) for q, c, f in answers
    ]
    expected = ref.posterior(model, p.hyp_lists(), p.belief.tolist(), ref_answers)
    np.testing.assert_allclose(learner.probabilities, expected, rtol=0, atol=1e-9)
    assert learner.asked[0].tolist() == [True, True, False, False, True, False]
    assert [o.queries.tolist() for o in learner.history] == [[4], [1], [4], [0]]


# ---------------------------------------------------------------- users


@pytest.mark.parametrize(
    "model",
    [
        ObservationModel("comparison", beta_c=math.inf),
        ObservationModel("rich", beta_c=math.inf, beta_f=math.inf),
        ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score="paper"),
        ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, feature_score="signed"),
        ObservationModel("rich", beta_c=math.inf, beta_f=math.inf, epsilon=0.05),
    ],
    ids=["comparison", "magnitude", "paper", "signed", "skip"],
)
@pytest.mark.parametrize("acquisition", ["volume_removal", "information_gain", "random"])
def test_oracle_user_never_eliminates_its_truth(model, acquisition):
    hypotheses, pool = _toy(seed=5, num_h=40, num_q=60)
    truths = np.arange(0, 40, 3)
    learner = Learner(hypotheses, pool, model, acquisition, num_runs=len(truths))
    rng = np.random.default_rng(0)
    previous = learner.probabilities[np.arange(len(truths)), truths]
    for _ in range(40):
        queries = learner.select()
        answers = [
            sample_answer(model, hypotheses[t], pool[q], rng)
            for t, q in zip(truths, queries, strict=True)
        ]
        learner.observe(np.array([a[0] for a in answers]), np.array([a[1] for a in answers]))
        p_truth = learner.probabilities[np.arange(len(truths)), truths]
        assert np.all(p_truth > 0)
        # without ties, every surviving hypothesis has likelihood 0 or 1: P(truth) never drops
        assert np.all(p_truth >= previous * (1 - 1e-12))
        previous = p_truth
    assert np.mean(previous) > 0.2  # and the oracle's answers did teach something


@pytest.mark.parametrize("query", ["comparison", "rich"])
def test_noisy_user_raises_p_truth_on_average(query):
    rng = np.random.default_rng(123)
    hypotheses, pool = unit_rows(rng, 40, 4), rng.normal(size=(80, 4))
    model = ObservationModel(query, beta_c=2.0, beta_f=2.0)
    num_runs = 30
    truths = np.random.default_rng(7).integers(0, 40, num_runs)
    learner = Learner(hypotheses, pool, model, num_runs=num_runs)
    users = [np.random.default_rng(seed) for seed in range(num_runs)]
    start = learner.probabilities[np.arange(num_runs), truths]
    for _ in range(15):
        queries = learner.select()
        answers = [
            sample_answer(model, hypotheses[t], pool[q], u)
            for t, q, u in zip(truths, queries, users, strict=True)
        ]
        learner.observe(np.array([a[0] for a in answers]), np.array([a[1] for a in answers]))
    end = learner.probabilities[np.arange(num_runs), truths]
    np.testing.assert_allclose(start, 1 / 40)
    standard_error = end.std(ddof=1) / math.sqrt(num_runs)
    assert end.mean() - 4 * standard_error > start.mean()
    assert end.mean() > 4 * start.mean()


@pytest.mark.parametrize(
    "model, user",
    [
        (ObservationModel("rich", math.inf, math.inf), None),
        (ObservationModel("rich", 50.0, 50.0), ObservationModel("rich", 1.0, 1.0)),
        (ObservationModel("comparison", 50.0), ObservationModel("comparison", 1.0)),
    ],
    ids=["oracle", "beta50-rich", "beta50-comparison"],
)
def test_hundreds_of_answers_keep_the_belief_normalised(model, user):
    hypotheses, pool = _toy(seed=8, num_h=30, num_q=320)
    user = user or model
    learner = Learner(hypotheses, pool, model, "random", num_runs=3, seed=1)
    rng = np.random.default_rng(2)
    truths = [1, 2, 3]
    for _ in range(300):
        queries = learner.select()
        answers = [
            sample_answer(user, hypotheses[t], pool[q], rng)
            for t, q in zip(truths, queries, strict=True)
        ]
        learner.observe(np.array([a[0] for a in answers]), np.array([a[1] for a in answers]))
    assert not np.any(np.isnan(learner.log_belief))
    np.testing.assert_allclose(logsumexp(learner.log_belief, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(learner.probabilities.sum(axis=1), 1.0, atol=1e-12)
    # scoring the final belief is still finite
    assert np.all(np.isfinite(PoolScorer(hypotheses, pool, model).scores(learner.probabilities)))


# ---------------------------------------------------------------- errors


def test_impossible_observation_for_an_oracle_learner():
    hypotheses = np.array([[1.0, 0.0], [0.6, 0.8], [0.8, -0.6]])
    pool = np.array([[1.0, 0.1], [0.0, 1.0]])  # query 0: every hypothesis prefers A
    learner = Learner(hypotheses, pool, ObservationModel("comparison", beta_c=math.inf))
    before = learner.log_belief.copy()
    with pytest.raises(ImpossibleObservationError, match="zero probability"):
        learner.observe(1, query_index=0)
    np.testing.assert_array_equal(learner.log_belief, before)  # left unchanged
    assert not learner.asked.any() and learner.num_observed == 0
    learner.observe(0, query_index=0)  # the consistent answer is fine
    assert learner.num_observed == 1


def test_impossible_feature_answer_for_an_oracle_learner():
    hypotheses = np.array([[0.8, 0.6], [0.6, 0.8]])
    pool = np.array([[1.0, 0.0]])  # only feature 0 differs: an oracle never names feature 1
    learner = Learner(hypotheses, pool, ObservationModel("rich", math.inf, math.inf))
    learner.select()
    with pytest.raises(ImpossibleObservationError):
        learner.observe(0, 1)


@pytest.fixture
def rich_learner():
    hypotheses, pool = _toy(num_q=8)
    return Learner(hypotheses, pool, ObservationModel("rich", 2.0, 2.0))


def test_observe_without_select(rich_learner):
    with pytest.raises(ValueError, match="no query is pending"):
        rich_learner.observe(0, 1)
    rich_learner.select()
    rich_learner.observe(0, 1)
    with pytest.raises(ValueError, match="no query is pending"):
        rich_learner.observe(0, 1)  # each select() is answered once


CHOICE_ERROR = r"choice must be 0 \(A\) or 1 \(B\)"
FEATURE_ERROR = r"feature must be a feature index in \[0, 4\) or None \(no feature\)"


@pytest.mark.parametrize(
    "choice, feature, error, message",
    [
        (2, 1, ValueError, CHOICE_ERROR + "; got 2"),
        (-1, 1, ValueError, CHOICE_ERROR + "; got -1"),
        (0.5, 1, ValueError, CHOICE_ERROR + "; got 0.5"),
        (np.nan, 1, ValueError, CHOICE_ERROR + "; got nan"),
        (np.inf, 1, ValueError, CHOICE_ERROR + "; got inf"),
        ("A", 1, TypeError, CHOICE_ERROR + r", got 'A' \(answers are indices, not names\)"),
        (None, 1, TypeError, CHOICE_ERROR + ", got None"),
        ([0, 1], 1, ValueError, "choice must have shape"),
        (0, 4, ValueError, FEATURE_ERROR + "; got 4"),
        (0, -2, ValueError, FEATURE_ERROR + "; got -2"),
        (0, 1.5, ValueError, FEATURE_ERROR + "; got 1.5"),
        (0, np.nan, ValueError, FEATURE_ERROR + "; got nan"),
        (0, "speed", TypeError, FEATURE_ERROR + r", got 'speed' \(answers are indices, not names"),
        (0, [1, 2], ValueError, "feature must have shape"),
    ],
)
def test_observe_rejects_bad_answers(rich_learner, choice, feature, error, message):
    rich_learner.select()
    before = rich_learner.log_belief.copy()
    with pytest.raises(error, match=message):
        rich_learner.observe(choice, feature)
    np.testing.assert_array_equal(rich_learner.log_belief, before)
    assert rich_learner.num_observed == 0 and not rich_learner.asked.any()


def test_observe_rejects_bad_query(rich_learner):
    with pytest.raises(ValueError, match=r"query_index must lie in \[0, 8\)"):
        rich_learner.observe(0, 1, query_index=8)
    with pytest.raises(ValueError, match="query_index must hold integers"):
        rich_learner.observe(0, 1, query_index=1.5)
    with pytest.raises(TypeError, match="unexpected keyword argument 'query'"):
        rich_learner.observe(0, 1, query=1)  # the pool index is query_index (query: its kind)


def test_feature_answer_to_a_comparison_learner():
    hypotheses, pool = _toy(num_q=8)
    learner = Learner(hypotheses, pool, ObservationModel("comparison", beta_c=2.0))
    learner.select()
    with pytest.raises(ValueError, match="comparison-only queries; feature must be None"):
        learner.observe(0, 1)
    learner.observe(0, NO_FEATURE)  # -1 is "no feature", accepted
    learner.select()
    learner.observe(1)


def test_batched_observe_shapes():
    hypotheses, pool = _toy(num_q=8)
    learner = Learner(hypotheses, pool, ObservationModel("rich", 2.0, 2.0), num_runs=3)
    learner.select()
    with pytest.raises(ValueError, match=r"choice must have shape \(3,\)"):
        learner.observe([0, 1], [1, 1, 1])
    with pytest.raises(ValueError, match=r"feature must have shape \(3,\)"):
        learner.observe([0, 1, 0], [1, 1])
    learner.observe([0, 1, 0], [1, None, -1])
    assert learner.history[0].features.tolist() == [1, -1, -1]


def test_constructor_rejects_bad_input():
    hypotheses, pool = _toy(num_q=8)
    model = ObservationModel("rich", 2.0, 2.0)
    with pytest.raises(ValueError, match="unit norm"):
        Learner(hypotheses * 0.5, pool, model)
    with pytest.raises(ValueError, match=r"hypotheses must have 2 dimension"):
        Learner(hypotheses[0], pool, model)
    with pytest.raises(ValueError, match=r"delta_phi must have 2 dimension"):
        Learner(hypotheses, pool[0], model)
    with pytest.raises(ValueError, match="features per query"):
        Learner(hypotheses, pool[:, :2], model)
    with pytest.raises(ValueError, match="non-empty"):
        Learner(hypotheses[:0], pool, model)
    bad = hypotheses.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="hypotheses contains NaN"):
        Learner(bad, pool, model)
    bad = pool.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="delta_phi contains NaN or infinity"):
        Learner(hypotheses, bad, model)
    with pytest.raises(ValueError, match="unknown acquisition 'entropy'"):
        Learner(hypotheses, pool, model, "entropy")
    with pytest.raises(ValueError, match=r"skip_volume_removal .* needs a rich model with epsilon"):
        Learner(hypotheses, pool, model, "skip_volume_removal")
    with pytest.raises(ValueError, match="num_runs must be a positive integer"):
        Learner(hypotheses, pool, model, num_runs=0)
    with pytest.raises(ValueError, match="prior must have shape"):
        Learner(hypotheses, pool, model, prior=np.ones(3))
    with pytest.raises(ValueError, match="non-negative"):
        Learner(hypotheses, pool, model, prior=-np.ones(len(hypotheses)))
    with pytest.raises(TypeError, match="ObservationModel"):
        Learner(hypotheses, pool, "rich")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"query": "comparison", "epsilon": 0.1}, "only applies to rich queries"),
        ({"beta_c": -1.0}, r"beta_c must be in \[0, inf\]"),
        ({"beta_f": -0.5}, r"beta_f must be in \[0, inf\]"),
        ({"beta_c": math.nan}, r"beta_c must be in \[0, inf\]"),
        ({"beta_f": "high"}, "beta_f must be a number"),
        ({"beta_c": "5"}, "beta_c must be a number in .0, inf., got '5'"),
        ({"beta_c": True}, "beta_c must be a number in .0, inf., got True"),
        ({"beta_c": None}, "beta_c must be a number in .0, inf., got None"),
        ({"query": "rich", "epsilon": "0.1"}, "epsilon must be a number in .0, 1. or None"),
        ({"skip_lapse": "0"}, "skip_lapse must be a number"),
        ({"query": "feature"}, "query must be one of 'comparison', 'rich'; got 'feature'"),
        ({"query": None}, "query must be one of 'comparison', 'rich'; got None"),
        (
            {"feature_score": "abs"},
            "feature_score must be one of 'magnitude', 'paper', 'signed'; got 'abs'",
        ),
        ({"epsilon": 1.5}, r"epsilon must be in \[0, 1\]"),
        ({"epsilon": -0.1}, r"epsilon must be in \[0, 1\]"),
    ],
)
def test_observation_model_rejects_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ObservationModel(**kwargs)


def test_exact_ties_are_broken_the_same_batched_and_alone():
    # A pool where every query appears twice (and mirrored): exact score ties everywhere.
    rng = np.random.default_rng(5)
    hyps = rng.normal(size=(60, 4))
    hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
    base = rng.normal(size=(15, 4))
    pool = np.concatenate([base, -base, base])
    model = ObservationModel("rich", beta_c=3.0, beta_f=2.0)
    truths = [0, 7, 13, 21, 33]
    batched = Learner(hyps, pool, model, num_runs=len(truths))
    alone = [Learner(hyps, pool, model) for _ in truths]
    answer_rng = np.random.default_rng(0)
    for _ in range(10):
        queries = batched.select()
        singles = [learner.select() for learner in alone]
        np.testing.assert_array_equal(queries, singles)
        choices = answer_rng.integers(0, 2, size=len(truths))
        features = answer_rng.integers(0, 4, size=len(truths))
        batched.observe(choices, features)
        for learner, c, f in zip(alone, choices, features, strict=True):
            learner.observe(int(c), int(f))
    # Among exact ties the lowest index wins, so the duplicates (index >= 15) are never asked
    # while their first copy is unasked.
    first = batched.history[0].queries
    assert np.all(first < 15)


def test_near_ties_in_float32_scores_are_decided_exactly():
    rng = np.random.default_rng(6)
    hyps = rng.normal(size=(30, 3))
    hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
    q = rng.normal(size=(1, 3))
    pool = np.concatenate([q, q, 2 * q])  # queries 0 and 1 are identical: an exact tie
    learner = Learner(hyps, pool, ObservationModel("comparison", beta_c=2.0))
    exact = learner._scorer.exact_scores(learner.probabilities, np.arange(3))
    assert exact[0] == exact[1] != exact[2]
    # Rounding made the duplicate look better by 1e-7: the exact re-score restores the tie,
    # and the lowest index wins.
    fake = np.array([[exact[0], exact[0] + 1e-7, exact[2] - 1.0]])
    assert learner._best_queries(fake)[0] == 0


@pytest.mark.parametrize("acquisition", ["volume_removal", "information_gain"])
def test_exact_scores_leave_out_only_negligible_weights(acquisition):
    """Weights below 1e-18 of the largest move an exact score by far less than a tie."""
    from richpref.learning.scoring import NEGLIGIBLE_WEIGHT, PoolScorer

    rng = np.random.default_rng(8)
    hyps = unit_rows(rng, 40, 4)
    pool = rng.normal(size=(25, 4))
    model = ObservationModel("rich", beta_c=100.0, beta_f=100.0)
    scorer = PoolScorer(hyps, pool, model, acquisition, dtype=np.float64)
    belief = np.exp(-rng.uniform(0, 120, size=40))  # a sharp belief: most weights < 1e-18
    belief /= belief.sum()
    assert np.mean(belief <= NEGLIGIBLE_WEIGHT * belief.max()) > 0.5
    full = np.einsum("h,hqk->qk", belief, scorer.acquisition.moments(model, hyps, pool))
    expected = scorer.acquisition.score(model, full)
    np.testing.assert_allclose(scorer.exact_scores(belief, np.arange(25)), expected, atol=1e-14)
