"""The training blocks as data: one declaration per kind, read everywhere else.

A third kind of block is declared here (only in this test) to show that a study runs it with
no other change: participants meet three blocks, the validation items go through the pairs
of blocks, the exports grow its columns and the analysis compares any two blocks.
"""

import numpy as np
import pytest
from tests.learning import reference
from tests.study.conftest import SMALL_STUDY

from richpref.learning import ObservationModel
from richpref.study import analysis, blocks
from richpref.study._participants import _order
from richpref.study.blocks import BLOCK_KINDS, COMPARISON, RICH, BlockKind, block_kind
from richpref.study.config import StudyConfig
from richpref.study.service import export_tables
from richpref.study.simulate import participant_for, run_participant

PAPER_CONFIG_JSON = (
    '{"acquisition": "volume_removal", "comparison_model": {"beta_c": 1.6, "beta_f": 1.0, '
    '"epsilon": null, "feature_score": "magnitude", "query": "comparison", "skip_lapse": 0.0, '
    '"skip_likelihood": false}, "min_separation": 0.09, "min_travel": 0.0, '
    '"queries_per_block": 20, "rich_model": {"beta_c": 5.65, "beta_f": 2.5, "epsilon": null, '
    '"feature_score": "magnitude", "query": "rich", "skip_lapse": 0.0, '
    '"skip_likelihood": false}, "seed": 0, "validation_items": 10}'
)
"""The default study config as every database before blocks were data stored it."""


def test_the_default_config_is_stored_as_before_blocks_were_data():
    """The stored text of the paper's config is the same as before blocks were data (its
    min_travel was then 0; the default is one car length since the travel test measures
    displacement, so a database of the old default is another config, as it should be)."""
    legacy = StudyConfig(min_travel=0.0)
    assert legacy.to_json() == PAPER_CONFIG_JSON
    assert StudyConfig.from_json(PAPER_CONFIG_JSON) == legacy
    assert StudyConfig().to_json() != PAPER_CONFIG_JSON
    assert StudyConfig().blocks == ("comparison", "rich")
    assert StudyConfig().model("rich") == RICH.model


def test_a_kind_declares_its_fields_and_questions():
    assert COMPARISON.fields == ("choice",) and not COMPARISON.asks_feature
    assert RICH.fields == ("choice", "feature") and RICH.asks_feature
    assert RICH.to_json() == {
        "name": "rich",
        "title": "Rich questions",
        "fields": ["choice", "feature"],
        "questions": {
            "choice": "Which {noun} do you prefer?",
            "feature": "Which aspect mattered most for your choice?",
        },
    }
    with pytest.raises(ValueError, match="asks 2 questions"):
        BlockKind("short", "Short", ("only one?",), RICH.model, RICH.user)
    with pytest.raises(ValueError, match="lower-case"):
        BlockKind("Rich!", "Rich", RICH.questions, RICH.model, RICH.user)
    with pytest.raises(ValueError, match="another kind of query"):
        BlockKind("mixed", "Mixed", RICH.questions, RICH.model, COMPARISON.user)
    with pytest.raises(ValueError, match="block must be one of"):
        block_kind("no_such_block")


def test_the_config_checks_its_blocks():
    with pytest.raises(ValueError, match="block must be one of"):
        StudyConfig(blocks=("comparison", "no_such_block"))
    with pytest.raises(ValueError, match="at least two different blocks"):
        StudyConfig(blocks=("rich",))
    with pytest.raises(ValueError, match="at least two different blocks"):
        StudyConfig(blocks=("rich", "rich"))
    with pytest.raises(ValueError, match="does not run"):
        StudyConfig(blocks=("comparison", "rich"), models={"other": COMPARISON.model})
    with pytest.raises(ValueError, match="rich block's model must ask rich"):
        StudyConfig(models={"rich": COMPARISON.model})
    reordered = StudyConfig(blocks=("rich", "comparison"), queries_per_block=4)
    assert '"blocks": ["rich", "comparison"]' in reordered.to_json()
    assert StudyConfig.from_json(reordered.to_json()) == reordered


def test_participants_meet_the_blocks_in_rotated_order():
    paper = ("comparison", "rich")
    assert [_order(n, paper) for n in (1, 2, 3, 4)] == [paper, paper[::-1], paper, paper[::-1]]
    three = ("a", "b", "c")
    assert [_order(n, three) for n in (1, 2, 3, 4)] == [
        ("a", "b", "c"),
        ("b", "c", "a"),
        ("c", "a", "b"),
        ("a", "b", "c"),
    ]


def _feature(name, names) -> int:
    """The reference's feature answer: SKIP for none (a comparison, "unknown")."""
    unknown = name is None or name != name or name == "unknown"
    return reference.SKIP if unknown else names.index(name)


CAUTIOUS = BlockKind(
    name="cautious",
    title="Rich questions, cautious learner",
    questions=RICH.questions,
    model=ObservationModel("rich", beta_c=1.0, beta_f=1.0),
    user=RICH.user,
)


@pytest.fixture
def third_kind(monkeypatch):
    """Declares CAUTIOUS as a third kind of block, for this test only."""
    monkeypatch.setitem(BLOCK_KINDS, CAUTIOUS.name, CAUTIOUS)
    monkeypatch.setattr(blocks, "BLOCKS", (*blocks.BLOCKS, CAUTIOUS.name))
    return CAUTIOUS


def test_a_declared_kind_runs_in_a_study_with_no_other_change(third_kind, make_study, study_domain):
    config = StudyConfig(
        queries_per_block=SMALL_STUDY.queries_per_block,
        validation_items=3,
        blocks=("comparison", "rich", "cautious"),
    )
    study = make_study(config)
    assert study.config.model("cautious") == CAUTIOUS.model
    assert [kind["name"] for kind in study.meta()["blocks"]] == list(config.blocks)
    for k in range(3):
        run_participant(study, participant_for(study_domain, k))
    tables = export_tables(study.sessions)
    orders = tables["participants"]["block_order"].tolist()
    assert orders == [
        "comparison,rich,cautious",
        "rich,cautious,comparison",
        "cautious,comparison,rich",
    ]
    training = tables["training"]
    assert (training.groupby("participant")["block"].nunique() == 3).all()
    cautious = training[training["block"] == "cautious"]
    assert len(cautious) == 3 * config.queries_per_block
    assert cautious["feature"].notna().all()  # the kind asks a feature, so every answer has one
    # Each item shows two blocks, going through the three pairs; each shows its block's MAP.
    validation = tables["validation"]
    pairs = validation.apply(lambda r: frozenset((r.left_block, r.right_block)), axis=1)
    assert set(pairs) == {
        frozenset(p)
        for p in [("comparison", "rich"), ("comparison", "cautious"), ("rich", "cautious")]
    }
    hyps = study_domain.hypotheses.tolist()
    uniform = [1.0 / len(hyps)] * len(hyps)
    for (code, block), rows in training.groupby(["participant", "block"]):
        answers = [
            (
                study_domain.delta_phi[r.query_index].tolist(),
                "AB".index(r.choice),
                _feature(r.feature, study_domain.feature_names),
            )
            for r in rows.sort_values("position").itertuples()
        ]
        model = study.config.model(block)
        expected = reference.argmax_first(reference.log_posterior(model, hyps, uniform, answers))
        shown = validation[(validation["participant"] == code)][f"{block}_hypothesis"].dropna()
        assert len(shown) > 0 and (shown == expected).all()
        rated = validation[(validation["participant"] == code) & validation[f"{block}_q1"].notna()]
        assert set(rated["left_block"]) | set(rated["right_block"]) >= {block}
    # The analysis compares any two blocks, and asks which when there are more.
    with pytest.raises(ValueError, match="pass contrast"):
        analysis.analyze_tables(tables, study_domain, study.config, include_simulated=True)
    result = analysis.analyze_tables(
        tables,
        study_domain,
        study.config,
        include_simulated=True,
        contrast=analysis.Contrast("comparison", "cautious"),
    )
    assert {"mean_cautious", "mean_comparison"} <= set(result.likert.columns)
    assert result.choice_summary["situations"] == int(
        (pairs == frozenset(("comparison", "cautious"))).sum()
    )
    assert "share_cautious" in result.choices.columns
    assert {"beta_c_cautious", "beta_f", "cautious_answers"} <= set(result.betas.columns)
    assert np.isfinite(result.betas["beta_c_comparison"]).all()
