"""The domain protocol, the generic builder (CEM, scales, pool, regret), the Gymnasium adapter."""

from __future__ import annotations

import itertools
import pathlib
import pickle
import sys
from typing import ClassVar

import numpy as np
import pytest

from richpref.domains import (
    CEMConfig,
    FeatureDomainConfig,
    FeatureSet,
    GymnasiumSource,
    Trajectory,
    build_feature_domain,
    cem_optimize,
    check_source,
    load_feature_set,
)
from richpref.domains.classic_control import MOUNTAIN_CAR, PENDULUM


class PointMass:
    """A pure-NumPy domain: a point on a line pushed by bounded actions (the protocol's test)."""

    name = "point-mass"
    feature_names = ("position", "effort", "wiggle")
    feature_descriptions: ClassVar[dict[str, str]] = {
        "position": "ending far to the right",
        "effort": "pushing hard",
        "wiggle": "changing direction",
    }
    horizon = 3
    action_low = np.array([-1.0])
    action_high = np.array([1.0])

    def situations(self, num, seed):
        return np.random.default_rng(seed).integers(0, 1000, num)

    def rollout(self, situation, actions):
        start = (situation % 7) / 7.0
        positions = start + np.concatenate([[0.0], np.cumsum(actions[:, 0])])
        return Trajectory(positions[:, None], np.asarray(actions), np.zeros(self.horizon))

    def features(self, trajectory):
        a = trajectory.actions[:, 0]
        x = trajectory.observations[:, 0]
        return np.array([x[-1], np.mean(a**2), np.abs(np.diff(a)).sum()])

    def frames(self, situation, actions):
        return None

    def distance(self, a, b):
        return float(np.abs(a.observations - b.observations).max())


SMALL = FeatureDomainConfig(
    num_train_situations=3,
    num_test_situations=2,
    num_hypotheses=12,
    num_truths=3,
    num_plausible=4,
    scale_samples=16,
    cem=CEMConfig(population=48, iterations=5),
)


@pytest.fixture(scope="module")
def point_domain():
    return build_feature_domain(PointMass(), SMALL)


def test_cem_finds_the_optimum_of_a_small_problem():
    # Brute force over a fine grid of the 3 actions; CEM gets within a few percent of it.
    source, weights = PointMass(), np.array([1.0, -0.3, 0.2])
    grid = np.linspace(-1, 1, 21)
    best = max(
        weights @ source.features(source.rollout(4, np.array(a)[:, None]))
        for a in itertools.product(grid, repeat=3)
    )
    actions, features = cem_optimize(
        source, 4, weights, CEMConfig(population=64, iterations=6), np.random.default_rng(0)
    )
    assert np.all(np.abs(actions) <= 1.0)
    np.testing.assert_allclose(features, source.features(source.rollout(4, actions)))
    assert weights @ features >= best - 0.05 * abs(best)


def test_the_built_domain_has_every_array_consistent(point_domain):
    d, source = point_domain, PointMass()
    num_e, num_k, num_h, num_s = 3, 4, 12, 2
    assert d.train_actions.shape == (num_e, num_k, 3, 1)
    assert d.train_features.shape == (num_e, num_k, 3)
    assert d.test_features.shape == (num_h, num_s, 3) and d.test_actions.shape == (
        num_h,
        num_s,
        3,
        1,
    )
    np.testing.assert_allclose(np.linalg.norm(d.hypotheses, axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(d.delta_phi, axis=1), 1.0)
    assert np.all(d.delta_norm > SMALL.min_delta_norm)
    assert len(set(map(tuple, np.c_[d.query_env, d.query_pair]))) == d.delta_phi.shape[0]
    # each query's delta_phi is its two trajectories' scaled, normalised difference
    for q in range(d.delta_phi.shape[0]):
        a, b = d.query_trajectories(q)
        raw = (source.features(a) - source.features(b)) / d.scale
        np.testing.assert_allclose(raw / np.linalg.norm(raw), d.delta_phi[q], atol=1e-12)
    # regret tables: the stored trajectories are what they say, and none is beaten under its
    # own reward by another hypothesis' (best_known), so regret is never negative
    for h, s in itertools.product(range(num_h), range(num_s)):
        trajectory = source.rollout(int(d.test_situations[s]), d.test_actions[h, s])
        np.testing.assert_allclose(source.features(trajectory) / d.scale, d.test_features[h, s])
    own = np.einsum("hd,hsd->hs", d.hypotheses, d.test_features)
    others = np.einsum("hd,ksd->hks", d.hypotheses, d.test_features).max(axis=1)
    assert np.all(own >= others - 1e-12)


def test_the_build_is_seeded(point_domain):
    again = build_feature_domain(PointMass(), SMALL)
    for name in ("scale", "hypotheses", "delta_phi", "test_features", "train_actions"):
        np.testing.assert_array_equal(getattr(again, name), getattr(point_domain, name))
    other = build_feature_domain(PointMass(), FeatureDomainConfig(**{**SMALL.__dict__, "seed": 1}))
    assert not np.array_equal(other.hypotheses, point_domain.hypotheses)


def test_the_experiments_run_on_a_built_domain(point_domain):
    from richpref.experiments.demo import run_demo

    results = run_demo(num_queries=4, num_runs=3, domain=point_domain)
    for measures in results.values():
        assert measures["close_mass"].shape == (5, 3)
        assert np.all(np.isfinite(measures["regret"]))
    # the clip at zero never acts on this domain: no hypothesis' trajectory beats a truth's own
    from richpref.experiments.diagnostics import regret_clip

    assert regret_clip(point_domain)["min_loss"] >= -1e-12


def test_a_source_that_breaks_the_protocol_is_named():
    class NoFeatures(PointMass):
        features = None

    with pytest.raises(TypeError, match="features"):
        check_source(NoFeatures())

    class Undescribed(PointMass):
        feature_descriptions: ClassVar[dict[str, str]] = {"position": "x"}

    with pytest.raises(ValueError, match="effort"):
        check_source(Undescribed())

    class Constant(PointMass):
        def features(self, trajectory):
            return np.array([trajectory.observations[-1, 0], 1.0, 0.5])

    with pytest.raises(ValueError, match="effort, wiggle never vary"):
        build_feature_domain(Constant(), SMALL)


def test_feature_sets_check_what_they_return(tmp_path):
    bad = FeatureSet(("a", "b"), {"a": "", "b": ""}, lambda t: np.zeros(3))
    with pytest.raises(ValueError, match="names 2 features"):
        bad(Trajectory(np.zeros((2, 1)), np.zeros((1, 1)), np.zeros(1)))
    nan = FeatureSet(("a",), {"a": ""}, lambda t: np.array([np.nan]))
    with pytest.raises(ValueError, match="non-finite"):
        nan(Trajectory(np.zeros((2, 1)), np.zeros((1, 1)), np.zeros(1)))
    assert load_feature_set("richpref.domains.classic_control:PENDULUM") is PENDULUM  # its spec
    for spec, message in (
        ("nocolon", "module:attribute"),
        ("no_such_module_xyz:F", "cannot import"),
        ("richpref.domains.classic_control:pendulum_features", "must be a richpref"),
    ):
        with pytest.raises(ValueError, match=message):
            load_feature_set(spec)


@pytest.mark.parametrize(
    ("env_id", "features", "horizon"),
    [("Pendulum-v1", PENDULUM, 10), ("MountainCarContinuous-v0", MOUNTAIN_CAR, 12)],
)
def test_gymnasium_environments_follow_the_protocol(env_id, features, horizon):
    source = check_source(GymnasiumSource(env_id, features, horizon=horizon))
    situations = source.situations(3, seed=5)
    np.testing.assert_array_equal(situations, source.situations(3, seed=5))
    rng = np.random.default_rng(0)
    actions = rng.uniform(source.action_low, source.action_high, (horizon, 1))
    a = source.rollout(int(situations[0]), actions)
    b = source.rollout(int(situations[0]), actions)
    np.testing.assert_array_equal(a.observations, b.observations)  # a seed is a situation
    assert a.observations.shape[0] == horizon + 1 and a.actions.shape == (horizon, 1)
    phi = source.features(a)
    assert phi.shape == (5,) and np.all(np.isfinite(phi))
    other = source.rollout(int(situations[0]), -actions)
    assert source.distance(a, other) > 0 and source.distance(a, b) == 0
    frames = source.frames(int(situations[0]), actions)
    assert frames.dtype == np.uint8 and frames.shape[0] == horizon + 1 and frames.shape[-1] == 3
    again = pickle.loads(pickle.dumps(source))  # process executors send domains to workers
    np.testing.assert_array_equal(
        again.rollout(int(situations[0]), actions).observations, a.observations
    )


def test_gymnasium_errors_are_clear(monkeypatch):
    with pytest.raises(ValueError, match="1-D Box"):
        GymnasiumSource("CartPole-v1", PENDULUM, horizon=5)  # a discrete action space
    with pytest.raises(ValueError, match="cannot make"):
        GymnasiumSource("NoSuchEnvironment-v0", PENDULUM, horizon=5)
    with pytest.raises(ValueError, match="episode limit"):
        GymnasiumSource("Pendulum-v1", PENDULUM, horizon=500)
    source = GymnasiumSource("Pendulum-v1", PENDULUM, horizon=4)
    with pytest.raises(ValueError, match=r"actions must have shape \(4, 1\)"):
        source.rollout(0, np.zeros((3, 1)))
    from richpref import extras
    from richpref.errors import MissingExtraError

    # as without Gymnasium installed (CI checks the real thing: .ci/extras.py)
    monkeypatch.setitem(extras.EXTRAS, "gymnasium", (("no_such_module_xyz", "gymnasium"),))
    with pytest.raises(MissingExtraError, match=r"pip install 'richpref\[gymnasium\]'"):
        GymnasiumSource("Pendulum-v1", PENDULUM, horizon=4)


def test_the_mujoco_reacher_follows_the_protocol():
    from richpref.domains.mujoco import REACHER

    source = check_source(GymnasiumSource("Reacher-v5", REACHER, horizon=8))
    actions = np.random.default_rng(1).uniform(-1, 1, (8, 2))
    a = source.rollout(3, actions)
    phi = source.features(a)
    assert phi.shape == (5,) and np.all(np.isfinite(phi)) and phi[0] > 0  # a distance
    np.testing.assert_array_equal(source.rollout(3, actions).observations, a.observations)
    still = source.features(source.rollout(3, np.zeros((8, 2))))
    assert still[1] == 0.0 and still[4] == 0.0  # no torque: no effort, no jerk


EXAMPLES = pathlib.Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("script", ["custom_domain", "pendulum", "mountain_car", "reacher"])
def test_each_example_runs_at_a_tiny_size(script, monkeypatch, capsys):
    import runpy

    monkeypatch.setattr(sys, "argv", [f"{script}.py", "--tiny"])
    monkeypatch.syspath_prepend(str(EXAMPLES))
    runpy.run_path(str(EXAMPLES / f"{script}.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "queries" in out and "hypotheses" in out
    for condition in ("oracle comparison", "oracle rich", "noisy comparison", "noisy rich"):
        assert condition in out
    assert "close_mass" in out and "regret" in out


def test_the_driving_domain_is_a_source_with_the_pools_numbers(small_domain):
    # The first implementation of the protocol: its features of the pool's own controls are
    # the pool's features, its distance the study's separation.
    from richpref.driving.perceptibility import DomainPaths, visibility
    from richpref.driving.source import DrivingSource

    d = small_domain
    source = check_source(d.source)
    assert isinstance(source, DrivingSource)
    paths = DomainPaths.of(d)
    for q in range(0, d.delta_phi.shape[0], 4):
        env = int(d.query_env[q])
        a, b = (source.rollout(env, c) for c in d.query_actions(q))
        pair = d.query_pair[q]
        np.testing.assert_allclose(source.features(a), d.train_features[env, pair[0]], rtol=1e-5)
        np.testing.assert_allclose(source.features(b), d.train_features[env, pair[1]], rtol=1e-5)
        separation = visibility(*paths.query(d, np.array([q]))).separation[0]
        assert source.distance(a, b) == pytest.approx(separation, rel=1e-5)
    test = DrivingSource(d.config.world, d.extension.test)
    assert len(test.situations(2, seed=0)) == 2
    with pytest.raises(ValueError, match="environments"):
        test.situations(99, seed=0)
