"""The authors' simulated-user skip test (cirlf_eps.py:150-151) and SimulatedUser.skip_rule."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from richpref.experiments.users import SimulatedUser, authors_code_skips, make_users
from richpref.learning import NO_FEATURE, ObservationModel, answer_table, sample_answer

# The authors' "I don't know" runs: beta_c = 5, beta_f = 2.5, epsilon = 0.06, 7 features.
AUTHORS = ObservationModel("rich", beta_c=5.0, beta_f=2.5, epsilon=0.06)
D = 7


def reference_skips(beta, epsilon, theta, dphi):
    """Plain Python: t_i = exp(beta a_i) / sum_j beta exp(a_j), skip iff all t_i in the band."""
    a = [abs(t * x) for t, x in zip(theta, dphi, strict=True)]
    denominator = sum(beta * math.exp(aj) for aj in a)
    d = len(a)
    return all(1 / d - epsilon < math.exp(beta * ai) / denominator <= 1 / d + epsilon for ai in a)


def unit_rows(rng, num, dim):
    rows = rng.normal(size=(num, dim))
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


# ---------------------------------------------------------------- (a) by hand


@pytest.mark.parametrize("epsilon", [1e-9, 0.06, 0.5])
def test_equal_contributions_give_one_over_d_and_skip(epsilon):
    # beta_f = 1: t_i = e^a / (3 e^a) = 1/3 for all three features, inside any band.
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.0, epsilon=epsilon)
    s = 1 / math.sqrt(3)
    theta, dphi = np.array([s, -s, s]), np.array([0.5, 0.5, -0.5])
    assert authors_code_skips(model, theta, dphi)
    assert authors_code_skips(model, theta, dphi).shape == ()


def test_unequal_contributions_outside_the_band_do_not_skip():
    # a = (1, 0, 0), beta_f = 1: t = (e, 1, 1) / (e + 2) = (0.576, 0.212, 0.212), far from 1/3.
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.0, epsilon=0.06)
    theta, dphi = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.5, -0.5])
    t = [math.e / (math.e + 2), 1 / (math.e + 2)]
    assert t[0] > 1 / 3 + 0.06 and t[1] < 1 / 3 - 0.06
    assert not authors_code_skips(model, theta, dphi)


def test_beta_outside_the_exp_in_the_denominator_only():
    # delta_phi = 0: the softmax is exactly uniform, so eq. 8 skips for any epsilon; their
    # t_i = e^0 / (2 * 3 e^0) = 1/6 with beta_f = 2, inside (1/3 - eps, 1/3 + eps] only for
    # eps > 1/6.
    theta, dphi = np.array([0.6, 0.8, 0.0]), np.zeros(3)
    narrow = ObservationModel("rich", beta_c=1.0, beta_f=2.0, epsilon=0.1)
    assert answer_table(narrow, theta, dphi).skip.all()
    assert not authors_code_skips(narrow, theta, dphi)
    wide = ObservationModel("rich", beta_c=1.0, beta_f=2.0, epsilon=0.2)
    assert authors_code_skips(wide, theta, dphi)


def test_band_is_open_below_and_closed_above():
    # delta_phi = 0, d = 2: t_i = 1 / (2 beta), exact in floating point.
    theta, dphi = np.array([0.6, 0.8]), np.zeros(2)
    # beta_f = 2: t = 1/4 = 1/2 - 1/4, on the open lower edge: no skip.
    lower = ObservationModel("rich", beta_c=1.0, beta_f=2.0, epsilon=0.25)
    assert not authors_code_skips(lower, theta, dphi)
    assert authors_code_skips(dataclasses.replace(lower, epsilon=0.2500001), theta, dphi)
    # beta_f = 1/2: t = 1 = 1/2 + 1/2, on the closed upper edge: a skip.
    upper = ObservationModel("rich", beta_c=1.0, beta_f=0.5, epsilon=0.5)
    assert authors_code_skips(upper, theta, dphi)
    assert not authors_code_skips(dataclasses.replace(upper, epsilon=0.4999999), theta, dphi)


def test_broadcasts_and_matches_a_plain_loop():
    rng = np.random.default_rng(5)
    thetas = unit_rows(rng, 6, 3)  # (6, 3)
    queries = rng.normal(size=(40, 1, 3)) * rng.uniform(0.01, 1.0, size=(40, 1, 1))  # (40, 1, 3)
    for beta, epsilon in [(1.0, 0.05), (1.0, 0.2), (0.6, 0.3), (2.5, 0.06)]:
        model = ObservationModel("rich", beta_c=1.0, beta_f=beta, epsilon=epsilon)
        got = authors_code_skips(model, thetas, queries)
        assert got.shape == (40, 6)
        assert got.dtype == np.bool_
        expected = [
            [reference_skips(beta, epsilon, t, q[0]) for t in thetas.tolist()]
            for q in queries.tolist()
        ]
        np.testing.assert_array_equal(got, expected)
        if (beta, epsilon) in ((1.0, 0.2), (0.6, 0.3)):
            assert 0 < got.sum() < got.size  # some skip, some do not: the loop is informative


def test_with_beta_one_it_is_eq8_with_a_strict_lower_bound():
    # beta_f = 1 puts beta inside both exps: t is the model's own softmax (magnitude score).
    rng = np.random.default_rng(6)
    model = ObservationModel("rich", beta_c=1.0, beta_f=1.0, epsilon=0.05)
    thetas = unit_rows(rng, 2000, 4)
    dphi = rng.normal(size=(2000, 4)) * rng.uniform(0.0, 0.6, size=(2000, 1))
    eq8 = answer_table(model, thetas, dphi).skip[:, 0]
    ours = authors_code_skips(model, thetas, dphi)
    assert 0 < ours.sum() < ours.size
    np.testing.assert_array_equal(ours, eq8)  # no sample lands exactly on 1/d - epsilon


@pytest.mark.parametrize("beta", [0.0, math.inf])
def test_degenerate_betas_never_skip(beta):
    model = ObservationModel("rich", beta_c=1.0, beta_f=beta, epsilon=1.0)
    theta, dphi = np.array([0.6, 0.8, 0.0]), np.array([0.1, 0.1, 0.1])
    with np.errstate(all="raise"):
        assert not authors_code_skips(model, theta, dphi)


# ---------------------------------------------------------------- (b) the never-skips bound


def test_the_authors_simulated_user_never_skips():
    rng = np.random.default_rng(2018)
    n = 200_000
    thetas = unit_rows(rng, n, D)
    directions = unit_rows(rng, n, D)
    radii = rng.uniform(0.0, 1.0, size=(n, 1))
    radii[: n // 2] = 1.0  # half on the sphere |dphi| = 1, the hardest case for the bound
    dphi = directions * radii
    # and the worst case of the docs: every a_i = 1/7
    thetas[0] = np.full(D, 1 / math.sqrt(D))
    dphi[0] = np.full(D, 1 / math.sqrt(D))
    assert np.all(np.linalg.norm(dphi, axis=1) <= 1 + 1e-12)
    assert not authors_code_skips(AUTHORS, thetas, dphi).any()
    # The same model's eq. 8 mask does skip on many of them (the search is not vacuous).
    eq8 = answer_table(AUTHORS, thetas, dphi).skip[:, 0]
    assert eq8.sum() > 1000
    # And a plain loop agrees on a sample, including the worst case.
    for i in [0, *rng.integers(0, n, size=300).tolist()]:
        assert not reference_skips(2.5, 0.06, thetas[i].tolist(), dphi[i].tolist())


# ---------------------------------------------------------------- (c) SimulatedUser


def _queries(seed, num, dim=D):
    rng = np.random.default_rng(seed)
    return unit_rows(rng, num, dim) * rng.uniform(0.0, 1.0, size=(num, 1))


def _answers(user, queries):
    return [user.answer(q) for q in queries]


def test_authors_code_user_answers_like_the_user_without_epsilon():
    theta = unit_rows(np.random.default_rng(1), 1, D)[0]
    queries = _queries(2, 400)
    authors = SimulatedUser(AUTHORS, theta, np.random.default_rng(9), skip_rule="authors-code")
    no_eps = dataclasses.replace(AUTHORS, epsilon=None)
    plain = SimulatedUser(no_eps, theta, np.random.default_rng(9))
    got = _answers(authors, queries)
    assert got == _answers(plain, queries)
    assert all(feature != NO_FEATURE for _, feature in got)
    assert all(isinstance(c, int) and isinstance(f, int) for c, f in got)
    # while the eq. 8 user of the same model does say "I don't know" on these queries
    eq8 = _answers(SimulatedUser(AUTHORS, theta, np.random.default_rng(9)), queries)
    assert sum(feature == NO_FEATURE for _, feature in eq8) > 10


def test_authors_code_user_drops_the_feature_where_the_test_says_so():
    # beta_f = 1 and small queries: their test does fire; the choices stay those of the user
    # without epsilon, the feature becomes NO_FEATURE exactly where authors_code_skips says.
    model = ObservationModel("rich", beta_c=2.0, beta_f=1.0, epsilon=0.05)
    theta = unit_rows(np.random.default_rng(3), 1, 3)[0]
    queries = _queries(4, 300, dim=3)
    got = _answers(SimulatedUser(model, theta, np.random.default_rng(5), "authors-code"), queries)
    plain = dataclasses.replace(model, epsilon=None)
    expected = _answers(SimulatedUser(plain, theta, np.random.default_rng(5)), queries)
    skips = authors_code_skips(model, theta, queries)
    assert 0 < skips.sum() < len(queries)
    for (choice, feature), (e_choice, e_feature), skip in zip(got, expected, skips, strict=True):
        assert choice == e_choice
        assert feature == (NO_FEATURE if skip else e_feature)


def test_make_users_passes_the_skip_rule():
    thetas = unit_rows(np.random.default_rng(7), 4, D)
    users = make_users(AUTHORS, thetas, seed=11, skip_rule="authors-code")
    assert [u.skip_rule for u in users] == ["authors-code"] * 4
    assert [u.skip_rule for u in make_users(AUTHORS, thetas, seed=11)] == ["eq8"] * 4
    streams = np.random.SeedSequence(11).spawn(4)
    queries = _queries(8, 50)
    for user, theta, stream in zip(users, thetas, streams, strict=True):
        again = SimulatedUser(AUTHORS, theta, np.random.default_rng(stream), "authors-code")
        assert _answers(user, queries) == _answers(again, queries)


# ---------------------------------------------------------------- (d) errors


def test_unknown_skip_rule():
    theta = np.array([0.6, 0.8])
    match = r"skip_rule must be one of 'eq8', 'authors-code', got 'eq. 8'"
    with pytest.raises(ValueError, match=match):
        SimulatedUser(AUTHORS, theta, np.random.default_rng(0), skip_rule="eq. 8")
    with pytest.raises(ValueError, match=match):
        make_users(AUTHORS, theta[None], seed=0, skip_rule="eq. 8")


@pytest.mark.parametrize(
    "model",
    [ObservationModel("comparison", beta_c=2.0), ObservationModel("rich", beta_c=2.0)],
    ids=["comparison", "rich-without-epsilon"],
)
def test_authors_code_needs_a_rich_model_with_epsilon(model):
    theta = np.array([0.6, 0.8])
    match = r"skip_rule='authors-code' needs a rich model with epsilon set"
    with pytest.raises(ValueError, match=match):
        SimulatedUser(model, theta, np.random.default_rng(0), skip_rule="authors-code")
    with pytest.raises(ValueError, match=match):
        make_users(model, theta[None], seed=0, skip_rule="authors-code")
    with pytest.raises(ValueError, match=match):
        authors_code_skips(model, theta, np.array([0.1, 0.2]))
    # the default rule takes any model
    SimulatedUser(model, theta, np.random.default_rng(0))


# ---------------------------------------------------------------- (e) the default is unchanged


@pytest.mark.parametrize(
    "model",
    [AUTHORS, dataclasses.replace(AUTHORS, epsilon=None), ObservationModel("comparison")],
    ids=["rich-epsilon", "rich", "comparison"],
)
def test_default_user_answers_as_sample_answer(model):
    theta = unit_rows(np.random.default_rng(12), 1, D)[0]
    queries = _queries(13, 200)
    user = SimulatedUser(model, theta, np.random.default_rng(14))
    assert user.skip_rule == "eq8"
    assert [f.name for f in dataclasses.fields(SimulatedUser)][-1] == "skip_rule"
    rng = np.random.default_rng(14)
    expected = [sample_answer(model, theta, q, rng) for q in queries]
    assert _answers(user, queries) == expected
    if model.epsilon is not None:
        assert any(feature == NO_FEATURE for _, feature in expected)
