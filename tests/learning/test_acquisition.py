"""Selection objectives, eqs. 6-7, 10 and information gain, against literal double loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from richpref.learning import (
    ACQUISITIONS,
    InformationGain,
    ObservationModel,
    PoolScorer,
    RandomSelection,
    SkipAwareVolumeRemoval,
    VolumeRemoval,
    get_acquisition,
    score_queries,
)

from . import reference as ref
from .conftest import ALL_MODELS, MODELS, SIZES, make_problem, unit_rows

TOL = 1e-9


def _both_ways(acquisition, model, problem, belief):
    """Scores by score_queries (direct) and by a float64 PoolScorer, shape (num_queries,)."""
    direct = score_queries(acquisition, model, problem.hypotheses, problem.delta_phi, belief)
    scorer = PoolScorer(problem.hypotheses, problem.delta_phi, model, acquisition, dtype=np.float64)
    pooled = scorer.scores(belief[None, :])[0]
    return direct, pooled


def test_volume_removal_eq6_eq7(problem, model):
    direct, pooled = _both_ways("volume_removal", model, problem, problem.belief)
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        expected = ref.volume_removal(model, problem.hyp_lists(), problem.belief.tolist(), dphi)
        assert direct[q] == pytest.approx(expected, abs=TOL)
        assert pooled[q] == pytest.approx(expected, abs=TOL)


def test_volume_removal_ignores_skips(problem, skip_model):
    # Plain volume removal does not model skipping: same scores as without epsilon.
    plain = ObservationModel("rich", skip_model.beta_c, skip_model.beta_f, skip_model.feature_score)
    direct, _ = _both_ways("volume_removal", skip_model, problem, problem.belief)
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        expected = ref.volume_removal(plain, problem.hyp_lists(), problem.belief.tolist(), dphi)
        assert direct[q] == pytest.approx(expected, abs=TOL)


def test_skip_aware_objective_eq10(problem, skip_model):
    direct, pooled = _both_ways("skip_volume_removal", skip_model, problem, problem.belief)
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        expected = ref.skip_volume_removal(
            skip_model, problem.hyp_lists(), problem.belief.tolist(), dphi
        )
        assert direct[q] == pytest.approx(expected, abs=TOL)
        assert pooled[q] == pytest.approx(expected, abs=TOL)


def test_skip_aware_objective_differs_from_plain_when_skips_happen():
    # Guards against eq. 10 collapsing to eq. 7: on a problem with skips they differ.
    p = make_problem(1002, 12, 5, 8)
    model = ALL_MODELS["skip-magnitude"]
    skip = score_queries("skip_volume_removal", model, p.hypotheses, p.delta_phi, p.belief)
    plain = score_queries("volume_removal", model, p.hypotheses, p.delta_phi, p.belief)
    assert np.max(np.abs(skip - plain)) > 1e-3


def test_information_gain(problem, any_model):
    direct, pooled = _both_ways("information_gain", any_model, problem, problem.belief)
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        expected = ref.information_gain(
            any_model, problem.hyp_lists(), problem.belief.tolist(), dphi
        )
        assert direct[q] == pytest.approx(expected, abs=TOL)
        assert pooled[q] == pytest.approx(expected, abs=TOL)


def test_information_gain_by_hand():
    # Two hypotheses, one comparison query that separates them perfectly: IG = log 2.
    model = ObservationModel("comparison", beta_c=math.inf)
    hypotheses = np.array([[1.0, 0.0], [-1.0, 0.0]])
    ig = score_queries(
        "information_gain", model, hypotheses, np.array([[1.0, 0.3]]), np.ones(2) / 2
    )
    assert ig[0] == pytest.approx(math.log(2), abs=1e-12)
    # A query both hypotheses answer alike tells nothing.
    ig = score_queries(
        "information_gain", model, hypotheses, np.array([[0.0, 1.0]]), np.ones(2) / 2
    )
    assert ig[0] == pytest.approx(0.0, abs=1e-12)


def test_volume_removal_by_hand():
    # Same problem: p̄ = (1/2, 1/2), so the expected volume removed is 2 * 1/2 * 1/2 = 1/2.
    # Query 1 is a tie for both hypotheses (P = 1/2 each): volume removal still scores it
    # 1/2, since it looks only at p̄, while its information gain is 0 (above).
    model = ObservationModel("comparison", beta_c=math.inf)
    hypotheses = np.array([[1.0, 0.0], [-1.0, 0.0]])
    pool = np.array([[1.0, 0.3], [0.0, 1.0]])
    vr = score_queries("volume_removal", model, hypotheses, pool, np.array([0.5, 0.5]))
    np.testing.assert_allclose(vr, [0.5, 0.5], atol=1e-15)
    vr = score_queries("volume_removal", model, hypotheses, pool, np.array([0.75, 0.25]))
    np.testing.assert_allclose(vr, [2 * 0.75 * 0.25, 0.5], atol=1e-15)


@pytest.mark.parametrize("name", ["volume_removal", "skip_volume_removal", "information_gain"])
def test_batch_of_beliefs_scores_each_row(problem, name):
    model = ALL_MODELS["skip-signed"]
    rng = np.random.default_rng(1)
    beliefs = rng.dirichlet(np.ones(len(problem.hypotheses)), size=3)
    got = score_queries(name, model, problem.hypotheses, problem.delta_phi, beliefs)
    reference = {
        "volume_removal": ref.volume_removal,
        "skip_volume_removal": ref.skip_volume_removal,
        "information_gain": ref.information_gain,
    }[name]
    for r in range(3):
        for q, dphi in enumerate(problem.delta_phi.tolist()):
            expected = reference(model, problem.hyp_lists(), beliefs[r].tolist(), dphi)
            assert got[r, q] == pytest.approx(expected, abs=TOL)


# ---------------------------------------------------------------- properties

property_models = st.builds(
    ObservationModel,
    query=st.sampled_from(["comparison", "rich"]),
    beta_c=st.sampled_from([0.0, 0.5, 2.0, 30.0, math.inf]),
    beta_f=st.sampled_from([0.0, 0.5, 2.0, 30.0, math.inf]),
    feature_score=st.sampled_from(["magnitude", "paper", "signed"]),
)


def _random_case(seed, num_f, concentration):
    p = make_problem(seed, 8, num_f, 5)
    rng = np.random.default_rng(seed + 1)
    belief = rng.dirichlet(np.full(8, concentration))
    return p, belief


@settings(max_examples=30, deadline=None, database=None)
@given(
    model=property_models,
    seed=st.integers(0, 10_000),
    num_f=st.integers(2, 5),
    concentration=st.sampled_from([0.05, 1.0, 20.0]),
)
def test_volume_removal_is_sum_pbar_one_minus_pbar(model, seed, num_f, concentration):
    p, belief = _random_case(seed, num_f, concentration)
    scores = score_queries("volume_removal", model, p.hypotheses, p.delta_phi, belief)
    num_answers = 2 * (num_f if model.is_rich else 1)
    for q, dphi in enumerate(p.delta_phi.tolist()):
        p_bar = ref.mean_answer_probs(model, p.hyp_lists(), belief.tolist(), dphi)
        assert len(p_bar) == num_answers
        assert scores[q] == pytest.approx(sum(a * (1 - a) for a in p_bar), abs=1e-12)
        assert -1e-12 <= scores[q] <= 1.0 - 1.0 / num_answers + 1e-12


@settings(max_examples=30, deadline=None, database=None)
@given(
    model=property_models,
    seed=st.integers(0, 10_000),
    num_f=st.integers(2, 5),
    concentration=st.sampled_from([0.05, 1.0, 20.0]),
    epsilon=st.sampled_from([None, 0.02, 0.2]),
)
def test_information_gain_is_between_zero_and_log_num_answers(
    model, seed, num_f, concentration, epsilon
):
    if epsilon is not None and model.is_rich:
        model = ObservationModel(
            "rich", model.beta_c, model.beta_f, model.feature_score, epsilon=epsilon
        )
    p, belief = _random_case(seed, num_f, concentration)
    scores = score_queries("information_gain", model, p.hypotheses, p.delta_phi, belief)
    num_answers = 2 * (num_f if model.is_rich else 1) + (2 if model.epsilon is not None else 0)
    assert np.all(scores >= -1e-12)
    assert np.all(scores <= math.log(num_answers) + 1e-12)
    # and at most the belief's own entropy (the answer cannot tell more than theta itself)
    assert np.all(scores <= ref.entropy(belief.tolist()) + 1e-12)


@settings(max_examples=20, deadline=None, database=None)
@given(seed=st.integers(0, 10_000), name=st.sampled_from(list(ACQUISITIONS)))
def test_point_mass_belief_learns_nothing(seed, name):
    # With all mass on one hypothesis, IG is 0; volume removal is sum_a P(a)(1 - P(a)).
    p = make_problem(seed, 8, 3, 5)
    model = ObservationModel("rich", 2.0, 2.0, epsilon=0.05)
    point = np.zeros(8)
    point[seed % 8] = 1.0
    scores = score_queries(name, model, p.hypotheses, p.delta_phi, point)
    theta = p.hyp_lists()[seed % 8]
    for q, dphi in enumerate(p.delta_phi.tolist()):
        if name in ("information_gain", "disagreement"):
            assert scores[q] == pytest.approx(0.0, abs=1e-12)
        elif name == "volume_removal":
            probs = ref.answer_probs(model, theta, dphi).values()
            assert scores[q] == pytest.approx(sum(a * (1 - a) for a in probs), abs=1e-12)


def _no_near_tie_problem(seed, num_h=10, num_f=3, num_q=6, gap=2e-2):
    """Unit hypotheses and a pool of queries, none of which is near a tie for any theta."""
    rng = np.random.default_rng(seed)
    hypotheses = unit_rows(rng, num_h, num_f)
    kept = []
    for dphi in (rng.normal(size=(500, num_f)) * 2).tolist():
        gaps = []
        for theta in hypotheses.tolist():
            gaps.append(abs(ref.dot(theta, dphi)))
            for kind in ("magnitude", "paper", "signed"):
                for c in (0, 1):
                    s = sorted(ref.feature_scores(theta, dphi, kind, c), reverse=True)
                    gaps.append(s[0] - s[1])
        if min(gaps) > gap:
            kept.append(dphi)
    assert len(kept) >= num_q
    return hypotheses, np.array(kept[:num_q]), rng.dirichlet(np.ones(num_h))


@pytest.mark.parametrize("beta", [1e4, 1e6])
@pytest.mark.parametrize("name", ["volume_removal", "information_gain"])
@pytest.mark.parametrize("kind", ["magnitude", "paper", "signed"])
def test_large_beta_scores_approach_oracle_scores(beta, name, kind):
    hypotheses, pool, belief = _no_near_tie_problem(21)
    finite = ObservationModel("rich", beta, beta, kind)
    oracle = ObservationModel("rich", math.inf, math.inf, kind)
    got = score_queries(name, finite, hypotheses, pool, belief)
    fn = ref.volume_removal if name == "volume_removal" else ref.information_gain
    for q, dphi in enumerate(pool.tolist()):
        expected = fn(oracle, hypotheses.tolist(), belief.tolist(), dphi)
        assert got[q] == pytest.approx(expected, abs=1e-9)
    # and far from the limit at a moderate beta (the test can fail)
    moderate = score_queries(
        name, ObservationModel("rich", 3.0, 3.0, kind), hypotheses, pool, belief
    )
    assert np.max(np.abs(moderate - got)) > 1e-3


# ---------------------------------------------------------------- lookups and errors


def test_get_acquisition():
    assert isinstance(get_acquisition("volume_removal"), VolumeRemoval)
    assert isinstance(get_acquisition("skip_volume_removal"), SkipAwareVolumeRemoval)
    assert isinstance(get_acquisition("information_gain"), InformationGain)
    assert isinstance(get_acquisition("random"), RandomSelection)
    instance = InformationGain()
    assert get_acquisition(instance) is instance
    assert list(ACQUISITIONS) == [
        "volume_removal",
        "skip_volume_removal",
        "information_gain",
        "random",
        "disagreement",
        "authors_code_skip_volume_removal",
    ]
    assert all(ACQUISITIONS[name].name == name for name in ACQUISITIONS)


@pytest.mark.parametrize("name", ["volume", "VolumeRemoval", "", None])
def test_unknown_acquisition(name):
    known = "volume_removal, skip_volume_removal, information_gain, random, disagreement"
    with pytest.raises(ValueError, match=f"unknown acquisition .*choose one of: {known}"):
        get_acquisition(name)


def test_random_selection_needs_no_moments_and_scores_every_query_alike(problem, any_model):
    random = get_acquisition("random")
    assert not random.uses_scores
    assert all(ACQUISITIONS[name].uses_scores for name in ACQUISITIONS if name != "random")
    assert random.num_moments(any_model, problem.num_features) == 0
    direct, pooled = _both_ways("random", any_model, problem, problem.belief)
    np.testing.assert_array_equal(direct, np.zeros(len(problem.delta_phi)))
    np.testing.assert_array_equal(pooled, direct)


@pytest.mark.parametrize(
    "model",
    [MODELS["rich-magnitude"], MODELS["comparison"]],
    ids=["rich-without-epsilon", "comparison"],
)
def test_skip_volume_removal_needs_epsilon(problem, model):
    with pytest.raises(ValueError, match="epsilon"):
        score_queries(
            "skip_volume_removal", model, problem.hypotheses, problem.delta_phi, problem.belief
        )
    with pytest.raises(ValueError, match="epsilon"):
        PoolScorer(problem.hypotheses, problem.delta_phi, model, "skip_volume_removal")


def test_score_queries_equals_pool_scorer(problem, any_model):
    rng = np.random.default_rng(8)
    beliefs = rng.dirichlet(np.ones(len(problem.hypotheses)), size=3)
    names = ["volume_removal", "information_gain"]
    if any_model.epsilon is not None:
        names.append("skip_volume_removal")
    for name in names:
        direct = score_queries(name, any_model, problem.hypotheses, problem.delta_phi, beliefs)
        scorer = PoolScorer(
            problem.hypotheses, problem.delta_phi, any_model, name, dtype=np.float64
        )
        np.testing.assert_allclose(scorer.scores(beliefs), direct, rtol=0, atol=1e-13)


# ---------------------------------------------------------------- traced by JAX (synthesis)

FINITE = {name: m for name, m in ALL_MODELS.items() if math.isfinite(m.beta_c + m.beta_f)}
SMOOTH = ("volume_removal", "information_gain", "disagreement")


def _reference_score(name, model, problem, dphi):
    if name == "disagreement":
        return ref.disagreement(model, problem.hyp_lists(), problem.belief.tolist(), dphi)
    if name == "skip_volume_removal":
        return ref.skip_volume_removal(model, problem.hyp_lists(), problem.belief.tolist(), dphi)
    function = getattr(ref, name)
    return function(model, problem.hyp_lists(), problem.belief.tolist(), dphi)


CASES = [(n, m) for m in sorted(FINITE) for n in SMOOTH] + [
    ("skip_volume_removal", m) for m in sorted(FINITE) if FINITE[m].epsilon is not None
]


@pytest.mark.parametrize(("name", "model_name"), CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_jax_traced_objective_equals_the_reference(seed, name, model_name):
    # The objective synthesis ascends is score_queries itself, traced with jax.numpy in
    # float32: it agrees with the literal loops over (theta, answers) to float32 rounding.
    jnp = pytest.importorskip("jax.numpy")
    model = FINITE[model_name]
    problem = make_problem(3000 + seed, *SIZES[seed + 1])
    traced = np.asarray(
        score_queries(
            name,
            model,
            jnp.asarray(problem.hypotheses, jnp.float32),
            jnp.asarray(problem.delta_phi, jnp.float32),
            jnp.asarray(problem.belief, jnp.float32),
            xp=jnp,
        )
    )
    for q, dphi in enumerate(problem.delta_phi.tolist()):
        expected = _reference_score(name, model, problem, dphi)
        assert traced[q] == pytest.approx(expected, rel=2e-5, abs=2e-6)


@pytest.mark.parametrize("name", SMOOTH)
@pytest.mark.parametrize(
    "model_name", ["comparison", "rich-magnitude", "rich-signed", "rich-paper"]
)
def test_jax_objective_gradient_matches_finite_differences(name, model_name):
    # The gradient synthesis follows, in float64, against central differences of the NumPy
    # objective (the learner's own), for every query of a random problem at once.
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    model = MODELS[model_name]
    problem = make_problem(2024, 10, 4, 12)
    with jax.enable_x64(True):
        hypotheses, belief = jnp.asarray(problem.hypotheses), jnp.asarray(problem.belief)

        def objective(dphi):
            return score_queries(name, model, hypotheses, dphi[None], belief, xp=jnp)[0]

        gradient = jax.jit(jax.vmap(jax.grad(objective)))(jnp.asarray(problem.delta_phi))
        gradient = np.asarray(gradient)
    step = 1e-6
    for i in range(problem.num_features):
        e = np.zeros(problem.num_features)
        e[i] = step
        up = score_queries(name, model, problem.hypotheses, problem.delta_phi + e, problem.belief)
        down = score_queries(name, model, problem.hypotheses, problem.delta_phi - e, problem.belief)
        np.testing.assert_allclose(gradient[:, i], (up - down) / (2 * step), rtol=1e-5, atol=1e-8)


def test_the_names_literal_is_the_registry():
    """AcquisitionName (for type checkers) and ACQUISITIONS (at run time) list the same names."""
    from typing import get_args

    from richpref.learning import ACQUISITIONS, AcquisitionName

    assert get_args(AcquisitionName) == tuple(ACQUISITIONS)
    assert all(cls.name == name for name, cls in ACQUISITIONS.items())
