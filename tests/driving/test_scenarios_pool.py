import dataclasses
import math

import numpy as np
import pytest

from richpref.driving.extension import query_states
from richpref.driving.hypotheses import (
    choose_ground_truths,
    grid_hypotheses,
    plausible,
    sphere_hypotheses,
)
from richpref.driving.pool import DomainConfig, best_known, build_domain
from richpref.driving.scenarios import KINDS, generate_environments, with_start_states
from richpref.driving.world import World

from .conftest import SMALL

WORLD = World()


def test_environments_are_seeded_and_within_ranges():
    a = generate_environments(9, seed=4)
    b = generate_environments(9, seed=4)
    c = generate_environments(9, seed=5)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.other_states, b.other_states)
    assert not np.array_equal(a.starts, c.starts)
    assert list(a.kinds[:3]) == list(KINDS)
    lo = np.array(
        [r[0] for r in (WORLD.start_x, WORLD.start_y, WORLD.start_heading, WORLD.start_speed)]
    )
    hi = np.array(
        [r[1] for r in (WORLD.start_x, WORLD.start_y, WORLD.start_heading, WORLD.start_speed)]
    )
    assert np.all((a.starts >= lo) & (a.starts <= hi))
    assert a.other_states.shape == (9, WORLD.horizon, 4)


def test_situations_place_the_other_car_as_named():
    envs = generate_environments(30, seed=1)
    lanes = np.asarray(WORLD.lane_centers)
    own = lanes[np.argmin(np.abs(envs.starts[:, :1] - lanes), axis=1)]
    ahead, beside, merging = (envs.kinds == k for k in KINDS)
    assert np.allclose(envs.other_start[ahead, 0], own[ahead])
    assert np.all(envs.other_start[ahead, 1] > envs.starts[ahead, 1])
    assert np.all(np.abs(envs.other_start[beside, 0] - own[beside]) == pytest.approx(0.13))
    # A merging car ends closer to the user's lane than it started.
    start_gap = np.abs(envs.other_start[merging, 0] - own[merging])
    end_gap = np.abs(envs.other_states[merging, -1, 0] - own[merging])
    assert np.all(end_gap < start_gap)


def test_test_situations_keep_the_other_car_and_vary_the_start():
    envs = generate_environments(3, seed=0)
    test = with_start_states(envs, 4, seed=1)
    assert len(test) == 12
    np.testing.assert_array_equal(test.other_states[4:8], np.repeat(envs.other_states[1:2], 4, 0))
    np.testing.assert_array_equal(test.starts[4], envs.starts[1])
    assert len({tuple(s) for s in test.starts[4:8]}) == 4


@pytest.mark.slow
def test_grid_hypotheses_follow_the_constraints():
    all_points = grid_hypotheses(None)
    assert all_points.shape == (4 * 6 * 4 * 2 * 8 * 8 * 2, 7)
    sample = grid_hypotheses(2000, seed=0)
    assert sample.shape == (2000, 7)
    np.testing.assert_allclose(np.linalg.norm(sample, axis=1), 1.0)
    np.testing.assert_array_equal(sample, grid_hypotheses(2000, seed=0))
    assert np.all(sample[:, 0] > 0) and np.all(sample[:, 2] > 0) and np.all(sample[:, 3] < 0)
    assert np.all(sample[:, 6] < 0)
    raw = np.array([[0.25, 0.5, 0.25, -0.75, 1, -1, -0.5], [0.25, 1.0, 0.25, -0.75, 1, -1, -0.5]])
    np.testing.assert_array_equal(plausible(raw), [True, False])
    with pytest.raises(ValueError, match="distinct"):
        grid_hypotheses(10**6)


def test_sphere_and_truths():
    s = sphere_hypotheses(50, seed=2)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
    t = choose_ground_truths(50, 20, seed=1)
    assert len(set(t)) == 20 and t.max() < 50
    with pytest.raises(ValueError, match="ground truths"):
        choose_ground_truths(5, 20)


@pytest.fixture(scope="module")
def domain(small_domain):
    return small_domain


def test_small_domain_shapes_and_units(domain):
    assert domain.hypotheses.shape == (30, 7)
    assert domain.plausible.shape == (6, 7)
    num_pairs = 4 * 15
    assert 0 < domain.delta_phi.shape[0] <= num_pairs
    assert domain.query_env.shape == (domain.delta_phi.shape[0],)
    np.testing.assert_allclose(np.linalg.norm(domain.delta_phi, axis=1), 1.0)
    assert domain.test_features.shape == (30, 4, 7)
    assert np.all(domain.scale > 0)
    # delta_phi is the scaled difference of the stored trajectories' features.
    q = 0
    env, (a, b) = domain.query_env[q], domain.query_pair[q]
    raw = domain.train_features[env, a] - domain.train_features[env, b]
    scaled = raw / domain.scale
    assert domain.delta_norm[q] == pytest.approx(np.linalg.norm(scaled))
    expected = scaled / np.linalg.norm(scaled)
    np.testing.assert_allclose(domain.delta_phi[q], expected, rtol=1e-9)
    assert domain.norm == 1.0
    states_a, states_b = query_states(domain, q)
    assert states_a.shape == states_b.shape == (WORLD.horizon, 4)


def test_each_hypothesis_is_best_on_its_own_test_trajectory(domain):
    # After best_known, no hypothesis' stored trajectory is beaten under its own reward by
    # another's: regret against the truth's own trajectory is never negative.
    rewards = np.einsum("hd,ksd->hks", domain.hypotheses, domain.test_features)
    own = rewards[np.arange(30), np.arange(30)]
    assert np.all(own[:, None, :] >= rewards - 1e-9)


def test_optimal_test_features_of_rewards_off_the_grid(domain):
    rng = np.random.default_rng(3)
    thetas = rng.normal(size=(3, 7))
    thetas /= np.linalg.norm(thetas, axis=1, keepdims=True)
    features = domain.optimal_test_features(thetas)
    assert features.shape == (3, 4, 7)
    # never beaten, under its own reward, by a trajectory stored for a hypothesis
    own = np.einsum("nd,nsd->ns", thetas, features)
    stored = np.einsum("nd,hsd->nhs", thetas, domain.test_features)
    assert np.all(own[:, None, :] >= stored - 1e-12)
    # a hypothesis gets (up to the optimiser's restarts) its own stored trajectories' value
    again = domain.optimal_test_features(domain.hypotheses[:2])
    value = np.einsum("nd,nsd->ns", domain.hypotheses[:2], again)
    stored_value = np.einsum("nd,nsd->ns", domain.hypotheses[:2], domain.test_features[:2])
    np.testing.assert_allclose(value, stored_value, atol=1e-4)


def test_best_known_picks_the_best_trajectory():
    thetas = np.array([[1.0, 0.0], [0.0, 1.0]])
    features = np.array([[[0.0, 1.0]], [[1.0, 0.0]]])  # each found the other's optimum
    np.testing.assert_array_equal(best_known(thetas, features), [[1], [0]])
    np.testing.assert_array_equal(best_known(thetas, features[::-1]), [[0], [1]])


@pytest.mark.slow
def test_domain_build_is_deterministic(domain):
    again = build_domain(SMALL)
    np.testing.assert_array_equal(again.delta_phi, domain.delta_phi)
    np.testing.assert_array_equal(again.test_features, domain.test_features)


@pytest.mark.slow
def test_other_normalisations():
    domain = build_domain(dataclasses.replace(SMALL, delta_normalization="max"))
    norms = np.linalg.norm(domain.delta_phi, axis=1)
    assert norms.max() == pytest.approx(1.0)
    np.testing.assert_allclose(domain.delta_norm / domain.norm, norms, rtol=1e-9)
    clipped = build_domain(dataclasses.replace(SMALL, delta_normalization="clip"))
    expected = np.minimum(1.0, clipped.delta_norm)
    np.testing.assert_allclose(np.linalg.norm(clipped.delta_phi, axis=1), expected, rtol=1e-9)


def test_config_validation():
    with pytest.raises(ValueError, match="delta_normalization"):
        DomainConfig(delta_normalization="l1")
    with pytest.raises(ValueError, match="num_train_envs"):
        DomainConfig(num_train_envs=0)
    with pytest.raises(ValueError, match="hypotheses"):
        DomainConfig(hypotheses="cube")
    with pytest.raises(ValueError, match="num_plausible"):
        DomainConfig(num_plausible=1)
    assert math.isclose(DomainConfig().world.dt, 0.2)


def test_pool_asks_each_comparison_once(domain):
    # No two queries of an environment share a difference, even mirrored.
    for env in np.unique(domain.query_env):
        rows = np.round(domain.delta_phi[domain.query_env == env], 12)
        canonical = np.where(rows[:, :1] < 0, -rows, rows)  # sign-normalise
        assert len(np.unique(canonical, axis=0)) == len(rows)
        pairs = domain.query_pair[domain.query_env == env]
        states = domain.train_features[env]
        assert not any(np.array_equal(states[a], states[b]) for a, b in pairs)
    assert np.all(domain.delta_norm > domain.config.min_delta_norm)


@pytest.mark.slow
def test_authors_units_scale_differences_by_their_fixed_scales_and_clip():
    """units="authors": raw rewards, raw differences / st, then k / max(1, |k|)."""
    from richpref.authors import AUTHORS_DELTA_SCALES

    config = dataclasses.replace(
        SMALL,
        units="authors",
        delta_normalization="clip",
        min_delta_norm=0.0,
        world=dataclasses.replace(SMALL.world, reverse_feature="authors"),
    )
    domain = build_domain(config)
    np.testing.assert_array_equal(domain.scale, np.ones(7))
    st = np.array(AUTHORS_DELTA_SCALES)
    env, (a, b) = domain.query_env, domain.query_pair.T
    k = (domain.train_features[env, a] - domain.train_features[env, b]) / st
    norms = np.linalg.norm(k, axis=1)
    np.testing.assert_allclose(domain.delta_norm, norms, rtol=1e-12)
    np.testing.assert_allclose(domain.delta_phi, k / np.maximum(1.0, norms)[:, None], rtol=1e-12)
    # Regret tables in raw units: each hypothesis' reward is theta . Phi_raw.
    assert domain.norm == 1.0
    with pytest.raises(ValueError, match="units"):
        DomainConfig(units="pixels")
    with pytest.raises(ValueError, match="min_delta_norm"):
        DomainConfig(min_delta_norm=-0.1)
