import ast
import inspect
import math
import sqlite3

import numpy as np
import pandas as pd
import pytest
from tests.learning import reference
from tests.study import perceptible_reference
from tests.study.conftest import SMALL_STUDY

from richpref.driving.world import CAR_LENGTH, CAR_WIDTH, FEATURE_NAMES
from richpref.study import (
    _credentials,
    _domains,
    _errors,
    _exports,
    _learners,
    _participants,
    _synthesis,
    answers,
    service,
)
from richpref.study.answers import PHASES
from richpref.study.config import StudyConfig
from richpref.study.protocol import DEMONSTRATION
from richpref.study.service import (
    InvalidAnswerError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
    export_tables,
    hash_password,
    verify_password,
)
from richpref.study.simulate import participant_for, run_participant

ITEMS = len(DEMONSTRATION.questionnaire)
"""The post-study items of the protocol the tests serve (Table 2's and Fig. 6(c)'s)."""


def feature_index(name) -> int:
    """-1 for no feature (comparison block, "unknown"), else the feature's index."""
    return -1 if pd.isna(name) or name == "unknown" else FEATURE_NAMES.index(name)


def answer_training(study, token, choose=lambda state: ("left", "speed")):
    """Answers every training query; returns the states seen."""
    seen = []
    state = study.state(token)
    while state["phase"] == "training":
        seen.append(state)
        side, feature = choose(state)
        feature = feature if state["block"] == "rich" else None
        state = study.answer_query(token, state["block"], state["position"], side, feature)
    return seen, state


def test_a_participant_goes_through_every_phase(make_study):
    study = make_study()
    token, code = study.create_participant()
    state = study.state(token)
    assert state["phase"] == "training" and state["position"] == 0
    assert state["code"] == code
    seen, state = answer_training(study, token)
    n = SMALL_STUDY.queries_per_block
    assert [(s["block"], s["position"]) for s in seen] == [
        (b, k) for b in state["blocks"] for k in range(n)
    ]
    assert state["phase"] == "validation" and state["total"] == SMALL_STUDY.validation_items
    phases = [seen[0]["phase"], state["phase"]]
    while state["phase"] == "validation":
        state = study.answer_validation(token, state["position"], "left", [7] * 4, [1] * 4)
    assert state["phase"] == "post"
    phases += [state["phase"], study.answer_post(token, [1, 2, 3, 4, 5, 6, 7, 1], "fine")["phase"]]
    assert phases == list(PHASES) == ["training", "validation", "post", "done"]
    tables = export_tables(study.sessions)
    assert len(tables["training"]) == 2 * n and tables["training"]["answered_at"].notna().all()
    assert len(tables["validation"]) == SMALL_STUDY.validation_items
    assert tables["post"][["q1", "q5"]].values.tolist() == [[1, 5]]
    assert tables["participants"]["completed_at"].notna().all()


def test_blocks_are_counterbalanced(make_study):
    study = make_study()
    orders = [study.state(study.create_participant()[0])["blocks"] for _ in range(4)]
    assert orders == [["comparison", "rich"], ["rich", "comparison"]] * 2


def assert_each_shown_query_maximises(study, domain, objective, *, participants, seed):
    """Brute force: random participants answer; each shown query maximises ``objective``
    (a function of the tests' reference: model, hypotheses, belief, delta_phi) under the
    belief from the block's earlier answers, among the pool queries whose drives a person can
    tell apart (computed independently of the study)."""
    visible, borderline = perceptible_reference.perceptible(
        domain, CAR_LENGTH, CAR_LENGTH, margin=1e-5
    )
    assert not borderline and study.config.queries_per_block < len(visible) < len(domain.delta_phi)
    rng = np.random.default_rng(seed)
    for _ in range(participants):
        token, _ = study.create_participant()
        answer_training(
            study,
            token,
            lambda s: (
                ["left", "right"][rng.integers(2)],
                [*FEATURE_NAMES, "unknown"][rng.integers(8)],
            ),
        )
    hyps = domain.hypotheses.tolist()
    uniform = [1.0 / len(hyps)] * len(hyps)
    training = export_tables(study.sessions)["training"]
    for (_, block), rows in training.groupby(["participant", "block"]):
        model = study.config.model(block)
        answers, asked = [], set()
        for row in rows.sort_values("position").itertuples():
            belief = [math.exp(v) for v in reference.log_posterior(model, hyps, uniform, answers)]
            scores = {
                q: objective(model, hyps, belief, domain.delta_phi[q].tolist())
                for q in visible
                if q not in asked
            }
            assert row.query_index not in asked
            assert scores[row.query_index] >= max(scores.values()) - 1e-9
            choice = 0 if row.choice == "A" else 1
            dphi = domain.delta_phi[row.query_index].tolist()
            # A skip ("unknown") updates with the comparison only (feature -1).
            answers.append((dphi, choice, feature_index(row.feature)))
            asked.add(row.query_index)


def test_every_query_is_the_volume_removal_choice_of_the_block_belief(make_study, study_domain):
    study = make_study(StudyConfig(queries_per_block=8, validation_items=3))
    assert_each_shown_query_maximises(
        study, study_domain, reference.volume_removal, participants=3, seed=3
    )


def test_sides_are_randomised_and_clicks_map_to_the_right_trajectory(make_study, study_domain):
    study = make_study(StudyConfig(queries_per_block=8, validation_items=2))
    token, _ = study.create_participant()
    seen, _ = answer_training(study, token, lambda s: ("right", "unknown"))
    training = export_tables(study.sessions)["training"]
    assert set(training["a_on_left"]) == {True, False}
    # Clicking "right" chose B when A was on the left, and A otherwise.
    expected = ["B" if left else "A" for left in training["a_on_left"]]
    assert training["choice"].tolist() == expected
    assert (training["side"] == "right").all()
    # What was drawn on the left is the trajectory recorded as being there.
    for state, row in zip(seen, training.itertuples(), strict=True):
        q = row.query_index
        sign = 1.0 if row.a_on_left else -1.0
        assert np.allclose(state["query"]["delta_phi"], sign * study_domain.delta_phi[q])
        env, (a, b) = study_domain.query_env[q], study_domain.query_pair[q]
        left = a if row.a_on_left else b
        assert np.allclose(state["query"]["left"], study.content.paths.train[env, left], atol=1e-6)


def test_resubmitting_is_idempotent_and_changing_is_refused(make_study):
    study = make_study()
    token, _ = study.create_participant()
    state = study.state(token)
    block, position = state["block"], state["position"]
    feature = None if block == "comparison" else "cars"
    after = study.answer_query(token, block, position, "left", feature)
    assert study.answer_query(token, block, position, "left", feature) == after
    with pytest.raises(WrongItemError, match="already answered differently"):
        study.answer_query(token, block, position, "right", feature)
    with pytest.raises(WrongItemError, match="no query 5"):
        study.answer_query(token, block, 5, "left", feature)
    other = "rich" if block == "comparison" else "comparison"
    with pytest.raises(WrongItemError):
        study.answer_query(token, other, 0, "left", None if other == "comparison" else "cars")
    with pytest.raises(WrongItemError, match="current item is query 1"):
        study.answer_validation(token, 0, "left", [4] * 4, [4] * 4)
    with pytest.raises(WrongItemError):
        study.answer_post(token, [4] * ITEMS)
    assert len(export_tables(study.sessions)["training"]) == 2  # nothing else was written


@pytest.mark.parametrize(
    ("block", "choice", "feature", "message"),
    [
        ("comparison", "left", "speed", "asks no feature"),
        ("rich", "left", None, "feature must be one of"),
        ("rich", "left", "colour", "feature must be one of"),
        ("rich", "up", "speed", "choice must be"),
        ("tennis", "left", None, "block must be"),
    ],
)
def test_invalid_answers_are_refused(make_study, block, choice, feature, message):
    study = make_study()
    token, _ = study.create_participant()
    before = study.state(token)
    with pytest.raises(InvalidAnswerError, match=message):
        study.answer_query(token, block, 0, choice, feature)
    assert study.state(token) == before


def test_validation_and_post_values_are_checked(make_study):
    study = make_study()
    token, _ = study.create_participant()
    _, state = answer_training(study, token)
    for bad in ([4] * 3, [4, 4, 4, 8], [4, 4, 4, 0], [4, 4, 4, 2.5], [4, 4, 4, True]):
        with pytest.raises(InvalidAnswerError):
            study.answer_validation(token, 0, "left", bad, [4] * 4)
    with pytest.raises(WrongItemError, match="current item is validation item 0"):
        study.answer_validation(token, 1, "left", [4] * 4, [4] * 4)
    while state["phase"] == "validation":
        state = study.answer_validation(token, state["position"], "right", [2] * 4, [6] * 4)
    with pytest.raises(InvalidAnswerError, match="comment"):
        study.answer_post(token, [4] * ITEMS, "x" * 5000)
    with pytest.raises(InvalidAnswerError, match=f"a list of {ITEMS} ratings"):
        study.answer_post(token, [4] * 5, "ok")  # Table 2 alone: the protocol asks more
    done = study.answer_post(token, [4] * ITEMS, "ok")
    assert study.answer_post(token, [4] * ITEMS, "ok") == done
    with pytest.raises(WrongItemError, match="already answered differently"):
        study.answer_post(token, [5] * ITEMS, "ok")


def test_validation_shows_each_blocks_map_trajectories(make_study, study_domain):
    study = make_study(StudyConfig(queries_per_block=6, validation_items=3))
    token, _ = study.create_participant()
    rng = np.random.default_rng(5)
    _, state = answer_training(
        study, token, lambda s: ("left", [*FEATURE_NAMES, "unknown"][rng.integers(8)])
    )
    tables = export_tables(study.sessions)
    training = tables["training"]
    for block in ("rich", "comparison"):
        rows = training[training.block == block].sort_values("position")
        answers = [
            (
                study_domain.delta_phi[r.query_index].tolist(),
                "AB".index(r.choice),
                feature_index(r.feature),
            )
            for r in rows.itertuples()
        ]
        hyps = study_domain.hypotheses.tolist()
        uniform = [1.0 / len(hyps)] * len(hyps)
        model = study.config.model(block)
        expected = reference.argmax_first(reference.log_posterior(model, hyps, uniform, answers))
        assert (tables["validation"][f"{block}_hypothesis"] == expected).all()
    validation = tables["validation"]
    situations = validation["situation"].tolist()
    assert len(set(situations)) == len(situations)
    # Each item's two drives were measured as shown, and are apart where any situation was
    # (independent rollouts); every training query shown was apart too.
    criterion = study.config.criterion()
    for row in validation.itertuples():
        maps = (row.comparison_hypothesis, row.rich_hypothesis)
        separation, travel = perceptible_reference.situation_measures(
            study_domain, row.situation, *maps
        )
        assert math.isclose(row.separation, separation, rel_tol=1e-4, abs_tol=1e-5)
        assert math.isclose(row.travel, travel, rel_tol=1e-4, abs_tol=1e-5)
        assert row.apart == (separation >= criterion.min_separation)
    for row in training.itertuples():
        separation, travel = perceptible_reference.training_measures(study_domain, row.query_index)
        assert math.isclose(row.separation, separation, rel_tol=1e-4, abs_tol=1e-5)
        assert row.apart
    apart = [
        s
        for s in range(study_domain.test_features.shape[1])
        if perceptible_reference.situation_measures(study_domain, s, *maps)[0]
        >= criterion.min_separation
    ]
    assert validation["apart"].all() == (len(apart) >= len(validation))
    item = state["item"]
    first = tables["validation"].iloc[0]
    left = first["left_block"]
    h = first[f"{left}_hypothesis"]
    assert np.allclose(item["left_features"], study_domain.test_features[h, first["situation"]])
    assert np.allclose(item["left"], study.content.paths.test[h, first["situation"]], atol=1e-6)
    state = study.answer_validation(token, 0, "left", [7, 7, 7, 7], [1, 2, 3, 4])
    stored = export_tables(study.sessions)["validation"].iloc[0]
    assert stored["chosen"] == left
    right = "comparison" if left == "rich" else "rich"
    assert [stored[f"{left}_q{k}"] for k in range(1, 5)] == [7, 7, 7, 7]
    assert [stored[f"{right}_q{k}"] for k in range(1, 5)] == [1, 2, 3, 4]


def test_unknown_tokens_and_isolation(make_study):
    study = make_study()
    first, _ = study.create_participant()
    second, _ = study.create_participant()
    with pytest.raises(UnknownParticipantError):
        study.state("not-a-token")
    with pytest.raises(UnknownParticipantError):
        study.state("")
    state = study.state(first)
    study.answer_query(
        first, state["block"], 0, "left", None if state["block"] == "comparison" else "speed"
    )
    # The second participant's state is untouched by the first's answer.
    assert study.state(second)["position"] == 0


def test_tokens_are_stored_hashed_and_deletion_cascades(make_study, tmp_path):
    study = make_study(db=tmp_path / "s.db")
    token, code = study.create_participant()
    other, _ = study.create_participant()
    answer_training(study, token)
    study.sessions.kw["bind"].dispose()
    raw = b"".join(p.read_bytes() for p in tmp_path.glob("s.db*"))
    assert token.encode() not in raw
    study.delete_participant(code)
    with pytest.raises(UnknownParticipantError):
        study.state(token)
    tables = export_tables(study.sessions)
    assert code not in set(tables["training"]["participant"])
    assert len(tables["participants"]) == 1 and study.state(other)["phase"] == "training"
    with sqlite3.connect(tmp_path / "s.db") as db:
        assert db.execute("select count(*) from training_queries").fetchone()[0] == 1
    with pytest.raises(UnknownParticipantError):
        study.delete_participant(code)


def test_a_database_serves_one_study(make_study, tmp_path):
    make_study(db=tmp_path / "one.db")
    with pytest.raises(StudyMismatchError, match="study config"):
        make_study(StudyConfig(queries_per_block=4, validation_items=3), db=tmp_path / "one.db")
    make_study(db=tmp_path / "one.db")  # the same settings again: fine


def test_config_must_fit_the_domain(make_study, tmp_path):
    with pytest.raises(ValueError, match="validation_items"):
        make_study(StudyConfig(validation_items=99))
    visible = len(make_study().queries)
    with pytest.raises(ValueError, match=f"queries_per_block={visible + 1} exceeds the {visible} "):
        make_study(
            StudyConfig(queries_per_block=visible + 1, validation_items=3), db=tmp_path / "other.db"
        )


def test_config_round_trips_and_validates():
    config = StudyConfig(queries_per_block=5, seed=3)
    assert StudyConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError):
        StudyConfig(queries_per_block=0)
    with pytest.raises(ValueError, match=r"comparison block.s model must ask comparison"):
        StudyConfig(models={"comparison": StudyConfig().model("rich")})
    with pytest.raises(ValueError, match="acquisition"):
        StudyConfig(acquisition="no_such_objective")
    # an objective the blocks' models cannot use is refused here, with the reason, not when
    # the first participant arrives
    with pytest.raises(ValueError, match=r"'skip_volume_removal', comparison block: .* epsilon"):
        StudyConfig(acquisition="skip_volume_removal")
    with pytest.raises(ValueError, match="not a study config"):
        StudyConfig.from_json("{}")


def test_the_config_refuses_an_unknown_block():
    config = StudyConfig()
    assert [config.model(b).query for b in ("comparison", "rich")] == ["comparison", "rich"]
    with pytest.raises(ValueError, match=r"one of \('comparison', 'rich'\), got 'both'"):
        config.model("both")


def test_meta_sends_the_world_modules_car_size(make_study):
    world = make_study().meta()["world"]
    assert (world["car_length"], world["car_width"]) == (CAR_LENGTH, CAR_WIDTH)


def _defined_names(module) -> set[str]:
    """The public names a module defines itself (not those it imports)."""
    tree = ast.parse(inspect.getsource(module))
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return {name for name in names if not name.startswith("_")}


@pytest.mark.parametrize(
    "module",
    [_credentials, _domains, _errors, _exports, _learners, _participants, _synthesis, answers],
    ids=lambda m: m.__name__,
)
def test_the_service_re_exports_every_public_name_of_its_modules(module):
    names = _defined_names(module) - {"ADMIN_PASSWORD", "PHASES"}  # internal, and answers'
    assert names <= set(service.__all__), names - set(service.__all__)
    for name in names:
        assert getattr(service, name) is getattr(module, name)


def test_the_services_errors_know_nothing_of_http():
    for error in (_errors.StudyError, InvalidAnswerError, UnknownParticipantError, WrongItemError):
        assert not hasattr(error, "status") and not hasattr(error("x"), "status")


def test_passwords_are_salted_scrypt():
    stored = hash_password("correct horse")
    assert stored.startswith("scrypt$") and "correct" not in stored
    assert verify_password("correct horse", stored)
    assert not verify_password("wrong", stored)
    assert hash_password("correct horse") != stored  # a new salt each time
    assert not verify_password("x", "garbage")
    with pytest.raises(ValueError):
        hash_password("")


def test_simulated_participants_complete_the_study(make_study):
    study = make_study()
    codes = [run_participant(study, participant_for(study.domain, k)) for k in range(3)]
    people = study.participants()
    assert people["participant"].tolist() == codes
    assert people["completed_at"].notna().all() and people["simulated"].all()
    assert (people["training_answered"] == 2 * SMALL_STUDY.queries_per_block).all()
    # The same seed gives the same answers.
    again = make_study(db=study.sessions.kw["bind"].url.database + "-2")
    run_participant(again, participant_for(again.domain, 0))
    a = export_tables(study.sessions)["training"]
    b = export_tables(again.sessions)["training"]
    columns = ["block", "position", "query_index", "choice", "feature"]
    assert a[a.participant == codes[0]][columns].reset_index(drop=True).equals(b[columns])


def test_validation_items_skip_situations_whose_drives_look_the_same(make_study, monkeypatch):
    """9 of 30 validation items once showed two drives less than a car length apart: each
    item now takes the next situation in the random order whose pair passes the criterion,
    and, with none left, the most separated one, recorded as not apart."""
    from richpref.study.answers import Apartness

    study = make_study(StudyConfig(queries_per_block=3, validation_items=3))
    content = study.content
    order = content.validation_situations(np.random.default_rng(0))
    apart_ones = set(order[1::2][:2])  # two situations pass; the others are too close

    def measured(situation, first, second):
        return Apartness(float(situation), 0.5, situation in apart_ones)

    monkeypatch.setattr(content, "situation_apartness", measured)
    token, _ = study.create_participant()
    answer_training(study, token)
    validation = export_tables(study.sessions)["validation"].sort_values("position")
    shown = validation["situation"].tolist()
    assert validation["apart"].tolist() == [True, True, False]
    assert set(shown[:2]) == apart_ones
    rest = set(range(study.domain.test_features.shape[1])) - apart_ones
    assert shown[2] == max(rest)  # the most separated of what is left
    assert validation["separation"].tolist() == [float(s) for s in shown]
