"""The one learner interface and the one factory: every learner is one, the factory's equal."""

import math

import numpy as np
import pytest

from richpref.learning import (
    ActiveLearner,
    BetaGrid,
    Learner,
    LearnerSpec,
    ObservationModel,
    OnlineBetaLearner,
    ParticleLearner,
    PoolScorer,
    make_learner,
)
from richpref.learning.particles import sample_sphere

RICH = ObservationModel("rich", beta_c=2.0, beta_f=2.0)


@pytest.fixture
def pool():
    rng = np.random.default_rng(3)
    return sample_sphere(40, 3, rng=rng), rng.normal(size=(25, 3)) / 2


def _drive(learner, steps: int, runs: int | None):
    """Asks ``steps`` queries, answering A with feature 0 (every run): the queries asked."""
    asked = []
    for _ in range(steps):
        query = learner.select()
        asked.append(np.asarray(query).copy())
        shape = () if runs is None else (runs,)
        learner.observe(np.zeros(shape, int), np.zeros(shape, int))
    return np.array(asked)


@pytest.mark.parametrize(
    ("spec", "direct"),
    [
        (
            LearnerSpec(RICH, "information_gain"),
            lambda h, d, **kw: Learner(h, d, RICH, "information_gain", **kw),
        ),
        (LearnerSpec(RICH, "random"), lambda h, d, **kw: Learner(h, d, RICH, "random", **kw)),
        (
            LearnerSpec(RICH, "volume_removal", BetaGrid.around(RICH, (0.5, 1.0, 2.0))),
            lambda h, d, **kw: OnlineBetaLearner(
                h, d, BetaGrid.around(RICH, (0.5, 1.0, 2.0)), "volume_removal", **kw
            ),
        ),
    ],
    ids=["exact", "random", "online-beta"],
)
def test_the_factory_makes_what_direct_construction_makes(pool, spec, direct):
    hypotheses, delta_phi = pool
    made = make_learner(spec, hypotheses, delta_phi, num_runs=3, seed=[1, 2, 3])
    reference = direct(hypotheses, delta_phi, num_runs=3, seed=[1, 2, 3])
    assert type(made) is type(reference) and isinstance(made, ActiveLearner)
    np.testing.assert_array_equal(_drive(made, 5, 3), _drive(reference, 5, 3))
    np.testing.assert_array_equal(made.probabilities, reference.probabilities)


def test_shared_scorers_give_the_same_learner(pool):
    hypotheses, delta_phi = pool
    spec = LearnerSpec(RICH, "information_gain")
    (model,) = spec.models
    scorer = PoolScorer(hypotheses, delta_phi, model, spec.acquisition)
    shared = make_learner(spec, None, None, scorers=[scorer], num_runs=2, seed=[4, 5])
    own = make_learner(spec, hypotheses, delta_phi, num_runs=2, seed=[4, 5])
    np.testing.assert_array_equal(_drive(shared, 4, 2), _drive(own, 4, 2))
    with pytest.raises(ValueError, match="one scorer per model"):
        make_learner(spec, None, None, scorers=[scorer, scorer])


def test_a_particle_spec_makes_a_particle_learner_of_one_run(pool):
    _, delta_phi = pool
    spec = LearnerSpec(RICH, "volume_removal", num_particles=200)
    made = make_learner(spec, None, delta_phi, seed=7)
    reference = ParticleLearner(delta_phi, RICH, "volume_removal", num_particles=200, seed=7)
    assert isinstance(made, ParticleLearner) and isinstance(made, ActiveLearner)
    np.testing.assert_array_equal(_drive(made, 3, None), _drive(reference, 3, None))
    np.testing.assert_array_equal(made.hypotheses, reference.hypotheses)
    with pytest.raises(ValueError, match="one run"):
        make_learner(spec, None, delta_phi, num_runs=2)


def test_a_spec_refuses_what_no_learner_is():
    grid = BetaGrid.around(RICH, (0.5, 1.0))
    with pytest.raises(ValueError, match="not both"):
        LearnerSpec(RICH, "volume_removal", grid, num_particles=10)
    comparison = ObservationModel("comparison", beta_c=math.inf)
    with pytest.raises(ValueError):
        LearnerSpec(comparison, "skip_volume_removal")  # eq. 10 needs a rich model's epsilon
    with pytest.raises(TypeError, match="ObservationModel"):
        LearnerSpec("rich")
    assert [LearnerSpec(RICH).kind, LearnerSpec(RICH, beta_grid=grid).kind] == [
        "exact",
        "online_beta",
    ]


def test_the_driving_and_study_learners_are_active_learners(small_domain):
    from richpref.driving.synthesis import SynthesisConfig
    from richpref.driving.synthesis_learner import SynthesisLearner
    from richpref.study._synthesis import SynthesisBelief

    config = SynthesisConfig(pool_starts=1, random_starts=1, steps=2)
    synthesising = SynthesisLearner(small_domain, RICH, "information_gain", config=config)
    assert isinstance(synthesising, ActiveLearner)
    with pytest.raises(ValueError, match="no query_index"):  # checked before anything else
        synthesising.observe(0, 0, query_index=3)
    belief = SynthesisBelief(small_domain.hypotheses, small_domain.delta_phi, RICH)
    assert isinstance(belief, ActiveLearner)
    with pytest.raises(TypeError, match="selects nothing"):
        belief.select()
