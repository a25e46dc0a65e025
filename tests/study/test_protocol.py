"""The study's protocol as a file: its schema, its digest, each consent, and withdrawal."""

import dataclasses
import tomllib

import pytest
from fastapi.testclient import TestClient
from tests.conftest import one_line_error
from tests.study.test_service import answer_training
from typer.testing import CliRunner

from richpref.cli import app
from richpref.errors import ProtocolError
from richpref.study import analysis
from richpref.study import report as reports
from richpref.study.config import PAPER_OVERALL_ITEMS, POST_ITEMS
from richpref.study.protocol import (
    CONSENT_FIELDS,
    DEMONSTRATION,
    load_protocol,
    template_text,
)
from richpref.study.service import (
    InvalidAnswerError,
    StudyMismatchError,
    UnknownParticipantError,
    WrongItemError,
    export_tables,
)
from richpref.study.simulate import participant_for, run_participant
from richpref.study.web import create_app

runner = CliRunner(env={"COLUMNS": "200"})
ITEMS = template_text()[template_text().index("items = [") :]
"""The template's questionnaire items, to the end of the file."""


def _filled(**changes) -> str:
    """The template filled in: not a demonstration, with ``changes`` to its lines."""
    text = template_text().replace("demonstration = true\n", "")
    text = text.replace('version = "demonstration-2"', 'version = "1.0"')
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def test_the_template_is_the_demonstration_and_documents_every_field():
    assert DEMONSTRATION.demonstration and DEMONSTRATION.version == "demonstration-2"
    assert set(DEMONSTRATION.consent) == set(CONSENT_FIELDS)
    assert DEMONSTRATION.on_withdrawal == "delete" and DEMONSTRATION.investigators
    text = template_text()
    for field in (*CONSENT_FIELDS, "ethics_board", "on_withdrawal", "[[investigators]]"):
        assert field in text
    assert text.count("\n#") >= 15  # the schema is in its comments


def test_a_filled_protocol_loads(tmp_path):
    path = tmp_path / "protocol.toml"
    path.write_text(_filled())
    protocol = load_protocol(path)
    assert not protocol.demonstration and protocol.version == "1.0"
    assert protocol.consent["duration"] == "About 25 minutes."
    again = type(protocol).from_json(protocol.to_json())
    assert again == protocol and again.digest() == protocol.digest()
    other = dataclasses.replace(protocol, consent={**protocol.consent, "risks": "Some."})
    assert other.digest() != protocol.digest()  # any text changes the digest


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({'title = "Teaching a car what you want"': ""}, ["lacks", "title"]),
        ({'title = "': 'titel = "'}, ["unknown fields", "titel"]),
        ({'duration = "About 25 minutes."': 'duration = "  "'}, ["[consent].duration", "empty"]),
        ({'on_withdrawal = "delete"': 'on_withdrawal = "archive"'}, ["delete", "flag", "archive"]),
        (
            {
                "[contact]\n# Whom participants write to with questions or to withdraw after the "
                'study.\nemail = "investigator@example.org"': '[contact]\nemail = "nobody"'
            },
            ["[contact].email", "email address"],
        ),
        ({"risks = ": "risks = 3 #"}, ["[consent].risks", "non-empty text"]),
        ({"[[investigators]]": "[investigator_table]"}, ["unknown fields"]),
        ({'version = "1.0"': "version = 1.0\nx = [1,"}, ["is not TOML"]),
        ({ITEMS: "items = []\n"}, ["[questionnaire].items", "1 to 20"]),
        ({"items = [": "items = [3, "}, ["[questionnaire].items #1", "non-empty text"]),
        ({"items = [": "itemz = ["}, ["[questionnaire]", "unknown fields", "itemz"]),
        (
            {"items = [": 'items = ["I liked when I did not have to answer feature queries.", '},
            ["[questionnaire].items", "repeat"],
        ),
        ({ITEMS: "items = [" + '"x", ' * 21 + "]\n"}, ["[questionnaire].items", "1 to 20"]),
    ],
)
def test_each_mistake_is_one_line_naming_the_field(tmp_path, change, words):
    path = tmp_path / "protocol.toml"
    path.write_text(_filled(**change))
    with pytest.raises(ProtocolError) as caught:
        load_protocol(path)
    message = str(caught.value)
    assert "\n" not in message and str(path) in message
    for word in words:
        assert word in message, message


def test_the_questionnaire_is_the_papers_by_default_and_the_protocols_own(tmp_path):
    """The template asks Table 2 then Fig. 6(c); a file without the table asks Table 2, and its
    stored text (so its digest) is what it was before questionnaires were a field."""
    assert DEMONSTRATION.questionnaire == (*POST_ITEMS, *PAPER_OVERALL_ITEMS)
    assert "questionnaire" in DEMONSTRATION.to_dict()
    table = template_text().index("[questionnaire]")
    path = tmp_path / "no-questionnaire.toml"
    path.write_text(_filled()[: _filled().index("[questionnaire]")])
    assert table > 0
    plain = load_protocol(path)
    assert plain.questionnaire == POST_ITEMS and "questionnaire" not in plain.to_dict()
    assert type(plain).from_json(plain.to_json()) == plain
    own = _protocol(tmp_path, "2.0", **{"items = [": 'items = ["The car drove well.",  #'})
    assert own.questionnaire[0] == "The car drove well." and len(own.questionnaire) == 9
    assert type(own).from_json(own.to_json()) == own


def test_each_participant_rates_the_items_of_the_protocol_they_consented_to(
    make_study, study_domain, tmp_path
):
    """Served Table 2 first, then the template's eight items: each answers their own."""
    db = tmp_path / "study.db"
    path = tmp_path / "table-2.toml"
    path.write_text(_filled()[: _filled().index("[questionnaire]")])
    first = make_study(db=db, protocol=load_protocol(path))
    early, early_code = first.create_participant(simulated=False)
    answer_training(first, early)
    second = make_study(db=db, protocol=_protocol(tmp_path, "2.0"))
    late = run_participant(second, participant_for(study_domain, 1))
    state = second.state(early)
    while state["phase"] == "validation":
        state = second.answer_validation(early, state["position"], "left", [4] * 4, [4] * 4)
    assert state["phase"] == "post" and state["items"] == list(POST_ITEMS)
    with pytest.raises(InvalidAnswerError, match="a list of 5 ratings"):
        second.answer_post(early, [3] * 8)
    assert second.answer_post(early, [1, 2, 3, 4, 5])["phase"] == "done"
    post = export_tables(second.sessions)["post"].set_index("participant")
    assert list(post.columns[:8]) == [f"q{k}" for k in range(1, 9)]
    assert post.loc[early_code, "questionnaire_items"] == 5
    assert post.loc[late, "questionnaire_items"] == 8
    assert post.loc[early_code, ["q1", "q5"]].tolist() == [1, 5]
    assert post.loc[early_code, ["q6", "q7", "q8"]].isna().all()
    assert post.loc[late, [f"q{k}" for k in range(1, 9)]].notna().all()
    described = {c.column: c.meaning for c in second.codebook() if c.table == "post"}
    assert PAPER_OVERALL_ITEMS[2] in described["q8"] and POST_ITEMS[0] in described["q1"]
    result = analysis.analyze_tables(
        export_tables(second.sessions), study_domain, second.config, include_simulated=True
    )
    assert result.post["n"].tolist() == [2] * 5 + [1] * 3
    assert result.post["text"].tolist()[5:] == list(PAPER_OVERALL_ITEMS)


def test_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(ProtocolError, match="cannot read the protocol"):
        load_protocol(tmp_path / "nowhere.toml")


def _protocol(tmp_path, version="1.0", **changes):
    path = tmp_path / f"protocol-{version}.toml"
    path.write_text(_filled(**({'version = "1.0"': f'version = "{version}"'} | changes)))
    return load_protocol(path)


def test_each_participant_consents_to_the_protocol_served_and_amendments_need_a_version(
    make_study, tmp_path
):
    first = _protocol(tmp_path)
    study = make_study(db=tmp_path / "study.db", protocol=first)
    study.create_participant()
    # The same version with another text is refused: participants consented to the first.
    edited = dataclasses.replace(first, consent={**first.consent, "risks": "New risks."})
    with pytest.raises(StudyMismatchError, match=r"version '1\.0' with another text"):
        make_study(db=tmp_path / "study.db", protocol=edited)
    amended = dataclasses.replace(edited, version="1.1")
    later_study = make_study(db=tmp_path / "study.db", protocol=amended)
    later_study.create_participant()
    tables = export_tables(study.sessions)
    people = tables["participants"]
    assert people["consent_version"].tolist() == ["1.0", "1.1"]
    assert people["consent_digest"].tolist() == [first.digest(), amended.digest()]
    stored = tables["protocols"].set_index("digest")
    assert stored.loc[first.digest(), "version"] == "1.0"
    assert type(first).from_json(stored.loc[amended.digest(), "text"]) == amended
    assert later_study.meta()["protocol"]["consent"]["risks"] == "New risks."


def test_withdrawing_deletes_everything_under_a_deleting_protocol(make_study, study_domain):
    study = make_study()  # the demonstration protocol deletes
    keep = run_participant(study, participant_for(study_domain, 0))
    token, code = study.create_participant(simulated=False)
    answer_training(study, token)  # midway: training done, validation next
    client = TestClient(create_app(study, allowed_hosts=["testserver"]))
    headers = {"X-Participant-Token": token}
    assert client.post("/api/withdraw", json={}, headers=headers).status_code == 422
    done = client.post("/api/withdraw", json={"confirm": True}, headers=headers)
    assert done.status_code == 200
    assert done.json() | {"code": None} == {
        "code": None,
        "blocks": [],
        "online": False,
        "phase": "withdrawn",
        "deleted": True,
    }
    tables = export_tables(study.sessions)
    for name in ("participants", "training", "validation", "post"):
        assert code not in set(tables[name]["participant"]), name
    assert set(tables["participants"]["participant"]) == {keep}
    assert client.get("/api/state", headers=headers).status_code == 404


def test_withdrawing_flags_the_answers_under_a_flagging_protocol(
    make_study, study_domain, tmp_path
):
    flagging = _protocol(tmp_path, **{'on_withdrawal = "delete"': 'on_withdrawal = "flag"'})
    study = make_study(protocol=flagging)
    kept = [
        run_participant(study, participant_for(study_domain, k), simulated=False) for k in (0, 1)
    ]
    token, code = study.create_participant()
    answer_training(study, token)  # midway
    state = study.withdraw(token)
    assert state["phase"] == "withdrawn" and state["deleted"] is False
    assert study.withdraw(token)["phase"] == "withdrawn"  # twice is once
    assert study.state(token)["phase"] == "withdrawn"
    for answer in (
        lambda: study.answer_validation(token, 0, "left", [4] * 4, [4] * 4),
        lambda: study.answer_post(token, [4] * 5),
    ):
        with pytest.raises(WrongItemError, match="you have withdrawn"):
            answer()
    with pytest.raises(UnknownParticipantError):
        study.withdraw("no-such-token")
    tables = export_tables(study.sessions)  # the answers stay, flagged
    assert tables["participants"].set_index("participant")["withdrawn_at"].notna()[code]
    assert (tables["training"]["participant"] == code).sum() == 2 * study.config.queries_per_block
    result = analysis.analyze_tables(tables, study.domain, study.config)
    assert result.counts["withdrawn"] == 1 and result.counts["analysed"] == 2
    assert result.sample.set_index("participant").loc[code, "excluded"] == "withdrawn"
    assert set(result.betas["participant"]) == set(kept)
    text = reports.to_markdown(result)
    assert "- 1 participant withdrawn (their answers kept flagged): excluded." in text


def test_the_protocol_command_writes_the_template_and_checks_a_file(tmp_path):
    shown = runner.invoke(app, ["study", "protocol", "--template"])
    assert shown.exit_code == 0 and tomllib.loads(shown.output)["version"] == DEMONSTRATION.version
    path = tmp_path / "protocol.toml"
    path.write_text(_filled())
    checked = runner.invoke(app, ["study", "protocol", str(path)])
    assert checked.exit_code == 0, checked.output
    assert "version '1.0'" in checked.output and "deletes the answers" in checked.output
    path.write_text(_filled(**{'on_withdrawal = "delete"': 'on_withdrawal = "keep"'}))
    one_line_error(runner.invoke(app, ["study", "protocol", str(path)]), "on_withdrawal", "keep")
