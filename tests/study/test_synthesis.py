"""A study that asks synthesised queries: stored whole, shown as drawn, replayed exactly."""

import json
import math

import numpy as np
import pytest
from sqlalchemy import select
from tests.learning import reference
from tests.study.conftest import SMALL_STUDY
from tests.study.test_service import answer_training

from richpref.driving.perceptibility import visibility
from richpref.driving.synthesis import SynthesisConfig, SynthesizedQuery
from richpref.driving.world import FEATURE_NAMES
from richpref.learning import estimate_beta_c
from richpref.study import analysis
from richpref.study.answers import BLOCKS, Answer
from richpref.study.config import StudyConfig
from richpref.study.models import TrainingQuery
from richpref.study.service import (
    LearnerCache,
    Study,
    SynthesisBelief,
    export_tables,
    synthesis_seed,
)
from richpref.study.simulate import participant_for, run_participant

FAST = SynthesisConfig(steps=5, pool_starts=2, random_starts=2)
SYNTHESIS = StudyConfig(queries_per_block=4, validation_items=3, synthesis=FAST)


def random_choices(seed):
    rng = np.random.default_rng(seed)
    return lambda state: (
        ["left", "right"][rng.integers(2)],
        [*FEATURE_NAMES, "unknown"][rng.integers(8)],
    )


def rows_of(study) -> list[TrainingQuery]:
    with study.sessions() as session:
        return list(
            session.scalars(
                select(TrainingQuery).order_by(TrainingQuery.participant_id, TrainingQuery.id)
            )
        )


def block_answers(rows, participant, block) -> list[TrainingQuery]:
    return sorted(
        (r for r in rows if r.participant_id == participant and r.block == block),
        key=lambda r: r.position,
    )


@pytest.fixture
def synthesis_study(make_study):
    """A synthesis study with three participants through training, randomly answering."""
    study = make_study(SYNTHESIS)
    for seed in range(3):
        token, _ = study.create_participant()
        _, state = answer_training(study, token, random_choices(seed))
        assert state["phase"] == "validation"
    return study


def test_synthesised_queries_are_stored_whole_and_shown_as_drawn(synthesis_study):
    study, domain = synthesis_study, synthesis_study.domain
    rows = rows_of(study)
    assert len(rows) == 3 * 2 * SYNTHESIS.queries_per_block
    synthesised = [r for r in rows if r.synthesised is not None]
    assert synthesised, "the small domain's synthesis beats the pool at some point"
    world = domain.config.world
    for row in rows:
        assert int(row.query_index) in set(study.queries.tolist())
        payload = study.content.query_payload(row)
        left, right = np.asarray(payload["left"]), np.asarray(payload["right"])
        sign = 1.0 if row.a_on_left else -1.0
        if row.synthesised is None:
            env = domain.query_env[row.query_index]
            assert np.allclose(payload["delta_phi"], sign * domain.delta_phi[row.query_index])
        else:
            query = SynthesizedQuery.from_json(json.loads(row.synthesised))
            assert query.synthesised and query.pool_query == row.query_index
            env = query.env
            drive_a, drive_b = (left, right) if row.a_on_left else (right, left)
            # Both drives start at the stored start state and follow its controls.
            assert np.allclose(drive_a[0], query.start, atol=1e-6)
            assert np.allclose(drive_b[0], query.start, atol=1e-6)
            assert np.allclose(np.stack([drive_a, drive_b]), query.states(world), atol=1e-6)
            assert not np.allclose(drive_a, drive_b, atol=1e-3)
            assert np.allclose(payload["delta_phi"], sign * query.delta_phi, atol=1e-9)
            assert not any(np.allclose(query.delta_phi, d) for d in domain.delta_phi)
        assert payload["kind"] == str(domain.extension.train.kinds[env])
        assert np.allclose(payload["other"], study.content.paths.train_other[env], atol=1e-6)
        # Every query shown passes the study's perceptibility criterion, as drawn.
        shown = visibility(left[None], right[None])
        assert study.config.criterion().passes(shown)[0]


def _answers(rows) -> list[Answer]:
    return [Answer(r.query_index, r.choice, r.feature, r.synthesised) for r in rows]


def _same_query(computed, row) -> None:
    """``computed`` (a next_query result) is the query ``row`` shows."""
    if row.synthesised is None:
        assert computed == row.query_index
        return
    _equal(computed, SynthesizedQuery.from_json(json.loads(row.synthesised)))


def _equal(computed, stored) -> None:
    """Two next_query results are the same query (the wall time aside)."""
    if not isinstance(stored, SynthesizedQuery):
        assert computed == stored
        return
    assert isinstance(computed, SynthesizedQuery)
    for name in ("delta_phi", "controls", "start"):
        assert np.array_equal(getattr(computed, name), getattr(stored, name)), name
    assert (computed.env, computed.pool_query) == (stored.env, stored.pool_query)


def test_a_second_server_recomputes_the_same_queries_and_beliefs(synthesis_study, make_study):
    first = synthesis_study
    db = first.sessions.kw["bind"].url.database
    second = make_study(SYNTHESIS, db=db)  # another process's state: nothing cached
    second.learners.cache = LearnerCache(second.learners.new_learner, size=0)
    rows = rows_of(first)
    hyps = first.domain.hypotheses.tolist()
    uniform = [1.0 / len(hyps)] * len(hyps)
    for participant in sorted({r.participant_id for r in rows}):
        for block in BLOCKS:
            shown = block_answers(rows, participant, block)
            answers = _answers(shown)
            for k, row in enumerate(shown):
                _same_query(second.learners.next_query(block, answers[:k], participant), row)
            # The belief is eq. 2 with each answer's own delta_phi ...
            fresh = second.learners.learner(block, answers)
            assert isinstance(fresh, SynthesisBelief) and fresh.num_observed == len(answers)
            own = [
                (
                    np.asarray(json.loads(r.synthesised)["delta_phi"])
                    if r.synthesised
                    else first.domain.delta_phi[r.query_index]
                ).tolist()
                for r in shown
            ]
            expected = reference.log_posterior(
                first.config.model(block),
                hyps,
                uniform,
                [
                    (d, r.choice, -1 if r.feature is None else r.feature)
                    for d, r in zip(own, shown, strict=True)
                ],
            )
            assert np.allclose(fresh.log_belief, expected, atol=1e-9)
            # ... a pool query asked is masked, a synthesised one masks nothing ...
            pool_rows = [r.query_index for r in shown if r.synthesised is None]
            masked = first.queries[fresh.asked].tolist()
            assert sorted(masked) == sorted(pool_rows)
            # ... and the first server's cached learner is the replay, bit for bit.
            steps = first.learners.steps(answers)
            with first.learners.cache.learner(participant, block, steps) as cached:
                assert np.array_equal(cached.log_belief, fresh.log_belief)
                assert np.array_equal(cached.asked, fresh.asked)
            assert second.learners.map_hypothesis(block, answers) == int(
                np.argmax(fresh.probabilities)
            )
    assert first.learners.cache.counts.reused > 0
    assert second.learners.cache.counts.reused == 0


def test_the_cached_learner_matches_a_replay_at_every_step(make_study):
    study = make_study(SYNTHESIS)
    rng = np.random.default_rng(4)
    replayed, sequences = [], {}
    for block in BLOCKS:
        answers = []
        for _ in range(SYNTHESIS.queries_per_block):
            query = study.learners.next_query(block, answers, participant=7)
            fresh = study.learners.learner(block, answers)
            with study.learners.cache.learner(7, block, study.learners.steps(answers)) as cached:
                assert np.array_equal(cached.log_belief, fresh.log_belief)
            feature = int(rng.integers(-1, len(FEATURE_NAMES))) if block == "rich" else None
            if isinstance(query, SynthesizedQuery):
                text = json.dumps(query.to_json())
                answers.append(Answer(query.pool_query, int(rng.integers(2)), feature, text))
            else:
                answers.append(Answer(query, int(rng.integers(2)), feature))
        replayed.append(study.learners.next_query(block, answers, participant=7))
        sequences[block] = answers
    assert study.learners.cache.counts.reused > 0
    again = make_study(SYNTHESIS, db=study.sessions.kw["bind"].url.database)
    again.learners.cache = LearnerCache(again.learners.new_learner, size=0)
    for block, expected in zip(BLOCKS, replayed, strict=True):
        _equal(again.learners.next_query(block, sequences[block], participant=7), expected)


def test_the_seed_is_the_participants_block_and_position(make_study, tmp_path):
    study = make_study(SYNTHESIS)
    seeds = {
        (p, b, k): synthesis_seed(SYNTHESIS.seed, p, b, k).generate_state(2).tolist()
        for p in (1, 2)
        for b in BLOCKS
        for k in (0, 1)
    }
    assert len({tuple(s) for s in seeds.values()}) == len(seeds)
    assert synthesis_seed(0, 1, "rich", 0).generate_state(2).tolist() == seeds[(1, "rich", 0)]
    with pytest.raises(ValueError, match="needs the participant's number"):
        study.learners.next_query("rich", [])
    with pytest.raises(ValueError, match="pool queries"):
        pool_study = make_study(SMALL_STUDY, db=tmp_path / "pool.db")
        pool_study.learners.synthesise("rich", [], 1)


def test_a_pool_query_that_wins_is_stored_as_a_pool_query(make_study, monkeypatch):
    """When the pool query wins (here: every synthesised query is refused as imperceptible,
    the study's own last check), the row is a plain pool query with the pool's numbers."""
    study = make_study(SYNTHESIS)
    monkeypatch.setattr(study.content, "perceptible", lambda query: False)
    query = study.learners.synthesise("rich", [], 1)
    assert not query.synthesised and query.objective == query.pool_objective
    assert np.array_equal(query.delta_phi, study.domain.delta_phi[query.pool_query])
    assert study.learners.next_query("rich", [], 1) == query.pool_query
    token, _ = study.create_participant()
    answer_training(study, token, random_choices(0))
    rows = rows_of(study)
    assert all(r.synthesised is None for r in rows)
    asked = {b: [r.query_index for r in rows if r.block == b] for b in BLOCKS}
    assert all(len(set(q)) == len(q) for q in asked.values())  # pool queries are masked
    for row in rows:
        payload = study.content.query_payload(row)
        sign = 1.0 if row.a_on_left else -1.0
        expected = np.round(sign * study.domain.delta_phi[row.query_index], 9).tolist()
        assert payload["delta_phi"] == expected


def test_the_config_round_trips_and_refuses_what_is_not_built():
    text = SYNTHESIS.to_json()
    assert json.loads(text)["synthesis"]["steps"] == 5
    assert StudyConfig.from_json(text) == SYNTHESIS
    assert StudyConfig.from_json(text).synthesis == FAST
    plain = StudyConfig()
    assert "synthesis" not in plain.to_json()  # databases made before still match theirs
    old = json.loads(plain.to_json())
    assert StudyConfig.from_json(json.dumps(old)).to_json() == plain.to_json()
    assert StudyConfig.from_json(json.dumps(old | {"synthesis": None})) == plain
    with pytest.raises(ValueError, match=r"acquisition with scores.*'random'"):
        StudyConfig(acquisition="random", synthesis=FAST)
    with pytest.raises(ValueError, match=r"synthesis together with beta_factors .*not built"):
        StudyConfig(synthesis=FAST, beta_factors=(0.5, 1, 2))
    with pytest.raises(ValueError, match="must be a SynthesisConfig"):
        StudyConfig(synthesis={"steps": 5})
    with pytest.raises(ValueError, match="not a study config"):
        StudyConfig.from_json(json.dumps(old | {"synthesis": {"no_such_setting": 1}}))
    with pytest.raises(ValueError, match="steps must be"):
        StudyConfig.from_json(json.dumps(old | {"synthesis": {"steps": -1}}))


def test_a_database_of_a_pool_study_refuses_synthesis(make_study, tmp_path):
    make_study(StudyConfig(queries_per_block=3, validation_items=3), db=tmp_path / "pool.db")
    with pytest.raises(Exception, match="another study config"):
        make_study(
            StudyConfig(queries_per_block=3, validation_items=3, synthesis=FAST),
            db=tmp_path / "pool.db",
        )


def test_the_analysis_uses_each_answers_own_delta_phi(make_study, study_domain):
    study = make_study(SYNTHESIS)
    for k in range(3):
        run_participant(study, participant_for(study_domain, k))
    tables = export_tables(study.sessions)
    training = tables["training"]
    assert training["synthesised"].notna().any()
    result = analysis.analyze_tables(tables, study_domain, study.config, include_simulated=True)
    assert len(result.betas) == 3
    hyps = study_domain.hypotheses.tolist()
    uniform = [1.0 / len(hyps)] * len(hyps)
    betas = result.betas.set_index("participant")
    for code, rows in training.groupby("participant"):
        logs, own = [math.log(p) for p in uniform], {}
        for block in BLOCKS:
            part = rows[rows.block == block].sort_values("position")
            own[block] = [
                (
                    json.loads(r.synthesised)["delta_phi"]
                    if isinstance(r.synthesised, str)
                    else study_domain.delta_phi[r.query_index].tolist(),
                    "AB".index(r.choice),
                    -1
                    if not isinstance(r.feature, str) or r.feature == "unknown"
                    else FEATURE_NAMES.index(r.feature),
                )
                for r in part.itertuples()
            ]
            post = reference.log_posterior(study.config.model(block), hyps, uniform, own[block])
            logs = [a + b for a, b in zip(logs, post, strict=True)]
        theta = study_domain.hypotheses[reference.argmax_first(logs)]
        delta, choices, _ = (np.array(x) for x in zip(*own["comparison"], strict=True))
        assert betas.loc[code, "beta_c_comparison"] == estimate_beta_c(delta, choices, theta).beta


def test_a_synthesis_study_finishes_with_validation_from_its_beliefs(make_study):
    study = make_study(SYNTHESIS)
    token, _ = study.create_participant()
    _, state = answer_training(study, token, random_choices(9))
    assert state["phase"] == "validation"
    tables = export_tables(study.sessions)
    rows = rows_of(study)
    (participant,) = {r.participant_id for r in rows}
    for block in BLOCKS:
        answers = _answers(block_answers(rows, participant, block))
        expected = int(np.argmax(study.learners.learner(block, answers).probabilities))
        assert (tables["validation"][f"{block}_hypothesis"] == expected).all()
    while state["phase"] == "validation":
        state = study.answer_validation(token, state["position"], "left", [4] * 4, [4] * 4)
    assert study.answer_post(token, [4] * len(state["items"]))["phase"] == "done"


def test_resubmitting_a_synthesised_answer_is_idempotent(make_study):
    study = make_study(SYNTHESIS)
    token, _ = study.create_participant()
    state = study.state(token)
    block, feature = state["block"], None if state["block"] == "comparison" else "cars"
    after = study.answer_query(token, block, 0, "left", feature)
    before = [(r.id, r.synthesised) for r in rows_of(study)]
    assert study.answer_query(token, block, 0, "left", feature) == after
    assert [(r.id, r.synthesised) for r in rows_of(study)] == before


def test_a_study_is_made_with_its_synthesizers(study_domain, tmp_path):
    from richpref.study.db import open_database

    engine, sessions = open_database(str(tmp_path / "s.db"))
    stages = []
    study = Study(study_domain, sessions, SYNTHESIS, progress=stages.append, cached_learners=0)
    assert [s for s in stages if "synthesis" in s] == [
        f"compiling query synthesis for the {block} block" for block in BLOCKS
    ]
    assert set(study.learners.synthesizers) == set(BLOCKS)
    for block, synthesizer in study.learners.synthesizers.items():
        assert np.array_equal(synthesizer.pool, study.queries)
        assert synthesizer.model == SYNTHESIS.model(block) and synthesizer.config == FAST
    engine.dispose()
