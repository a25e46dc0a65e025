"""The learners kept between requests give exactly what a replay of the stored answers gives."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from tests.study.conftest import SMALL_STUDY
from tests.study.test_server import _replay_matches
from tests.study.test_service import answer_training

from richpref.driving.world import FEATURE_NAMES
from richpref.learning import NO_FEATURE
from richpref.study.answers import BLOCKS, Answer
from richpref.study.config import StudyConfig
from richpref.study.service import LearnerCache, export_tables

LONG_BLOCKS = StudyConfig(queries_per_block=8, validation_items=3)


def random_answer(rng, block, query) -> Answer:
    """A random answer to ``query``: a side and, in the rich block, a feature or a skip."""
    feature = None
    if block == "rich":
        feature = int(rng.integers(-1, len(FEATURE_NAMES)))  # -1: "I don't know"
    return Answer(query, int(rng.integers(2)), feature)


def assert_same_as_replay(study, block, answers, participant) -> None:
    """The cached learner's query, MAP and belief are a fresh replay's, bit for bit."""
    fresh = study.learners.learner(block, answers)
    expected_query = int(study.queries[fresh.select()])
    assert study.learners.next_query(block, answers, participant) == expected_query
    assert study.learners.map_hypothesis(block, answers, participant) == int(
        np.argmax(fresh.probabilities)
    )
    steps = study.learners.steps(answers)
    with study.learners.cache.learner(participant, block, steps) as cached:
        assert np.array_equal(cached.log_belief, fresh.log_belief)
        assert np.array_equal(cached.probabilities, fresh.probabilities)
        assert np.array_equal(cached.asked, fresh.asked)
        assert cached.num_observed == len(answers)


def walk(study, block, participant, rng, length):
    """Asks and answers ``length`` queries of ``block`` through the cache, checking each step."""
    answers = []
    for _ in range(length):
        assert_same_as_replay(study, block, answers, participant)
        query = study.learners.next_query(block, answers, participant)
        answers.append(random_answer(rng, block, query))
    assert_same_as_replay(study, block, answers, participant)
    return answers


@pytest.mark.parametrize("seed", range(4))
def test_random_answer_sequences_match_a_fresh_replay(make_study, seed):
    study = make_study(LONG_BLOCKS)
    rng = np.random.default_rng(seed)
    for participant in range(3):
        for block in BLOCKS:
            walk(study, block, participant, rng, LONG_BLOCKS.queries_per_block)


def test_each_answer_observes_one_answer_whatever_came_before(make_study):
    study = make_study(LONG_BLOCKS)
    token, _ = study.create_participant()
    observed = [study.learners.cache.counts.observed]
    state = study.state(token)
    while state["phase"] == "training":
        feature = "speed" if state["block"] == "rich" else None
        state = study.answer_query(token, state["block"], state["position"], "left", feature)
        observed.append(study.learners.cache.counts.observed)
    # Each answer observes itself; the last of each block starts the next block (nothing)
    # or, at the very end, brings both blocks' learners to the MAP (one answer each).
    n = LONG_BLOCKS.queries_per_block
    assert np.diff(observed).tolist() == [1] * (n - 1) + [0] + [1] * (n - 1) + [2]
    assert study.learners.cache.counts.rebuilt == 2  # each block's first query, from scratch


def test_an_evicted_learner_is_rebuilt_from_the_answers(make_study):
    study = make_study(LONG_BLOCKS)
    study.learners.cache = LearnerCache(study.learners.new_learner, size=2)
    rng = np.random.default_rng(7)
    answers = {(p, b): [] for p in range(3) for b in BLOCKS}
    for _ in range(LONG_BLOCKS.queries_per_block):
        for (participant, block), given in answers.items():  # six keys share two places
            query = study.learners.next_query(block, given, participant)
            given.append(random_answer(rng, block, query))
            assert len(study.learners.cache) <= 2
    for (participant, block), given in answers.items():
        assert_same_as_replay(study, block, given, participant)
    assert study.learners.cache.counts.rebuilt > len(answers)


def test_a_cache_of_size_zero_replays_every_time(make_study):
    study = make_study(LONG_BLOCKS)
    study.learners.cache = LearnerCache(study.learners.new_learner, size=0)
    walk(study, "rich", 1, np.random.default_rng(0), 4)
    assert len(study.learners.cache) == 0 and study.learners.cache.counts.reused == 0
    with pytest.raises(ValueError, match="non-negative"):
        LearnerCache(study.learners.new_learner, size=-1)


def test_answers_that_were_not_stored_are_never_served(make_study):
    study = make_study(LONG_BLOCKS)
    rng = np.random.default_rng(3)
    answers = walk(study, "rich", 5, rng, 4)
    # The cache saw an answer that another request then failed to commit ...
    diverged = [*answers[:-1], Answer(answers[-1].query_index, 1 - answers[-1].choice, None)]
    study.learners.next_query("rich", diverged, 5)
    # ... and the stored answers, shorter or different, are replayed, not continued.
    rebuilt = study.learners.cache.counts.rebuilt
    assert_same_as_replay(study, "rich", answers, 5)
    assert_same_as_replay(study, "rich", answers[:2], 5)
    assert study.learners.cache.counts.rebuilt == rebuilt + 2


def test_a_failed_request_puts_no_learner_back(make_study):
    study = make_study(LONG_BLOCKS)
    with pytest.raises(RuntimeError), study.learners.cache.learner(1, "rich", ()) as learner:
        learner.observe(0, NO_FEATURE, query_index=0)  # changed, and then the request fails
        raise RuntimeError
    assert len(study.learners.cache) == 0
    assert_same_as_replay(study, "rich", [], 1)


def test_a_second_server_on_the_same_database_is_caught_up(make_study, tmp_path):
    db = tmp_path / "shared.db"
    first, second = make_study(LONG_BLOCKS, db=db), make_study(LONG_BLOCKS, db=db)
    rng = np.random.default_rng(11)
    tokens = [first.create_participant()[0] for _ in range(3)]
    for k in range(2 * LONG_BLOCKS.queries_per_block):
        for number, token in enumerate(tokens):
            # Each worker serves a run of answers, then the other takes over (a load balancer).
            study = first if (k // 3 + number) % 2 == 0 else second
            state = study.state(token)
            side = ["left", "right"][rng.integers(2)]
            feature = [*FEATURE_NAMES, "unknown"][rng.integers(8)]
            feature = feature if state["block"] == "rich" else None
            study.answer_query(token, state["block"], state["position"], side, feature)
    training = export_tables(first.sessions)["training"]
    assert training["answered_at"].notna().all()
    _replay_matches(make_study(LONG_BLOCKS, db=db), training)
    for study in (first, second):  # each caught up on the other's answers, without replays
        assert study.learners.cache.counts.reused > 0
    total = first.learners.cache.counts.observed + second.learners.cache.counts.observed
    assert total < len(training) * 2  # a replay per answer would observe ~n²/2 per block


def test_concurrent_requests_for_one_participant_agree_with_the_replay(make_study):
    study = make_study(LONG_BLOCKS)
    rng = np.random.default_rng(5)
    sequences = {block: walk(study, block, 0, rng, 8) for block in BLOCKS}
    requests = [
        (block, sequences[block][: int(rng.integers(0, 9))]) for block in BLOCKS for _ in range(120)
    ]
    diverged = [Answer(a.query_index, 1 - a.choice, a.feature) for a in sequences["rich"]]
    requests += [("rich", diverged[: int(rng.integers(0, 9))]) for _ in range(60)]
    expected = [
        (
            int(study.queries[study.learners.learner(b, a).select()]),
            study.learners.map_hypothesis(b, a),
        )
        for b, a in requests
    ]

    def ask(request):
        block, answers = request
        query = study.learners.next_query(block, answers, participant=1)
        return query, study.learners.map_hypothesis(block, answers, participant=1)

    with ThreadPoolExecutor(8) as pool:
        assert list(pool.map(ask, requests)) == expected


def test_concurrent_participants_on_threads_see_the_replays_queries(make_study):
    study = make_study(LONG_BLOCKS)
    rng = np.random.default_rng(2)
    choices = [(int(s), int(f)) for s, f in rng.integers(0, [2, 8], size=(16, 2))]

    def one(number):
        token, _ = study.create_participant()
        answers = iter(choices[number:] + choices[:number])

        def choose(state):
            side, feature = next(answers)
            return ["left", "right"][side], [*FEATURE_NAMES, "unknown"][feature]

        answer_training(study, token, choose)

    with ThreadPoolExecutor(6) as pool:
        list(pool.map(one, range(12)))
    training = export_tables(study.sessions)["training"]
    assert (training.groupby("participant").size() == 2 * LONG_BLOCKS.queries_per_block).all()
    _replay_matches(study, training)


def test_random_selection_is_the_replays(make_study):
    study = make_study(StudyConfig(queries_per_block=6, validation_items=3, acquisition="random"))
    rng = np.random.default_rng(1)
    for block in BLOCKS:
        walk(study, block, 3, rng, 6)


def test_the_default_study_keeps_learners(make_study):
    study = make_study(SMALL_STUDY)
    token, _ = study.create_participant()
    answer_training(study, token)
    assert len(study.learners.cache) == 2  # both blocks' learners, each after its last answer


ONLINE_BETA = StudyConfig(queries_per_block=6, validation_items=3, beta_factors=(0.5, 1, 2))


def test_a_study_that_learns_beta_online(make_study):
    """With beta_factors the blocks' learners are joint (beta, theta) learners: cached or
    replayed, they choose what an OnlineBetaLearner built by hand over the study's queries does.
    """
    from richpref.learning import BetaGrid, OnlineBetaLearner

    study = make_study(ONLINE_BETA)
    rng = np.random.default_rng(7)
    for block in BLOCKS:
        answers = walk(study, block, 0, rng, ONLINE_BETA.queries_per_block)
        assert isinstance(study.learners.learner(block, answers), OnlineBetaLearner)
        grid = BetaGrid.around(ONLINE_BETA.model(block), (0.5, 1, 2))
        by_hand = OnlineBetaLearner(
            study.domain.hypotheses, study.domain.delta_phi[study.queries], grid
        )
        position = {int(q): k for k, q in enumerate(study.queries)}
        for answer in answers:
            feature = None if answer.feature in (None, NO_FEATURE) else answer.feature
            by_hand.observe(answer.choice, feature, query_index=position[answer.query_index])
        assert study.learners.next_query(block, answers, 0) == int(study.queries[by_hand.select()])
        assert study.learners.map_hypothesis(block, answers, 0) == int(
            np.argmax(by_hand.probabilities)
        )
    # the block model's own scorer is shared with its grid
    assert study.learners.scorers["rich"] in study.learners.grid_scorers["rich"]


def test_beta_factors_in_the_study_config():
    text = ONLINE_BETA.to_json()
    assert StudyConfig.from_json(text) == ONLINE_BETA
    assert ONLINE_BETA.beta_factors == (0.5, 1.0, 2.0)
    assert "beta_factors" not in StudyConfig().to_json()  # databases made before still match
    assert StudyConfig().beta_grid("rich") is None
    with pytest.raises(ValueError, match=r"beta_factors .*factors must be positive"):
        StudyConfig(beta_factors=(0.0, 1.0))
