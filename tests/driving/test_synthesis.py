"""Query synthesis through the simulator: its pipeline and gradient; never worse than the pool."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tests.learning import reference as ref

from richpref.driving.perceptibility import PerceptibilityCriterion, visibility
from richpref.driving.synthesis import QuerySynthesizer, SynthesisConfig, SynthesizedQuery
from richpref.driving.synthesis_learner import SynthesisLearner
from richpref.driving.synthesis_objective import query_delta, surrogate_objective
from richpref.learning import ObservationModel, belief, score_queries
from richpref.learning.observation import sample_answer

FAST = SynthesisConfig(steps=15)
NOISY_RICH = ObservationModel("rich", beta_c=5.65, beta_f=2.5)
MODELS = {
    "comparison": ObservationModel("comparison", beta_c=1.6),
    "rich": NOISY_RICH,
    "rich-oracle": ObservationModel("rich", beta_c=math.inf, beta_f=math.inf),
}


def _belief_after(domain, model, answers: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A belief after ``answers`` random pool queries answered by a truth, and the asked mask."""
    rng = np.random.default_rng(seed)
    truth = domain.hypotheses[domain.truths[seed % len(domain.truths)]]
    asked = rng.choice(domain.delta_phi.shape[0], answers, replace=False)
    answered = [sample_answer(model, truth, domain.delta_phi[q], rng) for q in asked]
    choices = np.array([c for c, _ in answered])
    features = np.array([f for _, f in answered])
    log_b = belief.replay(model, domain.hypotheses, domain.delta_phi, asked, choices, features)
    mask = np.zeros(domain.delta_phi.shape[0], bool)
    mask[asked] = True
    return np.exp(log_b), mask


def test_domain_query_delta_reproduces_the_pool(small_domain):
    d = small_domain
    a = d.train_features[d.query_env, d.query_pair[:, 0]]
    b = d.train_features[d.query_env, d.query_pair[:, 1]]
    np.testing.assert_allclose(d.query_delta(a, b), d.delta_phi, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("normalization", ["unit", "clip", "max"])
def test_the_traced_pipeline_reproduces_the_pool(small_domain, normalization):
    # Dynamics -> features -> scaled, normalised difference, from the pool's own controls,
    # gives the pool's delta_phi (to float32 rounding); "clip" and "max" by the same recipe.
    d = dataclasses.replace(
        small_domain,
        config=dataclasses.replace(small_domain.config, delta_normalization=normalization),
    )
    expected = d.query_delta(
        d.train_features[d.query_env, d.query_pair[:, 0]],
        d.train_features[d.query_env, d.query_pair[:, 1]],
    )
    spec = QuerySynthesizer(d, NOISY_RICH, config=FAST).spec
    bounds = np.array([d.config.world.steer_bound, d.config.world.accel_bound])
    for q in range(0, d.delta_phi.shape[0], 5):
        controls = d.train_actions[d.query_env[q], d.query_pair[q]]  # (2, T, 2)
        z = np.arctanh(np.clip(controls / bounds, -1 + 1e-7, 1 - 1e-7))
        start = d.extension.train.starts[d.query_env[q]]
        delta, norm = query_delta(
            (jnp.asarray(z, jnp.float32), jnp.zeros(4)),
            jnp.asarray(start, jnp.float32),
            jnp.asarray(d.extension.train.other_states[d.query_env[q]], jnp.float32),
            spec,
        )
        np.testing.assert_allclose(np.asarray(delta), expected[q], atol=2e-4)
        assert float(norm) == pytest.approx(d.delta_norm[q], rel=1e-4)


def test_surrogate_objective_is_the_learners_and_its_gradient_matches_differences(small_domain):
    d = small_domain
    synthesizer = QuerySynthesizer(d, NOISY_RICH, "information_gain", config=FAST)
    spec = dataclasses.replace(synthesizer.spec, min_norm=0.0)  # no penalty: the objective
    probs, _ = _belief_after(d, NOISY_RICH, 3, seed=1)
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        z = jnp.asarray(rng.normal(0, 0.5, (2, d.config.world.horizon, 2)))
        params = (z, jnp.zeros(4))
        args = (
            jnp.asarray(d.extension.train.starts[0]),
            jnp.asarray(d.extension.train.other_states[0]),
            jnp.asarray(d.hypotheses),
            jnp.asarray(probs),
        )

        @jax.jit
        def f(params):
            return surrogate_objective(params, *args, spec)[0]

        value = float(f(params))
        delta, _ = query_delta(params, args[0], args[1], spec)
        expected = score_queries("information_gain", NOISY_RICH, d.hypotheses, delta[None], probs)
        assert value == pytest.approx(float(expected[0]), rel=1e-10)
        gradient = np.asarray(jax.grad(f)(params)[0]).ravel()
        flat = np.asarray(z).ravel()
        step = 1e-6
        shifted = jax.jit(jax.vmap(lambda flat: f((flat.reshape(z.shape), params[1]))))
        eye = np.eye(flat.size) * step
        numeric = (np.asarray(shifted(flat + eye)) - np.asarray(shifted(flat - eye))) / (2 * step)
        np.testing.assert_allclose(gradient, numeric, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("acquisition", ["information_gain", "volume_removal"])
@pytest.mark.parametrize("model_name", sorted(MODELS))
def test_never_worse_than_the_best_pool_query_at_every_step(small_domain, acquisition, model_name):
    d, model = small_domain, MODELS[model_name]
    learner = SynthesisLearner(d, model, acquisition, seed=3, config=FAST)
    user_rng = np.random.default_rng(5)
    truth = d.hypotheses[d.truths[0]]
    for _ in range(6):
        asked = learner.asked[0].copy()
        probs = learner.probabilities.copy()
        query = learner.select()
        # the warm start is the best unasked pool query, by the learner's exact objective
        exact = score_queries(acquisition, model, d.hypotheses, d.delta_phi, probs)
        exact = np.where(asked, -np.inf, exact)
        assert query.pool_objective == pytest.approx(exact.max(), rel=1e-12, abs=1e-15)
        assert query.objective >= query.pool_objective
        again = score_queries(acquisition, model, d.hypotheses, query.delta_phi[None], probs)[0]
        assert query.objective == pytest.approx(again, rel=1e-12, abs=1e-15)
        if query.synthesised:
            assert query.delta_norm > d.config.min_delta_norm
        else:
            np.testing.assert_array_equal(query.delta_phi, d.delta_phi[query.pool_query])
        choice, feature = sample_answer(model, truth, query.delta_phi, user_rng)
        learner.observe(choice, feature if model.is_rich else None)


def test_synthesis_beats_the_pool_somewhere(small_domain):
    # Not a guarantee at every belief, but with noisy rich answers and information gain the
    # ascent finds a better query than the small pool's best for most beliefs.
    d = small_domain
    synthesizer = QuerySynthesizer(d, NOISY_RICH, "information_gain", config=SynthesisConfig())
    gains = []
    for seed in range(4):
        probs, asked = _belief_after(d, NOISY_RICH, 4, seed)
        q = synthesizer.synthesize(probs, asked, rng=seed)
        gains.append(q.objective - q.pool_objective)
    assert sum(g > 1e-6 for g in gains) >= 3, gains


def test_actions_and_start_stay_within_bounds(small_domain):
    d = small_domain
    world = d.config.world
    config = SynthesisConfig(steps=30, learning_rate=1.0, optimize_start=True)
    synthesizer = QuerySynthesizer(d, NOISY_RICH, "information_gain", config=config)
    probs = np.full(len(d.hypotheses), 1 / len(d.hypotheses))
    for seed in range(3):
        q = synthesizer.synthesize(probs, rng=seed)
        assert np.all(np.abs(q.controls[..., 0]) <= world.steer_bound + 1e-6)
        assert np.all(np.abs(q.controls[..., 1]) <= world.accel_bound + 1e-6)
        ranges = (world.start_x, world.start_y, world.start_heading, world.start_speed)
        for value, (low, high) in zip(q.start, ranges, strict=True):
            assert low - 1e-6 <= value <= high + 1e-6
        # the query's delta_phi is what its drives give
        phi = d.query_delta(*_features(d, q)[None].transpose(1, 0, 2))
        np.testing.assert_allclose(phi[0], q.delta_phi, atol=1e-6)


def _features(domain, query: SynthesizedQuery) -> np.ndarray:
    from richpref.driving.features import trajectory_features

    world = domain.config.world
    other = jnp.asarray(domain.extension.train.other_states[query.env], jnp.float32)
    return np.stack(
        [
            np.asarray(
                trajectory_features(
                    jnp.asarray(query.start, jnp.float32),
                    jnp.asarray(c, jnp.float32),
                    other,
                    world,
                ),
                np.float64,
            )
            for c in query.controls
        ]
    )


def test_seeded_and_independent_of_the_batch(small_domain):
    d = small_domain
    seeds = [np.random.SeedSequence(7), np.random.SeedSequence(8)]
    batch = SynthesisLearner(d, NOISY_RICH, num_runs=2, seed=seeds, config=FAST)
    alone = SynthesisLearner(d, NOISY_RICH, num_runs=1, seed=seeds[1:], config=FAST)
    for step in range(3):
        both, one = batch.select(), alone.select()
        np.testing.assert_array_equal(both[1].delta_phi, one[0].delta_phi)
        np.testing.assert_array_equal(both[1].controls, one[0].controls)
        batch.observe([0, 1], [step, step + 1])
        alone.observe([1], [step + 1])
    np.testing.assert_array_equal(batch.probabilities[1], alone.probabilities[0])
    first = SynthesisLearner(d, NOISY_RICH, num_runs=2, seed=seeds, config=FAST).select()
    second = SynthesisLearner(d, NOISY_RICH, num_runs=2, seed=seeds, config=FAST).select()
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.delta_phi, b.delta_phi)


def test_the_belief_update_is_eq2_with_the_asked_query(small_domain):
    d = small_domain
    learner = SynthesisLearner(d, NOISY_RICH, config=FAST)
    answers = [(0, 2), (1, None), (0, 5)]
    asked = []
    for choice, feature in answers:
        asked.append(learner.select())
        learner.observe(choice, feature)
    prior = [1.0 / len(d.hypotheses)] * len(d.hypotheses)
    expected = ref.posterior(
        NOISY_RICH,
        d.hypotheses.tolist(),
        prior,
        [
            (q.delta_phi.tolist(), c, -1 if f is None else f)
            for q, (c, f) in zip(asked, answers, strict=True)
        ],
    )
    np.testing.assert_allclose(learner.probabilities, expected, rtol=1e-9, atol=1e-15)
    assert learner.num_observed == 3


def test_a_pool_query_that_wins_is_not_offered_again(small_domain):
    d = small_domain
    config = SynthesisConfig(steps=0, pool_starts=1, random_starts=1, min_delta_norm=1e9)
    learner = SynthesisLearner(d, NOISY_RICH, config=config)
    seen = []
    for _ in range(5):
        q = learner.select()
        assert not q.synthesised  # nothing passes min_delta_norm = 1e9
        seen.append(q.pool_query)
        learner.observe(0, 0)
    assert len(set(seen)) == 5


def test_the_perceptibility_criterion_is_honoured(small_domain):
    d = small_domain
    criterion = PerceptibilityCriterion(min_separation=0.15)
    synthesizer = QuerySynthesizer(d, NOISY_RICH, config=FAST, criterion=criterion)
    probs = np.full(len(d.hypotheses), 1 / len(d.hypotheses))
    for seed in range(3):
        q = synthesizer.synthesize(probs, rng=seed)
        if q.synthesised:
            states = q.states(d.config.world)
            assert criterion.passes(visibility(states[None, 0], states[None, 1]))[0]


def test_without_the_norm_criterion_tiny_differences_are_allowed(small_domain):
    config = dataclasses.replace(FAST, min_delta_norm=0.0)
    synthesizer = QuerySynthesizer(small_domain, NOISY_RICH, config=config)
    assert synthesizer.min_norm == 0.0
    assert QuerySynthesizer(small_domain, NOISY_RICH, config=FAST).min_norm == 0.1


def test_json_round_trip(small_domain, tmp_path):
    q = QuerySynthesizer(small_domain, NOISY_RICH, config=FAST).synthesize(
        np.full(len(small_domain.hypotheses), 1 / len(small_domain.hypotheses))
    )
    back = SynthesizedQuery.load(q.save(tmp_path / "q.json"))
    np.testing.assert_array_equal(back.delta_phi, q.delta_phi)
    np.testing.assert_array_equal(back.controls, q.controls)
    assert back.objective == q.objective and back.env == q.env
    (tmp_path / "bad.json").write_text('{"delta_phi": [1, 2]}')
    with pytest.raises(ValueError, match="needs the fields"):
        SynthesizedQuery.load(tmp_path / "bad.json")
    good = q.to_json()
    for change, message in (
        ({"start": [0.0, 1.0]}, "start must have shape"),
        ({"synthesised": "false"}, "true or false"),
        ({"env": -1}, "environment index"),
        ({"delta_phi": [float("nan")] * 7}, "finite"),
    ):
        with pytest.raises(ValueError, match=message):
            SynthesizedQuery.from_json({**good, **change})


def test_bad_settings_are_refused(small_domain):
    with pytest.raises(ValueError, match="no objective to synthesise"):
        QuerySynthesizer(small_domain, NOISY_RICH, "random")
    with pytest.raises(ValueError, match="steps"):
        SynthesisConfig(steps=-1)
    with pytest.raises(ValueError, match="at least 1"):
        SynthesisConfig(pool_starts=0, random_starts=0)
    with pytest.raises(ValueError, match="epsilon"):
        QuerySynthesizer(small_domain, NOISY_RICH, "skip_volume_removal")
    learner = SynthesisLearner(small_domain, NOISY_RICH, config=FAST)
    with pytest.raises(ValueError, match="no query is pending"):
        learner.observe(0, 1)


def test_a_pool_subset_serves_as_the_warm_starts(small_domain):
    d = small_domain
    pool = np.arange(0, d.delta_phi.shape[0], 2)
    synthesizer = QuerySynthesizer(d, NOISY_RICH, config=FAST, pool=pool)
    probs, _ = _belief_after(d, NOISY_RICH, 2, seed=2)
    asked = np.zeros(pool.size, bool)
    asked[:3] = True
    q = synthesizer.synthesize(probs, asked, rng=0)
    exact = score_queries("information_gain", NOISY_RICH, d.hypotheses, d.delta_phi[pool], probs)
    best = pool[np.argmax(np.where(asked, -np.inf, exact))]
    assert q.pool_query == best and q.pool_query in pool[3:]
    with pytest.raises(ValueError, match="pool must be"):
        QuerySynthesizer(d, NOISY_RICH, config=FAST, pool=np.array([], int))
    with pytest.raises(ValueError, match="must score the domain's pool"):
        QuerySynthesizer(
            d,
            NOISY_RICH,
            config=FAST,
            pool=pool,
            scorer=synthesizer.scorer.__class__(
                d.hypotheses, d.delta_phi, NOISY_RICH, "information_gain"
            ),
        )


def test_support_sizes_are_the_compiled_shapes():
    from richpref.driving.synthesis_objective import belief_support, support_sizes

    assert support_sizes(2000, 1e-6) == (64, 256, 2000)
    assert support_sizes(500, 1e-6) == (64, 500)
    assert support_sizes(30, 1e-6) == (30,) and support_sizes(2000, 0.0) == (2000,)
    rng = np.random.default_rng(0)
    for concentration in (0.01, 0.1, 1.0, 100.0):
        probs = rng.dirichlet(np.full(2000, concentration))
        assert belief_support(probs, 1e-6).size in support_sizes(2000, 1e-6)
        kept = probs[belief_support(probs, 1e-6)].sum()
        assert kept >= 1 - 1e-6 - 1e-12
