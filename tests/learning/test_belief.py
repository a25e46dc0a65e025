"""The belief and its update, eq. 2, against brute-force products; numerical robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from richpref.learning import (
    NO_FEATURE,
    ImpossibleObservationError,
    ObservationModel,
    belief,
    observation_log_likelihood,
    sample_answer,
)

from . import reference as ref
from .conftest import make_problem, unit_rows

TOL = 1e-9


def _answers(model, problem, truth, n, seed, skip_every=3):
    """n answers drawn from the model for hypothesis ``truth``; every few rich ones skipped."""
    rng = np.random.default_rng(seed)
    queries = rng.integers(0, len(problem.delta_phi), n)
    out = []
    for i, q in enumerate(queries):
        c, f = sample_answer(model, problem.hypotheses[truth], problem.delta_phi[q], rng)
        if model.is_rich and i % skip_every == 1:
            f = NO_FEATURE  # "I don't know": updates with P(c) only
        out.append((int(q), c, f))
    return out


def _update_all(model, problem, prior_probs, answers):
    log_b = belief.from_probabilities(prior_probs)
    for q, c, f in answers:
        log_lik = observation_log_likelihood(
            model,
            problem.hypotheses,
            problem.delta_phi[[q]],
            np.array([c]),
            np.array([f]),
        )[0]
        log_b = belief.update(log_b, log_lik)
    return log_b


def test_update_eq2_over_several_answers(problem, any_model):
    answers = _answers(any_model, problem, truth=2, n=10, seed=4)
    assert any(f == NO_FEATURE for _, _, f in answers) or not any_model.is_rich
    log_b = _update_all(any_model, problem, problem.belief, answers)
    ref_answers = [(problem.delta_phi[q].tolist(), c, f) for q, c, f in answers]
    expected = ref.posterior(any_model, problem.hyp_lists(), problem.belief.tolist(), ref_answers)
    np.testing.assert_allclose(np.exp(log_b), expected, rtol=0, atol=TOL)
    assert logsumexp(log_b) == pytest.approx(0.0, abs=1e-12)


def test_update_eq2_in_log_space(problem):
    # Many sharp answers: probabilities would be tiny, log posteriors must still match.
    model = ObservationModel("rich", beta_c=8.0, beta_f=5.0, feature_score="paper")
    answers = _answers(model, problem, truth=0, n=25, seed=9)
    log_b = _update_all(model, problem, problem.belief, answers)
    ref_answers = [(problem.delta_phi[q].tolist(), c, f) for q, c, f in answers]
    expected = ref.log_posterior(model, problem.hyp_lists(), problem.belief.tolist(), ref_answers)
    np.testing.assert_allclose(log_b, expected, rtol=1e-12, atol=TOL)


def test_batched_update_is_per_run(problem):
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.0, feature_score="signed")
    num_runs = 4
    rng = np.random.default_rng(0)
    priors = rng.dirichlet(np.ones(len(problem.hypotheses)), size=num_runs)
    log_b = belief.from_probabilities(priors)
    all_answers = [_answers(model, problem, truth=r, n=6, seed=r) for r in range(num_runs)]
    for step in range(6):
        q, c, f = (np.array([all_answers[r][step][k] for r in range(num_runs)]) for k in range(3))
        log_lik = observation_log_likelihood(model, problem.hypotheses, problem.delta_phi[q], c, f)
        log_b = belief.update(log_b, log_lik)
    for r in range(num_runs):
        ref_answers = [(problem.delta_phi[q].tolist(), c, f) for q, c, f in all_answers[r]]
        expected = ref.posterior(model, problem.hyp_lists(), priors[r].tolist(), ref_answers)
        np.testing.assert_allclose(np.exp(log_b[r]), expected, rtol=0, atol=TOL)


@settings(max_examples=25, deadline=None, database=None)
@given(
    seed=st.integers(0, 10_000),
    kind=st.sampled_from(["magnitude", "paper", "signed"]),
    beta=st.sampled_from([0.5, 2.0, 20.0, math.inf]),
    data=st.data(),
)
def test_posterior_does_not_depend_on_answer_order(seed, kind, beta, data):
    p = make_problem(seed, 10, 4, 8)
    model = ObservationModel("rich", beta_c=beta, beta_f=beta, feature_score=kind)
    answers = _answers(model, p, truth=seed % 10, n=8, seed=seed)
    order = data.draw(st.permutations(range(len(answers))))
    a = _update_all(model, p, p.belief, answers)
    b = _update_all(model, p, p.belief, [answers[i] for i in order])
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
    np.testing.assert_allclose(np.exp(a), np.exp(b), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "model",
    [
        ObservationModel("rich", beta_c=math.inf, beta_f=math.inf),
        ObservationModel("comparison", beta_c=math.inf),
        ObservationModel("rich", beta_c=50.0, beta_f=50.0),
        ObservationModel("rich", beta_c=50.0, beta_f=50.0, feature_score="signed"),
    ],
    ids=["oracle-rich", "oracle-comparison", "beta50", "beta50-signed"],
)
def test_hundreds_of_answers_do_not_underflow(model):
    rng = np.random.default_rng(2)
    hypotheses = unit_rows(rng, 40, 4)
    pool = rng.normal(size=(50, 4))
    truth = 7
    # The user is an oracle for oracle models, a much noisier user (beta 1) otherwise, so a
    # beta-50 learner keeps seeing answers it finds very unlikely.
    user = model if math.isinf(model.beta_c) else ObservationModel("rich", 1.0, 1.0)
    log_b = belief.uniform(len(hypotheses))
    for _ in range(400):
        q = int(rng.integers(len(pool)))
        c, f = sample_answer(user, hypotheses[truth], pool[q], rng)
        if not model.is_rich:
            f = NO_FEATURE
        log_lik = observation_log_likelihood(
            model, hypotheses, pool[[q]], np.array([c]), np.array([f])
        )[0]
        log_b = belief.update(log_b, log_lik)
        assert not np.any(np.isnan(log_b))
        assert logsumexp(log_b) == pytest.approx(0.0, abs=1e-12)
    probs = belief.probabilities(log_b)
    assert probs.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.isfinite(probs))
    if math.isinf(model.beta_c):
        assert np.isfinite(log_b[truth])  # an oracle never eliminates its own truth


def test_uniform_and_from_probabilities():
    np.testing.assert_allclose(np.exp(belief.uniform(5)), [0.2] * 5, rtol=0, atol=1e-15)
    assert belief.uniform(5, 3).shape == (3, 5)
    log_b = belief.from_probabilities(np.array([2.0, 0.0, 6.0]))
    np.testing.assert_allclose(np.exp(log_b), [0.25, 0.0, 0.75], rtol=0, atol=1e-15)
    assert log_b[1] == -np.inf


@pytest.mark.parametrize(
    "weights, message",
    [
        ([1.0, -1.0], "non-negative"),
        ([1.0, np.nan], "finite"),
        ([0.0, 0.0], "not all be zero"),
    ],
)
def test_from_probabilities_rejects_bad_weights(weights, message):
    with pytest.raises(ValueError, match=message):
        belief.from_probabilities(np.array(weights))


def test_update_with_impossible_answer_raises():
    log_b = belief.from_probabilities(np.array([0.5, 0.5, 0.0]))
    with pytest.raises(ImpossibleObservationError, match="zero probability"):
        belief.update(log_b, np.array([-np.inf, -np.inf, 0.0]))
    assert issubclass(ImpossibleObservationError, ValueError)


def test_summaries_against_loops():
    rng = np.random.default_rng(3)
    hypotheses = unit_rows(rng, 6, 3)
    probs = rng.dirichlet(np.ones(6), size=2)
    probs[1, 2] = 0.0
    probs[1] /= probs[1].sum()
    log_b = belief.from_probabilities(probs)
    for r in range(2):
        p = probs[r].tolist()
        assert belief.entropy(log_b)[r] == pytest.approx(ref.entropy(p), abs=1e-12)
        assert belief.map_index(log_b)[r] == ref.argmax_first(p)
        mean = [
            sum(w * h[k] for w, h in zip(p, hypotheses.tolist(), strict=True)) for k in range(3)
        ]
        np.testing.assert_allclose(belief.mean(log_b, hypotheses)[r], mean, atol=1e-12)
        ess = 1.0 / sum(w * w for w in p)
        assert belief.effective_sample_size(log_b)[r] == pytest.approx(ess, rel=1e-12)
    assert belief.map_index(np.log(np.array([0.4, 0.2, 0.4]))) == 0  # the first of ties


# ---------------------------------------------------------------- replay


def test_replay_eq2_matches_loops(problem, any_model):
    answers = _answers(any_model, problem, truth=1, n=9, seed=6)
    q, c, f = (np.array([a[k] for a in answers]) for k in range(3))
    log_b = belief.replay(any_model, problem.hypotheses, problem.delta_phi, q, c, f)
    assert log_b.shape == (len(problem.hypotheses),)
    ref_answers = [(problem.delta_phi[i].tolist(), int(ci), int(fi)) for i, ci, fi in answers]
    uniform = [1.0 / len(problem.hypotheses)] * len(problem.hypotheses)
    expected = ref.posterior(any_model, problem.hyp_lists(), uniform, ref_answers)
    np.testing.assert_allclose(np.exp(log_b), expected, rtol=0, atol=TOL)
    # with a prior: the same as updating answer by answer from it
    log_prior = belief.from_probabilities(problem.belief)
    with_prior = belief.replay(any_model, problem.hypotheses, problem.delta_phi, q, c, f, log_prior)
    np.testing.assert_array_equal(
        with_prior, _update_all(any_model, problem, problem.belief, answers)
    )


def test_replay_in_pieces_equals_replay_at_once(problem):
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.0, feature_score="signed")
    q, c, f = (np.array(x) for x in zip(*_answers(model, problem, 0, 8, seed=2), strict=True))
    args = (model, problem.hypotheses, problem.delta_phi)
    whole = belief.replay(*args, q, c, f)
    first = belief.replay(*args, q[:3], c[:3], f[:3])
    np.testing.assert_array_equal(belief.replay(*args, q[3:], c[3:], f[3:], first), whole)
    np.testing.assert_array_equal(
        belief.replay(*args, q[:0], c[:0], f[:0]), belief.uniform(len(problem.hypotheses))
    )


def test_batched_replay_is_separate_replays_bit_for_bit():
    p = make_problem(21, 30, 4, 25)
    model = ObservationModel("rich", beta_c=3.0, beta_f=2.0, epsilon=0.05)
    rng = np.random.default_rng(4)
    num_runs, steps = 7, 12
    queries = rng.integers(0, 25, (num_runs, steps))
    choices = rng.integers(0, 2, (num_runs, steps))
    features = rng.integers(-1, 4, (num_runs, steps))
    batch = belief.replay(model, p.hypotheses, p.delta_phi, queries, choices, features)
    assert batch.shape == (num_runs, 30)
    for r in range(num_runs):
        alone = belief.replay(model, p.hypotheses, p.delta_phi, queries[r], choices[r], features[r])
        np.testing.assert_array_equal(batch[r], alone)
        pair = belief.replay(
            model,
            p.hypotheses,
            p.delta_phi,
            queries[r : r + 2],
            choices[r : r + 2],
            features[r : r + 2],
        )
        np.testing.assert_array_equal(pair[0], alone)


def test_replay_raises_for_impossible_and_malformed_answers():
    hypotheses = np.array([[1.0, 0.0], [0.6, 0.8]])
    pool = np.array([[1.0, 0.1]])  # every hypothesis prefers A
    oracle = ObservationModel("comparison", beta_c=math.inf)
    with pytest.raises(ImpossibleObservationError, match="zero probability in run \\(0,\\)"):
        belief.replay(oracle, hypotheses, pool, [0], [1], [NO_FEATURE])
    with pytest.raises(ValueError, match="comparison-only queries; feature must be None"):
        belief.replay(oracle, hypotheses, pool, [0], [0], [1])
    with pytest.raises(ValueError, match=r"queries must lie in \[0, 1\)"):
        belief.replay(oracle, hypotheses, pool, [1], [0], [NO_FEATURE])
    with pytest.raises(ValueError, match=r"choice must have shape \(2,\)"):
        belief.replay(oracle, hypotheses, pool, [0, 0], [0], [NO_FEATURE, NO_FEATURE])
    with pytest.raises(ValueError, match="queries must be"):
        belief.replay(oracle, hypotheses, pool, 0, 0, NO_FEATURE)


# ------------------------------------------------------------ the state, as data


def test_a_state_observes_what_replay_gives_and_leaves_its_argument_alone(problem, any_model):
    runs = 3
    state = belief.init_state(len(problem.hypotheses), len(problem.delta_phi), runs)
    assert state.log_belief.shape == (runs, len(problem.hypotheses))
    assert not state.asked.any() and state.num_observed == 0
    per_run = [_answers(any_model, problem, truth=r, n=6, seed=10 + r) for r in range(runs)]
    for step in range(6):
        q, c, f = (np.array([per_run[r][step][k] for r in range(runs)]) for k in range(3))
        before = (state.log_belief.copy(), state.asked.copy())
        after = belief.observe(state, any_model, problem.hypotheses, problem.delta_phi, q, c, f)
        np.testing.assert_array_equal(state.log_belief, before[0])  # pure: no mutation
        np.testing.assert_array_equal(state.asked, before[1])
        assert after.num_observed == step + 1
        assert after.asked[np.arange(runs), q].all()
        state = after
    for r in range(runs):
        q, c, f = (np.array([a[k] for a in per_run[r]]) for k in range(3))
        expected = belief.replay(any_model, problem.hypotheses, problem.delta_phi, q, c, f)
        np.testing.assert_array_equal(state.log_belief[r], expected)
        assert state.asked[r].sum() == len(set(q.tolist()))
    np.testing.assert_allclose(state.probabilities.sum(axis=1), 1.0, atol=1e-12)


def test_a_query_outside_the_pool_marks_nothing(problem):
    model = ObservationModel("comparison", beta_c=2.0)
    state = belief.init_state(len(problem.hypotheses), len(problem.delta_phi), 2)
    outside = np.stack([problem.delta_phi[0] * 0.5, problem.delta_phi[1] * 2.0])
    after = belief.observe(
        state,
        model,
        problem.hypotheses,
        outside,
        np.arange(2),
        [0, 1],
        [NO_FEATURE] * 2,
        asked=np.array([-1, len(problem.delta_phi) - 1]),
    )
    assert after.asked.sum() == 1 and after.asked[1, -1]
    np.testing.assert_array_equal(
        after.log_belief[0],
        belief.replay(model, problem.hypotheses, outside, [0], [0], [NO_FEATURE]),
    )


def test_an_impossible_answer_leaves_the_state_as_it_was():
    hypotheses = np.array([[1.0, 0.0], [0.6, 0.8]])
    pool = np.array([[1.0, 0.1]])  # every hypothesis prefers A
    model = ObservationModel("comparison", beta_c=math.inf)
    state = belief.init_state(2, 1)
    with pytest.raises(ImpossibleObservationError):
        belief.observe(state, model, hypotheses, pool, np.array([0]), [1], [NO_FEATURE])
    assert state.num_observed == 0 and not state.asked.any()
    np.testing.assert_array_equal(state.log_belief, belief.uniform(2, 1))
