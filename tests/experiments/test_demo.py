import math

import numpy as np
import pytest

from richpref.experiments.demo import MEASURES, demo_conditions, run_demo
from richpref.experiments.users import answer_batch, make_users
from richpref.learning import NO_FEATURE, ObservationModel
from richpref.paper import NOISY_BETA_F, PILOT_BETA_C_RICH
from richpref.toy import make_toy_domain


@pytest.fixture(scope="module")
def domain():
    return make_toy_domain(num_hypotheses=120, num_train_envs=8, candidates_per_env=8, seed=3)


def test_toy_domain_shapes_and_determinism(domain):
    again = make_toy_domain(num_hypotheses=120, num_train_envs=8, candidates_per_env=8, seed=3)
    assert domain.hypotheses.shape == (120, 4)
    assert domain.delta_phi.shape == (8 * 28, 4)
    assert domain.test_features.shape == (120, 10, 4)
    np.testing.assert_allclose(np.linalg.norm(domain.hypotheses, axis=1), 1.0)
    assert np.linalg.norm(domain.delta_phi, axis=1).max() == pytest.approx(1.0)
    for field in ("hypotheses", "delta_phi", "test_features", "truths"):
        np.testing.assert_array_equal(getattr(domain, field), getattr(again, field))
    # Each hypothesis' test trajectory is its best candidate: no other hypothesis' is better.
    rewards = np.einsum("hd,ked->hke", domain.hypotheses, domain.test_features)
    own = rewards[np.arange(120), np.arange(120)]
    assert np.all(own[:, None, :] >= rewards - 1e-12)


def test_users_are_seeded_and_independent(domain):
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.0)
    thetas = domain.hypotheses[:5]
    a = answer_batch(make_users(model, thetas, seed=1), domain.delta_phi[:5])
    b = answer_batch(make_users(model, thetas, seed=1), domain.delta_phi[:5])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.all(a[1] != NO_FEATURE)


def test_oracle_rich_learns_truth_faster_than_comparison(domain):
    results = run_demo(num_queries=6, num_runs=10, domain=domain)
    for out in (results["oracle rich"], results["oracle comparison"]):
        assert set(out) == set(MEASURES)
        assert out["p_truth"].shape == (7, 10)
        assert np.all(out["p_truth"] > 0)  # an oracle never eliminates its ground truth
        assert np.all(np.isfinite(out["regret"]))
    rich, comparison = results["oracle rich"]["p_truth"], results["oracle comparison"]["p_truth"]
    assert rich[-1].mean() > comparison[-1].mean()


def test_demo_conditions_are_the_presets_arms():
    names = ["oracle comparison", "oracle rich", "noisy comparison", "noisy rich"]
    conditions = dict(zip(names, demo_conditions(), strict=True))
    assert [c.name for c in conditions.values()] == names
    noisy = ObservationModel("rich", beta_c=PILOT_BETA_C_RICH, beta_f=NOISY_BETA_F)
    assert conditions["noisy rich"].user == conditions["noisy rich"].learner == noisy
    oracle = conditions["oracle comparison"]
    assert oracle.user == oracle.learner == ObservationModel("comparison", beta_c=math.inf)


def test_run_demo_reports_every_condition(domain):
    seen = []
    results = run_demo(num_queries=3, num_runs=4, domain=domain, on_condition=seen.append)
    assert [c.name for c in seen] == list(results)
    assert len(results) == 4
    for history in results.values():
        assert history["close_mass"].shape == (4, 4)
