"""The study shows only queries a person can tell apart, checked from independent rollouts."""

import dataclasses

import numpy as np
import pytest
from tests.learning import reference
from tests.study import perceptible_reference
from tests.study.test_service import answer_training, assert_each_shown_query_maximises

from richpref.driving.perceptibility import (
    DomainPaths,
    PerceptibilityCriterion,
    perceptible_queries,
    visibility,
)
from richpref.driving.pool import build_domain
from richpref.driving.world import CAR_LENGTH
from richpref.experiments.presets import QUICK_DOMAIN
from richpref.study.config import StudyConfig
from richpref.study.service import export_tables


def test_rollouts_match_a_plain_python_euler_integration(study_domain):
    paths = DomainPaths.of(study_domain)
    world = study_domain.config.world
    for query in range(study_domain.delta_phi.shape[0]):
        a, b = paths.query(study_domain, np.array([query]))
        env = int(study_domain.query_env[query])
        for states, k in zip((a[0], b[0]), study_domain.query_pair[query], strict=True):
            expected = perceptible_reference.rollout(
                study_domain.extension.train.starts[env], study_domain.train_actions[env, k],
                world.dt, world.friction,
            )  # fmt: skip
            assert np.allclose(states[:, :2], expected, atol=1e-5)
        sep, ta, tb = perceptible_reference.query_measures(study_domain, query)
        measured = visibility(a, b)
        assert measured.separation[0] == pytest.approx(sep, abs=1e-5)
        assert (measured.travel_a[0], measured.travel_b[0]) == pytest.approx((ta, tb), abs=1e-5)


@pytest.mark.parametrize(
    ("min_separation", "min_travel"), [(CAR_LENGTH, CAR_LENGTH), (CAR_LENGTH, 0.0), (0.045, 0.3)]
)
def test_the_study_set_is_exactly_the_queries_passing_the_criterion(
    make_study, study_domain, min_separation, min_travel
):
    config = StudyConfig(
        queries_per_block=3,
        validation_items=3,
        min_separation=min_separation,
        min_travel=min_travel,
    )
    study = make_study(config)
    passing, borderline = perceptible_reference.perceptible(
        study_domain, min_separation, min_travel, margin=1e-5
    )
    shown = set(study.queries.tolist())
    assert passing <= shown <= passing | borderline
    assert 0 < len(shown) < study_domain.delta_phi.shape[0]


def test_every_served_query_passes_the_criterion(make_study, study_domain):
    """Computed from the rollouts, not from the UI: each query any participant was shown."""
    study = make_study(StudyConfig(queries_per_block=6, validation_items=3))
    rng = np.random.default_rng(0)
    for _ in range(4):
        token, _ = study.create_participant()
        answer_training(study, token, lambda s: (["left", "right"][rng.integers(2)], "speed"))
    training = export_tables(study.sessions)["training"]
    assert len(training) == 4 * 2 * 6
    for query in training["query_index"]:
        separation, _, _ = perceptible_reference.query_measures(study_domain, int(query))
        assert separation >= CAR_LENGTH
    # What the participant's page draws is these rollouts.
    state = study.state(study.create_participant()[0])
    q = int(export_tables(study.sessions)["training"]["query_index"].iloc[-1])
    a, b = DomainPaths.of(study_domain).query(study_domain, np.array([q]))
    drawn = {tuple(map(tuple, state["query"]["left"])), tuple(map(tuple, state["query"]["right"]))}
    assert len(drawn) == 2
    for path in drawn:
        assert min(np.abs(np.array(path) - x[0]).max() for x in (a, b)) < 1e-5


def test_information_gain_studies_ask_the_information_gain_argmax(make_study, study_domain):
    study = make_study(
        StudyConfig(queries_per_block=5, validation_items=3, acquisition="information_gain")
    )
    assert_each_shown_query_maximises(
        study, study_domain, reference.information_gain, participants=2, seed=1
    )


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"min_separation": -0.1}, ValueError),
        ({"min_separation": float("nan")}, ValueError),
        ({"min_travel": float("inf")}, ValueError),
        ({"min_separation": True}, TypeError),
        ({"min_travel": "0.1"}, TypeError),
    ],
)
def test_bad_criteria_are_refused(kwargs, error):
    with pytest.raises(error, match=next(iter(kwargs))):
        PerceptibilityCriterion(**kwargs)
    with pytest.raises(error, match=next(iter(kwargs))):
        StudyConfig(**kwargs)


def test_too_strict_a_criterion_says_what_to_do(make_study):
    with pytest.raises(ValueError, match=r"perceptibility criterion .* lower the criterion"):
        make_study(StudyConfig(queries_per_block=3, validation_items=3, min_separation=10.0))


@pytest.mark.slow
def test_a_quick_sized_pool_passes_the_criterion():
    """A pool of the quick scale's size (its 12 training situations: 1078 queries), from
    independent rollouts. Fewer hypotheses and test situations than the quick domain, which
    the criterion does not read: the build takes a third of the time."""
    config = dataclasses.replace(
        QUICK_DOMAIN, num_test_envs=1, num_hypotheses=60, scale_samples=100
    )
    domain = build_domain(config)
    assert domain.delta_phi.shape[0] > 1000
    chosen = set(perceptible_queries(domain).tolist())
    passing, borderline = perceptible_reference.perceptible(
        domain, CAR_LENGTH, CAR_LENGTH, margin=1e-5
    )
    assert passing <= chosen <= passing | borderline
    assert 0.5 < len(chosen) / domain.delta_phi.shape[0] < 0.9


def test_travel_is_displacement_not_path_length():
    """A car that goes half a road forward and comes back has travelled nothing to the eye."""
    there_and_back = np.zeros((1, 5, 4))
    there_and_back[0, :, 1] = [0.0, 0.25, 0.5, 0.25, 0.0]
    straight = np.zeros((1, 5, 4))
    straight[0, :, 1] = [0.0, 0.1, 0.2, 0.3, 0.4]
    measured = visibility(there_and_back, straight)
    assert measured.travel_a[0] == 0.0 and measured.travel_b[0] == pytest.approx(0.4)
    assert measured.separation[0] == pytest.approx(0.4)
    criterion = PerceptibilityCriterion()
    assert criterion.min_travel == CAR_LENGTH
    assert not criterion.passes(measured)[0]
    assert PerceptibilityCriterion(min_travel=0.0).passes(measured)[0]
