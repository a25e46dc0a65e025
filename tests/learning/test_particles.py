"""The particle belief: eq. 2 on weights, resampling, MH rejuvenation, the particle learner."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from richpref.learning import (
    ACQUISITIONS,
    NO_FEATURE,
    ImpossibleObservationError,
    ObservationModel,
    ParticleConfig,
    ParticleLearner,
    close_mass,
    map_alignment,
    particles,
    sample_answer,
    score_queries,
)
from richpref.learning._math import logsumexp

from . import reference as ref
from .conftest import ALL_MODELS, unit_rows

NOISY = ObservationModel("rich", beta_c=2.0, beta_f=1.5)
SKIP = ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.08)
ORACLE = ObservationModel("comparison", beta_c=math.inf)
RICH_ORACLE = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf)


def _answers(model, truth, delta_phi, seed, skip_every=3):
    """Answers of a user with weights ``truth`` to every row of ``delta_phi``; some skipped."""
    rng = np.random.default_rng(seed)
    out = []
    for i, d in enumerate(delta_phi):
        c, f = sample_answer(model, truth, d, rng)
        if model.is_rich and i % skip_every == 1:
            f = NO_FEATURE
        out.append((c, f))
    return out


def _fibonacci_sphere(num: int) -> np.ndarray:
    """A quasi-uniform grid of ``num`` unit vectors in R^3, shape ``(num, 3)``."""
    i = np.arange(num) + 0.5
    z = 1.0 - 2.0 * i / num
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _history(delta_phi, answers) -> particles.AnswerHistory:
    choices, features = (np.array(a, dtype=np.int64) for a in zip(*answers, strict=True))
    return particles.AnswerHistory(np.asarray(delta_phi, dtype=np.float64), choices, features)


# ---------------------------------------------------------------- eq. 2 on the weights


@pytest.mark.parametrize("name", list(ALL_MODELS))
def test_reweighting_is_bayes_rule_on_fixed_particles(name):
    model = ALL_MODELS[name]
    rng = np.random.default_rng(3)
    points = unit_rows(rng, 40, 3)
    delta_phi = rng.normal(size=(6, 3)) * rng.uniform(0.2, 1.5, size=(6, 1))
    answers = _answers(model, points[7], delta_phi, seed=5)  # a particle's answers: possible
    belief = particles.from_particles(points)
    for d, (c, f) in zip(delta_phi, answers, strict=True):
        belief = particles.reweight(model, belief, d, c, f)
    expected = ref.posterior(
        model,
        points.tolist(),
        [1.0 / 40] * 40,
        [(d.tolist(), c, f) for d, (c, f) in zip(delta_phi, answers, strict=True)],
    )
    np.testing.assert_allclose(belief.weights, expected, rtol=0, atol=1e-12)
    assert logsumexp(belief.log_weights) == pytest.approx(0.0, abs=1e-12)
    # The unnormalised log posterior is the sum of the answers' log likelihoods (loops).
    unnormalised = [
        math.prod(
            ref.answer_likelihood(model, t, d.tolist(), c, f)
            for d, (c, f) in zip(delta_phi, answers, strict=True)
        )
        for t in points.tolist()
    ]
    np.testing.assert_allclose(np.exp(belief.log_posterior), unnormalised, rtol=1e-10, atol=0)
    assert belief.num_answers == 6 and belief.num_resamples == 0
    np.testing.assert_array_equal(belief.particles, points)  # reweighting never moves them


def test_update_without_degeneracy_is_reweighting():
    rng = np.random.default_rng(0)
    points = unit_rows(rng, 30, 3)
    delta_phi = rng.normal(size=3) * 0.3  # a weak answer: the ESS stays high
    config = ParticleConfig(resample_threshold=1e-6)
    reweighted = particles.reweight(NOISY, particles.from_particles(points), delta_phi, 0, 1)
    updated = particles.update(
        NOISY, particles.from_particles(points), delta_phi, 0, 1, rng=rng, config=config
    )
    np.testing.assert_array_equal(updated.log_weights, reweighted.log_weights)
    np.testing.assert_array_equal(updated.particles, points)


# ---------------------------------------------------------------- ESS and resampling


def test_effective_sample_size():
    belief = particles.from_particles(unit_rows(np.random.default_rng(0), 10, 2))
    assert belief.effective_sample_size == pytest.approx(10.0)
    w = np.random.default_rng(1).dirichlet(np.ones(10))
    assert belief._replace(log_weights=np.log(w)).effective_sample_size == pytest.approx(
        1.0 / np.sum(w**2)
    )
    one_hot = np.full(10, -np.inf)
    one_hot[3] = 0.0
    assert belief._replace(log_weights=one_hot).effective_sample_size == pytest.approx(1.0)


def test_systematic_resampling_counts_and_determinism():
    w = np.random.default_rng(2).dirichlet(np.ones(12) * 0.5)
    w[[4, 9]] = 0.0
    w /= w.sum()
    with np.errstate(divide="ignore"):
        log_w = np.log(w)
    n = w.size
    counts = []
    for seed in range(3000):
        idx = particles.systematic_resample(log_w, rng=np.random.default_rng(seed))
        assert idx.shape == (n,) and np.all(np.diff(idx) >= 0)
        count = np.bincount(idx, minlength=n)
        # Each particle gets floor(N w) or ceil(N w) copies; zero weights none.
        assert np.all((count == np.floor(n * w)) | (count == np.ceil(n * w)))
        counts.append(count)
    assert np.all(np.array(counts)[:, [4, 9]] == 0)
    # Preserved in expectation: E[count_n] = N w_n (each count's sd is at most 0.5).
    mean = np.mean(counts, axis=0)
    assert np.max(np.abs(mean - n * w)) < 5 * 0.5 / math.sqrt(3000)
    again = [particles.systematic_resample(log_w, rng=np.random.default_rng(7)) for _ in "ab"]
    np.testing.assert_array_equal(*again)
    # Unnormalised log weights give the same draw.
    shifted = particles.systematic_resample(log_w + 50.0, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(shifted, again[0])


class _TopUniform:
    """A generator stub whose uniform is the largest float below 1: positions round to 1.0."""

    def random(self, size=None):
        return np.nextafter(1.0, 0.0) if size is None else np.full(size, np.nextafter(1.0, 0.0))


def test_systematic_resampling_never_picks_a_zero_weight_at_the_end():
    log_w = np.log(np.array([0.2, 0.3, 0.5, 1e-300, 1e-300]))
    log_w[-2:] = -np.inf
    idx = particles.systematic_resample(log_w, rng=_TopUniform())
    assert idx.max() == 2


@pytest.mark.parametrize("margin, resampled", [(1.001, True), (0.999, False)])
def test_resamples_only_when_ess_below_threshold(margin, resampled):
    rng = np.random.default_rng(4)
    points = unit_rows(rng, 200, 3)
    delta_phi = np.array([1.5, -1.0, 0.5])
    ess = particles.reweight(NOISY, particles.from_particles(points), delta_phi, 0, 0)
    fraction = ess.effective_sample_size / 200 * margin
    config = ParticleConfig(resample_threshold=min(fraction, 1.0))
    belief = particles.update(
        NOISY, particles.from_particles(points), delta_phi, 0, 0, rng=rng, config=config
    )
    assert (belief.num_resamples == 1) is resampled
    if resampled:
        np.testing.assert_allclose(belief.weights, 1 / 200, rtol=1e-12)
        assert not np.array_equal(belief.particles, points)
    else:
        np.testing.assert_array_equal(belief.log_weights, ess.log_weights)


def test_resample_move_keeps_the_log_posterior_of_every_particle():
    rng = np.random.default_rng(5)
    delta_phi = rng.normal(size=(8, 3)) * 1.5
    answers = _answers(NOISY, np.array([0.6, 0.0, 0.8]), delta_phi, seed=1)
    belief = particles.init(500, 3, rng=rng)
    for d, (c, f) in zip(delta_phi, answers, strict=True):
        belief = particles.update(NOISY, belief, d, c, f, rng=rng)
    assert belief.num_resamples >= 2
    np.testing.assert_allclose(np.linalg.norm(belief.particles, axis=1), 1.0, atol=1e-12)
    recomputed = particles.log_posterior(NOISY, belief.particles, _history(delta_phi, answers))
    np.testing.assert_allclose(belief.log_posterior, recomputed, rtol=1e-10, atol=1e-10)
    assert len(np.unique(belief.particles, axis=0)) > 400  # MH moved the copies apart


# ---------------------------------------------------------------- MH moves and oracles


def test_mh_with_an_oracle_rejects_impossible_proposals_without_nan():
    rng = np.random.default_rng(6)
    delta_phi = rng.normal(size=(5, 2))
    truth = np.array([math.cos(0.4), math.sin(0.4)])
    answers = [sample_answer(ORACLE, truth, d, rng) for d in delta_phi]
    history = _history(delta_phi, answers)
    start = particles.sample_sphere(4000, 2, rng=rng)
    target = particles.log_posterior(ORACLE, start, history)
    start, target = start[np.isfinite(target)], target[np.isfinite(target)]
    assert start.shape[0] > 20 and np.all(target == 0.0)
    moved, new_target, accepted = particles.mh_sweep(ORACLE, start, target, history, 1.0, rng=rng)
    assert not np.any(np.isnan(moved)) and np.all(new_target == 0.0)
    assert 0 < accepted.sum() < accepted.size  # some proposals left the feasible arc
    np.testing.assert_array_equal(moved[~accepted], start[~accepted])
    assert np.all(np.isfinite(particles.log_posterior(ORACLE, moved, history)))


def test_step_size_adapts_toward_the_target_acceptance():
    target = 0.3
    assert particles.adapt_step_size(0.5, 0.0, target) == pytest.approx(0.125)  # clipped
    assert particles.adapt_step_size(0.5, 0.3, target) == pytest.approx(0.5)
    assert particles.adapt_step_size(0.5, 0.9, target) > 0.5
    assert particles.adapt_step_size(3.9, 1.0, target) == particles.MAX_STEP_SIZE
    assert particles.adapt_step_size(1e-4, 0.0, target) == particles.MIN_STEP_SIZE


def test_impossible_answer_raises_and_leaves_the_learner_unchanged():
    pool = np.array([[1.0, 0.2], [0.3, -1.0]])
    near_x = np.array([[1.0, 0.0], [math.cos(0.1), math.sin(0.1)]])
    learner = ParticleLearner(pool, ORACLE, particles=near_x, seed=0)
    assert learner.select() == 0  # every particle agrees on both: both score 0, first wins
    before = learner.belief
    with pytest.raises(ImpossibleObservationError, match="every particle"):
        learner.observe(choice=1)  # B: every particle prefers A
    assert learner.belief is before and learner.num_observed == 0 and not learner.asked.any()
    learner.observe(choice=0)  # still pending: the possible answer goes through
    assert learner.num_observed == 1


# ---------------------------------------------------------------- convergence to the exact grid


def _posterior_expectations(points, log_w, v):
    w = np.exp(log_w - logsumexp(log_w))
    return w @ points, w @ (points @ v > 0.9)


def test_particle_expectations_converge_to_the_exact_grid_posterior():
    rng = np.random.default_rng(7)
    truth = np.array([0.6, -0.48, 0.64]) / np.linalg.norm([0.6, -0.48, 0.64])
    delta_phi = rng.normal(size=(12, 3)) * 2.0
    answers = _answers(NOISY, truth, delta_phi, seed=8, skip_every=4)
    history = _history(delta_phi, answers)
    grid = _fibonacci_sphere(200_000)
    exact_mean, exact_close = _posterior_expectations(
        grid, particles.log_posterior(NOISY, grid, history), truth
    )
    errors = {}
    for num in (200, 20_000):
        runs = []
        for seed in range(3):
            prng = np.random.default_rng([num, seed])
            belief = particles.init(num, 3, rng=prng)
            for d, (c, f) in zip(delta_phi, answers, strict=True):
                belief = particles.update(NOISY, belief, d, c, f, rng=prng)
            assert belief.num_resamples >= 3  # the posterior is sharp enough to need MH
            mean, close = _posterior_expectations(belief.particles, belief.log_weights, truth)
            runs.append((np.linalg.norm(mean - exact_mean), abs(close - exact_close)))
        errors[num] = np.mean(runs, axis=0)
    # Measured (mean over these 3 seeds; mean error, close-mass error): N=200: 0.025, 0.054;
    # N=2000: 0.005, 0.015; N=20000: 0.0018, 0.0040 (0.0039, 0.0073 at worst over 6 seeds).
    # The grid's own quadrature error is ~5e-4 (200k vs 2M points).
    assert np.all(errors[20_000] < 0.012), errors
    assert np.all(errors[20_000] < errors[200] / 2), errors


# ---------------------------------------------------------------- MH invariance (slow)


def _exact_samples(model, history, num, rng):
    """Rejection sampling from the uniform sphere with bound 1 (every likelihood is <= 1)."""
    out = []
    while sum(len(o) for o in out) < num:
        theta = particles.sample_sphere(200_000, history.delta_phi.shape[1], rng=rng)
        likelihood = np.exp(particles.log_posterior(model, theta, history))
        out.append(theta[rng.random(theta.shape[0]) < likelihood])
    return np.concatenate(out)[:num]


@pytest.mark.slow
@pytest.mark.parametrize(
    "model", [ObservationModel("rich", beta_c=4.0, beta_f=3.0), ORACLE], ids=["noisy", "oracle"]
)
def test_mh_rejuvenation_leaves_the_exact_posterior_invariant(model):
    rng = np.random.default_rng(11)
    truth = np.array([0.2, 0.9, -0.4]) / np.linalg.norm([0.2, 0.9, -0.4])
    delta_phi = rng.normal(size=(4, 3)) * 1.5
    history = _history(delta_phi, _answers(model, truth, delta_phi, seed=12))
    start = _exact_samples(model, history, 4000, rng)
    reference = _exact_samples(model, history, 4000, rng)  # independent of ``start``
    directions = [np.eye(3)[i] for i in range(3)] + [truth]

    def ks_pvalues(sample):
        return [stats.ks_2samp(sample @ v, reference @ v).pvalue for v in directions]

    def rejuvenated(target_history):
        belief = particles.from_particles(start)._replace(
            log_posterior=particles.log_posterior(model, start, target_history),
            answers=target_history,
        )
        config = ParticleConfig(mh_steps=20)
        return particles.rejuvenate(model, belief, rng=np.random.default_rng(13), config=config)

    moved, acceptance = rejuvenated(history)
    assert np.mean(np.any(moved.particles != start, axis=1)) > 0.9  # it really moved
    assert 0.1 < acceptance[-5:].mean() < 0.6  # adapted toward 0.3
    # Four correlated tests: 1e-3 each keeps the family-wise false alarm rate below 0.4%.
    # Measured at four seeds: the smallest p-value 0.02-0.6.
    assert min(ks_pvalues(moved.particles)) > 1e-3
    # The same test detects a kernel that targets the wrong posterior (answers dropped).
    dropped = particles.AnswerHistory(*(a[:1] for a in history))
    wrong, _ = rejuvenated(dropped)
    assert min(ks_pvalues(wrong.particles)) < 1e-6


# ---------------------------------------------------------------- the learner


def _pool(seed, num_queries, num_features):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(num_queries, num_features)) * rng.uniform(
        0.2, 1.5, size=(num_queries, 1)
    )


@pytest.mark.parametrize("name", list(ACQUISITIONS))
def test_particle_learner_runs_every_acquisition_reproducibly(name):
    model = SKIP if "skip" in name else NOISY
    pool = _pool(20, 25, 3)
    truth = np.array([0.0, 0.6, 0.8])

    def run(seed):
        learner = ParticleLearner(pool, model, name, num_particles=300, seed=seed)
        rng = np.random.default_rng(0)
        queries = []
        for _ in range(8):
            q = learner.select()
            queries.append(q)
            learner.observe(*sample_answer(model, truth, pool[q], rng))
        return learner, queries

    learner, queries = run(1)
    again, queries_again = run(1)
    assert len(set(queries)) == len(queries) == learner.num_observed == 8
    assert np.all(learner.asked[queries]) and learner.asked.sum() == 8
    assert queries == queries_again
    np.testing.assert_array_equal(learner.hypotheses, again.hypotheses)
    np.testing.assert_array_equal(learner.probabilities, again.probabilities)
    other, _ = run(2)
    assert not np.array_equal(other.hypotheses, learner.hypotheses)
    assert learner.probabilities.sum() == pytest.approx(1.0)
    if ACQUISITIONS[name].uses_scores:
        scores = learner.scores()
        assert scores.shape == (25,) and np.all(np.isneginf(scores[queries]))
    else:
        with pytest.raises(ValueError, match="no scores"):
            learner.scores()


@pytest.mark.parametrize("name", ["volume_removal", "information_gain", "skip_volume_removal"])
def test_scores_are_the_acquisition_of_the_weighted_particles(name):
    model = SKIP if "skip" in name else NOISY
    pool = _pool(21, 15, 3)
    config = ParticleConfig(resample_threshold=0.9, mh_steps=0)  # copies stay copies
    learner = ParticleLearner(pool, model, name, num_particles=200, seed=3, config=config)
    rng = np.random.default_rng(1)
    for _ in range(4):
        learner.observe(
            *sample_answer(model, np.array([0.8, 0.0, 0.6]), pool[learner.select()], rng)
        )
    assert learner.belief.num_resamples >= 1
    assert len(np.unique(learner.hypotheses, axis=0)) < 200  # copies, merged before scoring
    expected = score_queries(name, model, learner.hypotheses, pool, learner.weights)
    expected[learner.asked] = -np.inf
    # The pool scorer may stream in float32 (~1e-7 relative); near-ties are re-scored exactly.
    np.testing.assert_allclose(learner.scores(), expected, rtol=1e-5, atol=1e-6)
    assert learner.select() == int(np.argmax(expected))


def test_ties_go_to_the_lowest_unasked_index():
    # Queries 1-3 are the same query; query 0 is nearly a tie for every particle (no
    # disagreement). The best three tie exactly: the lowest unasked index wins, whatever the
    # rounding of the pool scorer (near-ties are re-scored in float64).
    pool = np.array([[0.01, 0.01], [1.0, -1.0], [1.0, -1.0], [1.0, -1.0]])
    learner = ParticleLearner(pool, NOISY, "disagreement", num_particles=100, seed=0)
    scores = learner.scores()
    np.testing.assert_allclose(scores[2:], scores[1], rtol=1e-6)
    assert scores[1] > scores[0] + 0.01
    assert learner.select() == 1
    learner.observe(0, 0)
    assert learner.select() == 2


def test_random_selection_draws_every_query_once_then_stops():
    pool = _pool(22, 6, 2)
    learner = ParticleLearner(pool, NOISY, "random", num_particles=50, seed=4)
    queries = []
    for _ in range(6):
        queries.append(learner.select())
        learner.observe(0, None)
    assert sorted(queries) == list(range(6))
    with pytest.raises(RuntimeError, match="exhausted"):
        learner.select()


@pytest.mark.parametrize(
    "model, name",
    [
        (ORACLE, "volume_removal"),
        (RICH_ORACLE, "information_gain"),
        (RICH_ORACLE, "random"),
    ],
    ids=["comparison-vr", "rich-ig", "rich-random"],
)
def test_oracle_particle_learner_converges_to_the_truth_in_2d(model, name):
    pool = _pool(23, 80, 2)
    for seed, angle in enumerate((0.3, 2.0, 4.4)):
        truth = np.array([math.cos(angle), math.sin(angle)])
        learner = ParticleLearner(pool, model, name, num_particles=400, seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(15):
            q = learner.select()
            learner.observe(*sample_answer(model, truth, pool[q], rng))
        found = learner.measures(truth)
        assert found["map_alignment"] > 0.95 and found["mean_alignment"] > 0.95, found
        assert truth @ learner.map_estimate == pytest.approx(found["map_alignment"])
        assert not np.any(np.isnan(learner.hypotheses))


def test_measures_work_with_particles():
    pool = _pool(24, 20, 3)
    truth = np.array([0.6, 0.0, 0.8])
    learner = ParticleLearner(pool, NOISY, "information_gain", num_particles=300, seed=5)
    rng = np.random.default_rng(2)
    for _ in range(10):
        learner.observe(*sample_answer(NOISY, truth, pool[learner.select()], rng))
    belief = learner.belief
    assert belief.num_resamples >= 1
    # The existing metrics take (weights, particles) for the mass close to the truth...
    expected_close = np.sum(learner.weights[learner.hypotheses @ truth > 0.9])
    assert close_mass(learner.probabilities, learner.hypotheses, truth) == pytest.approx(
        expected_close
    )
    # ...and the posterior density for the MAP: the particle of highest posterior, not weight.
    history = belief.answers
    map_index = int(np.argmax(particles.log_posterior(NOISY, belief.particles, history)))
    np.testing.assert_array_equal(belief.map_estimate, belief.particles[map_index])
    assert map_alignment(learner.posterior_density, learner.hypotheses, truth) == pytest.approx(
        truth @ learner.map_estimate
    )
    found = learner.measures(truth)
    assert found["close_mass"] == pytest.approx(expected_close)
    assert found["map_alignment"] == pytest.approx(truth @ belief.particles[map_index])
    mean = learner.weights @ learner.hypotheses
    np.testing.assert_allclose(learner.mean, mean)
    assert found["mean_alignment"] == pytest.approx(truth @ mean / np.linalg.norm(mean))


def test_sample_sphere_is_uniform_and_seeded():
    a = particles.sample_sphere(20_000, 3, rng=np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=0.02)
    np.testing.assert_allclose(a.T @ a / 20_000, np.eye(3) / 3, atol=0.01)
    b = particles.sample_sphere(20_000, 3, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"resample_threshold": 0.0}, ValueError, "resample_threshold"),
        ({"resample_threshold": 1.5}, ValueError, "resample_threshold"),
        ({"mh_steps": -1}, ValueError, "mh_steps"),
        ({"mh_steps": 1.5}, ValueError, "mh_steps"),
        ({"step_size": 0.0}, ValueError, "step_size"),
        ({"target_acceptance": 1.0}, ValueError, "target_acceptance"),
    ],
)
def test_config_rejects_bad_settings(kwargs, error, message):
    with pytest.raises(error, match=message):
        ParticleConfig(**kwargs)


def test_bad_inputs_raise_clear_errors():
    rng = np.random.default_rng(0)
    pool = _pool(25, 5, 3)
    with pytest.raises(ValueError, match="num_particles"):
        particles.init(0, 3, rng=rng)
    with pytest.raises(ValueError, match="num_particles"):
        ParticleLearner(pool, NOISY, num_particles=0)
    with pytest.raises(ValueError, match="unit norm; row 1"):
        particles.from_particles(np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]))
    with pytest.raises(ValueError, match="unit norm"):
        ParticleLearner(pool, NOISY, particles=np.ones((4, 3)))
    with pytest.raises(ValueError, match="2 dimension"):
        particles.from_particles(np.ones(3))
    with pytest.raises(ValueError, match="NaN"):
        particles.from_particles(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="same features"):
        ParticleLearner(pool, NOISY, particles=np.eye(2))
    with pytest.raises(ValueError, match="num_particles=5"):
        ParticleLearner(pool, NOISY, particles=np.eye(3), num_particles=5)
    with pytest.raises(ValueError, match="epsilon"):
        ParticleLearner(pool, NOISY, "skip_volume_removal", num_particles=10)
    with pytest.raises(ValueError, match="unknown acquisition"):
        ParticleLearner(pool, NOISY, "best", num_particles=10)
    with pytest.raises(TypeError, match="ObservationModel"):
        ParticleLearner(pool, "rich", num_particles=10)
    with pytest.raises(ValueError, match="2 dimension"):
        ParticleLearner(pool[0], NOISY, num_particles=10)
    belief = particles.init(10, 3, rng=rng)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        particles.update(NOISY, belief, np.ones(2), 0, 0, rng=rng)
    with pytest.raises(ValueError, match="feature"):
        particles.update(NOISY, belief, np.ones(3), 0, 3, rng=rng)
    with pytest.raises(ValueError, match="choice"):
        particles.update(NOISY, belief, np.ones(3), 2, 0, rng=rng)
    with pytest.raises(ValueError, match="log_weights"):
        particles.systematic_resample(np.zeros((2, 2)), rng=rng)
    with pytest.raises(ValueError, match="finite"):
        particles.systematic_resample(np.full(3, -np.inf), rng=rng)
    learner = ParticleLearner(pool, NOISY, num_particles=10)
    with pytest.raises(ValueError, match="pending"):
        learner.observe(0, 0)
    with pytest.raises(ValueError, match="query_index"):
        learner.observe(0, 0, query_index=5)
    with pytest.raises(TypeError, match="indices, not names"):
        learner.observe(0, "speed", query_index=0)
    with pytest.raises(ValueError, match="comparison-only"):
        ParticleLearner(pool, ORACLE, num_particles=10).observe(0, 1, query_index=0)
    assert learner.num_observed == 0 and learner.belief.num_answers == 0
