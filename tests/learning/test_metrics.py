"""The paper's four measures against loops."""

from __future__ import annotations

import numpy as np
import pytest

from richpref.learning import (
    all_measures,
    close_mass,
    map_alignment,
    normalised_return,
    probability_of_truth,
    regret,
)
from richpref.learning.metrics import regret_losses

from . import reference as ref
from .conftest import unit_rows


@pytest.fixture
def case():
    rng = np.random.default_rng(12)
    num_h, num_f, num_e = 11, 4, 5
    hypotheses = unit_rows(rng, num_h, num_f)
    # Make a few hypotheses close to hypothesis 3, so the 0.9 threshold matters.
    for j, noise in zip((0, 5, 8), (0.1, 0.3, 0.6), strict=True):
        v = hypotheses[3] + noise * rng.normal(size=num_f)
        hypotheses[j] = v / np.linalg.norm(v)
    beliefs = rng.dirichlet(np.ones(num_h), size=6)
    test_features = rng.normal(size=(num_h, num_e, num_f))
    return hypotheses, beliefs, test_features


def test_measures_match_loops(case):
    hypotheses, beliefs, test_features = case
    truths = np.array([3, 0, 7, 3, 10, 5])
    hyp = hypotheses.tolist()
    got = all_measures(beliefs, hypotheses, truths, test_features)
    assert set(got) == {"p_truth", "close_mass", "map_alignment", "regret"}
    close_counts = []
    for r, t in enumerate(truths):
        expected = ref.measures(beliefs[r].tolist(), hyp, int(t), test_features.tolist())
        for key, value in expected.items():
            assert got[key][r] == pytest.approx(value, abs=1e-12), (key, r)
        close_counts.append(sum(ref.dot(h, hyp[t]) > 0.9 for h in hyp))
        # the separate functions agree with all_measures, for a single run
        truth = hypotheses[t]
        assert probability_of_truth(beliefs[r], t) == pytest.approx(expected["p_truth"], abs=1e-15)
        assert close_mass(beliefs[r], hypotheses, truth) == pytest.approx(
            expected["close_mass"], abs=1e-12
        )
        assert map_alignment(beliefs[r], hypotheses, truth) == pytest.approx(
            expected["map_alignment"], abs=1e-12
        )
        assert regret(beliefs[r], test_features, truth, test_features[t]) == pytest.approx(
            expected["regret"], abs=1e-12
        )
    assert max(close_counts) >= 2  # the close set is more than the truth itself somewhere


def test_all_measures_without_regret(case):
    hypotheses, beliefs, _ = case
    got = all_measures(beliefs[0], hypotheses, 4)
    assert set(got) == {"p_truth", "close_mass", "map_alignment"}
    expected = ref.measures(beliefs[0].tolist(), hypotheses.tolist(), 4)
    for key, value in expected.items():
        assert type(got[key]) is float  # plain floats for one belief: they print as numbers
        assert got[key] == pytest.approx(value, abs=1e-12)
    assert repr(got["p_truth"]) == repr(float(beliefs[0][4]))
    batch = all_measures(beliefs, hypotheses, np.full(len(beliefs), 4))
    assert all(isinstance(v, np.ndarray) and v.shape == (len(beliefs),) for v in batch.values())


def test_single_truth_for_a_batch_of_beliefs(case):
    hypotheses, beliefs, test_features = case
    got = all_measures(beliefs, hypotheses, 3, test_features)
    for r in range(len(beliefs)):
        expected = ref.measures(beliefs[r].tolist(), hypotheses.tolist(), 3, test_features.tolist())
        for key, value in expected.items():
            assert got[key][r] == pytest.approx(value, abs=1e-12), key


def test_regret_clips_at_zero_and_vanishes_at_truth(case):
    hypotheses, _, test_features = case
    truth_index = 2
    truth = hypotheses[truth_index]
    at_truth = np.zeros(len(hypotheses))
    at_truth[truth_index] = 1.0
    assert regret(at_truth, test_features, truth, test_features[truth_index]) == 0.0
    # A MAP whose trajectory beats the "optimal" one in some environments and loses in others:
    # only the losses count, averaged over all environments.
    other = 6
    gains = (test_features[truth_index] - test_features[other]) @ truth
    assert np.any(gains < 0) and np.any(gains > 0)
    at_other = np.zeros(len(hypotheses))
    at_other[other] = 1.0
    expected = sum(max(0.0, g) for g in gains.tolist()) / len(gains)
    got = regret(at_other, test_features, truth, test_features[truth_index])
    assert got == pytest.approx(expected, abs=1e-12)
    assert got > 0
    # ... and the unclipped losses are exactly the gains, negative ones included
    losses = regret_losses(at_other, test_features, truth, test_features[truth_index])
    np.testing.assert_allclose(losses, gains, atol=1e-12)
    assert got > losses.mean()  # the clip acted


def test_map_is_the_first_of_ties():
    hypotheses = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    belief = np.array([0.2, 0.4, 0.4])
    truth = np.array([0.0, 1.0])
    assert map_alignment(belief, hypotheses, truth) == pytest.approx(1.0)
    belief = np.array([0.4, 0.2, 0.4])
    assert map_alignment(belief, hypotheses, truth) == pytest.approx(0.0)


def test_close_mass_threshold_is_strict():
    hypotheses = np.array([[1.0, 0.0], [0.9, np.sqrt(1 - 0.81)], [0.95, np.sqrt(1 - 0.9025)]])
    belief = np.array([0.5, 0.2, 0.3])
    got = close_mass(belief, hypotheses, hypotheses[0])
    assert hypotheses[1] @ hypotheses[0] == 0.9  # exactly: 1 * 0.9 + 0 * x
    # theta . theta_GT = 0.9 is not "> 0.9"
    assert got == pytest.approx(0.8, abs=1e-15)
    assert close_mass(belief, hypotheses, hypotheses[0], threshold=0.5) == pytest.approx(1.0)


def test_the_measures_refuse_what_is_not_a_belief():
    hypotheses = unit_rows(np.random.default_rng(0), 6, 3)
    uniform = np.full(6, 1 / 6)
    with pytest.raises(ValueError, match="sum to 1 over the hypotheses, got a sum of 10"):
        all_measures(uniform * 10, hypotheses, 0)  # unnormalised weights
    with pytest.raises(ValueError, match="probabilities, not a log belief"):
        all_measures(np.log(uniform), hypotheses, 0)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        all_measures(np.full(5, 0.2), hypotheses, 0)
    with pytest.raises(ValueError, match=r"truth_index must lie in \[0, 6\)"):
        all_measures(uniform, hypotheses, 6)
    with pytest.raises(ValueError, match="unit norm"):
        all_measures(uniform, hypotheses * 2, 0)
    with pytest.raises(ValueError, match="test_features must have shape"):
        all_measures(uniform, hypotheses, 0, np.zeros((6, 2, 4)))
    close = all_measures(uniform, hypotheses, 0)["close_mass"]
    assert 0 <= close <= 1


def test_normalised_return_matches_loops_and_its_anchors(case):
    """(learned - random) / (true - random), summed over environments, by plain loops; 1 at
    the truth, 0 for a MAP whose trajectories score as random ones do, NaN without room."""
    hypotheses, beliefs, test_features = case
    rng = np.random.default_rng(5)
    random_features = rng.normal(size=test_features.shape[1:]) * 0.1
    truths = np.array([3, 0, 7, 3, 10, 5])
    truth = hypotheses[truths]
    got = normalised_return(beliefs, test_features, truth, test_features[truths], random_features)
    for r in range(len(beliefs)):
        best = max(range(len(hypotheses)), key=lambda h: beliefs[r][h])
        dot = lambda a, b: sum(x * y for x, y in zip(a, b, strict=True))  # noqa: E731
        gained = sum(
            dot(truth[r], test_features[best][e]) - dot(truth[r], random_features[e])
            for e in range(test_features.shape[1])
        )
        room = sum(
            dot(truth[r], test_features[truths[r]][e]) - dot(truth[r], random_features[e])
            for e in range(test_features.shape[1])
        )
        expected = gained / room if room > 0 else float("nan")
        assert got[r] == pytest.approx(expected, abs=1e-12, nan_ok=True)
    at_truth = np.zeros(len(hypotheses))
    at_truth[truths[0]] = 1.0
    one = normalised_return(
        at_truth, test_features, truth[0], test_features[truths[0]], random_features
    )
    assert np.sum((test_features[truths[0]] - random_features) @ truth[0]) > 0  # room to gain
    assert one == pytest.approx(1.0)
    flat = np.repeat(random_features[None], len(hypotheses), axis=0)  # every optimum is random
    nothing = normalised_return(at_truth, flat, truth[0], flat[truths[0]], random_features)
    assert np.isnan(nothing)
