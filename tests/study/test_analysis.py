import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from tests.learning import reference

from richpref.driving.world import FEATURE_NAMES
from richpref.learning import estimate_beta_c, estimate_beta_f
from richpref.study import analysis
from richpref.study import report as reports
from richpref.study.config import PAPER_OVERALL_ITEMS, POST_ITEMS
from richpref.study.protocol import DEMONSTRATION
from richpref.study.service import InvalidAnswerError, UnknownParticipantError, export_tables
from richpref.study.simulate import participant_for, run_participant


def _validation(ratings: dict, chosen: dict) -> pd.DataFrame:
    """ratings: participant -> list of (rich, comparison) per situation, same for all 4 items."""
    rows = []
    for person, pairs in ratings.items():
        for k, (rich, comparison) in enumerate(pairs):
            row = {"participant": person, "position": k, "chosen": chosen[person][k]}
            for q in range(1, 5):
                row[f"rich_q{q}"] = rich + (q % 2)
                row[f"comparison_q{q}"] = comparison
            rows.append(row)
    return pd.DataFrame(rows)


def test_the_likert_anova_is_a_paired_test_on_participant_means():
    rng = np.random.default_rng(0)
    ratings = {
        f"P{i}": [(int(rng.integers(3, 8)), int(rng.integers(1, 6))) for _ in range(4)]
        for i in range(7)
    }
    chosen = {p: ["rich"] * 4 for p in ratings}
    table = analysis.likert_anova(_validation(ratings, chosen))
    for q, row in zip(range(1, 5), table.itertuples(), strict=True):
        rich = [np.mean([r + (q % 2) for r, _ in pairs]) for pairs in ratings.values()]
        comparison = [np.mean([c for _, c in pairs]) for pairs in ratings.values()]
        t, p = stats.ttest_rel(rich, comparison)
        assert row.F == pytest.approx(t**2, rel=1e-9)
        assert row.p == pytest.approx(p, rel=1e-7)
        assert (row.df_num, row.df_den) == (1, len(ratings) - 1)
        assert row.mean_rich == pytest.approx(np.mean(rich))
        every = [r + (q % 2) for pairs in ratings.values() for r, _ in pairs]  # each rating
        assert row.std_rich == pytest.approx(np.std(every, ddof=1))  # the figure's error bar


def test_the_anova_needs_two_participants_and_some_variance():
    one = _validation({"P": [(5, 3)]}, {"P": ["rich"]})
    assert math.isnan(analysis.likert_anova(one)["F"].iloc[0])
    same = _validation({"P": [(5, 3)], "Q": [(6, 4)]}, {"P": ["rich"], "Q": ["rich"]})
    assert math.isnan(analysis.likert_anova(same)["p"].iloc[0])


def test_validation_choice_shares_and_sign_test():
    chosen = {
        "A": ["rich", "rich", "comparison"],
        "B": ["rich"] * 3,
        "C": ["comparison"] * 2 + ["rich"],
    }
    ratings = {p: [(4, 4)] * 3 for p in chosen}
    table = _validation(ratings, chosen)
    table.loc[8, "chosen"] = None  # not answered yet: ignored
    per, summary = analysis.validation_choices(table)
    assert per.set_index("participant")["share_rich"].to_dict() == pytest.approx(
        {"A": 2 / 3, "B": 1, "C": 0}
    )
    assert summary["situations"] == 8 and summary["share_rich"] == pytest.approx(5 / 8)
    assert summary["participants_preferring_rich"] == 2
    assert summary["sign_test_p"] == pytest.approx(stats.binomtest(2, 3).pvalue)
    table.loc[6, "chosen"] = "rich"  # C now ties 1:1 and drops out of the sign test
    _, summary = analysis.validation_choices(table)
    assert summary["sign_test_p"] == pytest.approx(stats.binomtest(2, 2).pvalue)


def test_post_summary():
    post = pd.DataFrame({f"q{k}": pd.array([k, k + 2, None], dtype="Int64") for k in range(1, 6)})
    summary = analysis.post_summary(post)
    assert summary["mean"].tolist() == [k + 1 for k in range(1, 6)]
    assert summary["n"].tolist() == [2] * 5
    assert summary["text"].tolist() == list(POST_ITEMS)


def test_post_summary_of_protocols_with_other_items():
    """Item k's text comes from the protocols; an unanswered extra item is left out."""
    post = pd.DataFrame(
        {f"q{k}": pd.array([4, 6 if k < 7 else None], dtype="Int64") for k in range(1, 9)}
    )
    protocols = pd.DataFrame({"text": [DEMONSTRATION.to_json()]})
    texts = analysis.questionnaire_texts(protocols)
    assert texts == list(DEMONSTRATION.questionnaire)
    summary = analysis.post_summary(post, texts)
    assert summary["item"].tolist() == [f"Q{k}" for k in range(1, 9)]
    assert summary["n"].tolist() == [2] * 6 + [1] * 2
    assert summary["text"].tolist()[5:] == list(PAPER_OVERALL_ITEMS)
    short = analysis.post_summary(post[["q1", "q2"]].assign(q9=pd.array([None, None], "Int64")))
    assert summary["text"][0] == short["text"][0] and short["item"].tolist() == ["Q1", "Q2"]


def test_beta_estimates_use_the_map_of_all_answers_as_reference(make_study, study_domain):
    study = make_study()
    for k in range(3):
        run_participant(study, participant_for(study_domain, k))
    training = export_tables(study.sessions)["training"]
    betas = analysis.beta_estimates(training, study_domain, study.config).set_index("participant")
    hyps = study_domain.hypotheses.tolist()
    uniform = [1.0 / len(hyps)] * len(hyps)
    for code, rows in training.groupby("participant"):
        answers = {}
        logs = [math.log(p) for p in uniform]
        for block in ("comparison", "rich"):
            part = rows[rows.block == block].sort_values("position")
            answers[block] = [
                (
                    r.query_index,
                    "AB".index(r.choice),
                    -1
                    if r.feature != r.feature or r.feature == "unknown"
                    else FEATURE_NAMES.index(r.feature),
                )
                for r in part.itertuples()
            ]
            model = study.config.model(block)
            post = reference.log_posterior(
                model,
                hyps,
                uniform,
                [(study_domain.delta_phi[q].tolist(), c, f) for q, c, f in answers[block]],
            )
            logs = [a + b for a, b in zip(logs, post, strict=True)]
        theta = study_domain.hypotheses[reference.argmax_first(logs)]
        q, c, f = (np.array(x) for x in zip(*answers["rich"], strict=True))
        beta_c_rich = estimate_beta_c(study_domain.delta_phi[q], c, theta).beta
        assert betas.loc[code, "beta_c_rich"] == beta_c_rich
        beta_f = estimate_beta_f(study_domain.delta_phi[q], c, f, theta, beta_c_rich)
        assert betas.loc[code, "beta_f_at_bound"] == analysis.beta_bound(beta_f)
        if (f == -1).all():  # skips only: a flat likelihood, no estimate (not grid[0])
            assert np.isnan(betas.loc[code, "beta_f"])
            assert betas.loc[code, "beta_f_at_bound"] == "unidentified"
        else:
            assert betas.loc[code, "beta_f"] == beta_f.beta
        qc, cc, _ = (np.array(x) for x in zip(*answers["comparison"], strict=True))
        beta_c = estimate_beta_c(study_domain.delta_phi[qc], cc, theta)
        assert betas.loc[code, "beta_c_comparison"] == beta_c.beta
        assert betas.loc[code, "beta_c_comparison_at_bound"] == analysis.beta_bound(beta_c)
        assert betas.loc[code, "skips"] == int((f == -1).sum())


def test_the_report_and_figure_are_written(make_study, study_domain, tmp_path):
    study = make_study()
    for k in range(4):
        run_participant(study, participant_for(study_domain, k))
    result = analysis.analyze_tables(
        export_tables(study.sessions), study_domain, study.config, include_simulated=True
    )
    written = reports.write(result, tmp_path / "out")
    names = {p.name for p in written}
    assert {"sample.csv", "likert.csv", "betas.csv", "study.png", "study.pdf"} <= names
    assert "study_report.md" in names
    report = (tmp_path / "out" / "study_report.md").read_text()
    assert "repeated-measures ANOVA" in report and "| Q4 |" in report and "β" in report
    assert len(pd.read_csv(tmp_path / "out" / "betas.csv")) == 4
    empty = analysis.analyze_tables(
        export_tables(make_study(db=tmp_path / "e.db").sessions), None, study.config
    )
    assert "No participant" in reports.to_markdown(empty)


def _take(study, participant, *, simulated=False, until=None):
    """A real (or simulated) participant, stopping at phase ``until``."""
    return run_participant(study, participant, simulated=simulated, until=until)


def test_simulated_participants_are_excluded_unless_asked_for(make_study, study_domain, tmp_path):
    study = make_study()
    real = [_take(study, participant_for(study_domain, k)) for k in range(2)]
    fake = [run_participant(study, participant_for(study_domain, k)) for k in range(2, 4)]
    tables = export_tables(study.sessions)
    flags = tables["participants"].set_index("participant")["simulated"]
    assert not flags[real].any() and flags[fake].all()  # run_participant flags its own

    default = analysis.analyze_tables(tables, study_domain, study.config)
    assert default.counts == {
        "participants": 4,
        "analysed": 2,
        "withdrawn": 0,
        "unfinished": 0,
        "simulated": 2,
        "include_simulated": False,
        "pilot": 0,
        "test": 0,
        "include_statuses": ("real",),
        "validation_items": 2 * study.config.validation_items,
        "validation_not_apart": 0,  # every item's drives pass the criterion here
        "validation_unmeasured": 0,
    }
    assert set(default.betas["participant"]) == set(default.choices["participant"]) == set(real)
    assert default.likert["participants"].tolist() == [2] * 4
    items = len(DEMONSTRATION.questionnaire)  # Table 2's and Fig. 6(c)'s
    assert default.post["n"].tolist() == [2] * items
    assert default.post["text"].tolist() == list(DEMONSTRATION.questionnaire)
    real_post = tables["post"][tables["post"]["participant"].isin(real)]
    assert default.post["mean"].tolist() == analysis.post_summary(real_post)["mean"].tolist()
    sample = default.sample.set_index("participant")
    assert sample.loc[fake, "excluded"].eq("simulated").all() and sample.loc[real, "analysed"].all()
    report = reports.to_markdown(default)
    assert report.index("## Participants") < report.index("## Validation ratings")
    assert "**2 participants analysed**: finished, none of them simulated." in report
    assert "- 2 participants simulated (finished): excluded" in report
    assert f"- Of their {2 * study.config.validation_items} answered validation items, 0 " in report

    pooled = analysis.analyze_tables(tables, study_domain, study.config, include_simulated=True)
    assert pooled.counts["analysed"] == 4 and pooled.counts["simulated"] == 2
    assert set(pooled.betas["participant"]) == set(real + fake)
    assert pooled.post["n"].tolist() == [4] * items
    assert pooled.choice_summary["situations"] == 4 * study.config.validation_items
    assert default.choice_summary["situations"] == 2 * study.config.validation_items
    report = reports.to_markdown(pooled)
    assert "**4 participants analysed**: finished, 2 of them simulated." in report
    assert "simulated (finished): included" in report and "pooled" in report


def test_pilot_and_test_participants_are_excluded_unless_asked_for(make_study, study_domain):
    """30 load-test participants once entered the analysis as real: now the lab marks its
    pilot runs and tests (``?status=`` at registration, or the admin), and they are counted
    and left out unless asked for."""
    from fastapi.testclient import TestClient

    from richpref.study.simulate import http_participant
    from richpref.study.web import create_app

    study = make_study()
    client = TestClient(create_app(study, allowed_hosts=["testserver"]))
    real = _take(study, participant_for(study_domain, 0))
    pilot = _take(study, participant_for(study_domain, 1))
    study.set_status(pilot, "pilot")  # marked afterwards, by the admin
    http_participant(client, participant_for(study_domain, 2), status="test")  # ?status=test
    tables = export_tables(study.sessions)
    status = tables["participants"].set_index("participant")["status"]
    assert status[real] == "real" and status[pilot] == "pilot"
    assert (status == "test").sum() == 1

    default = analysis.analyze_tables(tables, study_domain, study.config)
    assert default.counts["analysed"] == 1 and default.counts["pilot"] == 1
    assert default.counts["test"] == 1
    assert default.betas["participant"].tolist() == [real]
    excluded = default.sample.set_index("participant")["excluded"]
    assert excluded[pilot] == "pilot" and (excluded == "test").sum() == 1
    report = reports.to_markdown(default)
    assert "- 1 participant marked pilot (finished; the lab's pilot runs): excluded" in report
    assert "- 1 participant marked test (finished; the lab's tests): excluded" in report

    both = analysis.analyze_tables(
        tables, study_domain, study.config, include_statuses=("real", "pilot")
    )
    assert set(both.betas["participant"]) == {real, pilot}
    assert "marked pilot (finished; the lab's pilot runs): included" in reports.to_markdown(both)
    with pytest.raises(ValueError, match="unknown statuses \\['pilots'\\]"):
        analysis.analyze_tables(tables, study_domain, study.config, include_statuses=["pilots"])
    with pytest.raises(InvalidAnswerError, match="status must be one of real, pilot, test"):
        study.set_status(real, "fake")
    with pytest.raises(UnknownParticipantError):
        study.set_status("NOSUCHCODE", "pilot")
    refused = client.post("/api/participants", json={"consent": True, "status": "admin"})
    assert refused.status_code == 422


def test_unfinished_participants_are_excluded(make_study, study_domain):
    study = make_study()
    done = _take(study, participant_for(study_domain, 0))
    # Both training blocks and the validation answered, the post-study questions not.
    stopped = _take(study, participant_for(study_domain, 1), until="post")
    tables = export_tables(study.sessions)
    assert stopped in set(tables["validation"]["participant"])  # it has answers to leave out
    result = analysis.analyze_tables(tables, study_domain, study.config)
    assert result.counts["analysed"] == 1 and result.counts["unfinished"] == 1
    assert result.betas["participant"].tolist() == [done]
    assert result.choices["participant"].tolist() == [done]
    assert result.sample.set_index("participant").loc[stopped, "excluded"] == "unfinished"
    assert "- 1 participant unfinished (no completion time): excluded." in (
        reports.to_markdown(result)
    )


def test_a_study_with_nobody_left_says_so(make_study, study_domain, tmp_path):
    study = make_study()
    run_participant(study, participant_for(study_domain, 0))
    _take(study, participant_for(study_domain, 1), until="validation")
    result = analysis.analyze_tables(export_tables(study.sessions), study_domain, study.config)
    assert result.counts["analysed"] == 0 and result.betas.empty
    reports.write(result, tmp_path / "out")  # tables and an empty figure, no failure
    report = (tmp_path / "out" / "study_report.md").read_text()
    assert "No participant is left to analyse" in report
    assert "1 participant unfinished" in report and "1 participant simulated" in report
    assert "## Validation ratings" not in report


def test_error_bars_stay_on_the_likert_scale():
    post = pd.DataFrame(
        {
            f"q{k}": pd.array(ratings, dtype="Int64")
            for k, ratings in enumerate(
                [[1, 1, 1, 7], [7, 7, 7, 1], [4, 4, 4, 4], [2, 6, 4, 4], [1, None, None, None]],
                start=1,
            )
        }
    )
    summary = analysis.post_summary(post)
    low, high = summary["bar_low"].to_numpy(), summary["bar_high"].to_numpy()
    mean, sd = summary["mean"].to_numpy(), summary["sd"].to_numpy()
    assert mean[0] - sd[0] < 1 and mean[1] + sd[1] > 7  # the unclipped bars would leave 1-7
    assert low[:4] == pytest.approx([1, mean[1] - sd[1], 4, mean[3] - sd[3]])
    assert high[:4] == pytest.approx([mean[0] + sd[0], 7, 4, mean[3] + sd[3]])
    assert np.all((low[:4] >= 1) & (high[:4] <= 7))
    assert np.isnan(low[4]) and np.isnan(high[4])  # one answer: no sd, no bar
    low, high = analysis.likert_error_bars([1.5, 6.5], [3.0, 3.0])
    assert low.tolist() == [1, 3.5] and high.tolist() == [4.5, 7]


def test_beta_bounds_are_flagged_and_reported_as_bounds(make_study, study_domain):
    # The participant answers one query k times per block: against it in the comparison
    # block, for it in the rich block ("I don't know" for the feature). With a hypothesis of
    # small positive margin on it, the MAP (rich block: beta_c 5.65 > 1.6) has a positive
    # margin, so every comparison answer disagrees with theta* (beta_c -> the grid's lowest
    # value), every rich answer agrees (beta_c -> its highest) and beta_f has nothing to go on.
    margins = study_domain.hypotheses @ study_domain.delta_phi.T  # (hypotheses, queries)
    hits = np.argwhere((margins > 0) & (margins <= 0.5))
    assert len(hits), "the small domain has a query with a small positive margin"
    query = int(hits[0][1])
    study = make_study()
    code = _take(study, participant_for(study_domain, 0))
    tables = export_tables(study.sessions)
    k = 3
    tables["training"] = pd.DataFrame(
        [
            {
                "participant": code,
                "block": block,
                "position": i,
                "query_index": query,
                "choice": choice,
                "feature": None if block == "comparison" else "unknown",
            }
            for block, choice in (("comparison", "B"), ("rich", "A"))
            for i in range(k)
        ]
    )
    result = analysis.analyze_tables(tables, study_domain, study.config)
    row = result.betas.iloc[0]
    assert (row.beta_c_comparison, row.beta_c_comparison_at_bound) == (0.01, "lower")
    assert (row.beta_c_rich, row.beta_c_rich_at_bound) == (100.0, "upper")
    assert np.isnan(row.beta_f) and row.beta_f_at_bound == "unidentified"
    report = reports.to_markdown(result)
    assert f"| {code} | ≤ 0.01 | ≥ 100 | n/a | {k} |" in report
    assert "| beta_c_rich | ≥ 100.00 | 1 | 0 | 0 |" in report
    assert "| beta_c_comparison | ≤ 0.01 | 0 | 1 | 0 |" in report


def test_beta_bound_and_format():
    delta = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    theta = np.array([1.0, 0.5])
    agree = estimate_beta_c(delta, np.zeros(3, dtype=int), theta)
    disagree = estimate_beta_c(delta, np.ones(3, dtype=int), theta)
    mixed = estimate_beta_c(np.vstack([delta, delta]), np.array([0, 0, 0, 1, 1, 0]), theta)
    assert analysis.beta_bound(agree) == "upper" and agree.beta == agree.grid.max()
    assert analysis.beta_bound(disagree) == "lower" and disagree.beta == disagree.grid.min()
    assert analysis.beta_bound(mixed) == "" and 0.01 < mixed.beta < 100
    skips = estimate_beta_f(delta, np.zeros(3, dtype=int), np.full(3, -1), theta, 1.0)
    assert analysis.beta_bound(skips) == "unidentified"
    assert reports.format_beta(100.0, "upper") == "≥ 100"
    assert reports.format_beta(0.01, "lower") == "≤ 0.01"
    assert reports.format_beta(2.345, "") == "2.35"
    assert reports.format_beta(0.01, "unidentified") == "n/a"


def test_the_analysis_imports_neither_the_service_nor_the_database():
    code = (
        "import sys, richpref.study.analysis; "
        "print(sorted({'sqlalchemy', 'richpref.study.service'} & set(sys.modules)))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_the_papers_likert_test_counts_every_rating_pair():
    """Beside the judge: the paper's F(1, 175) is a paired test over every rating pair."""
    rng = np.random.default_rng(1)
    ratings = {
        f"P{i}": [(int(rng.integers(3, 8)), int(rng.integers(1, 6))) for _ in range(5)]
        for i in range(6)
    }
    table = analysis.likert_anova(_validation(ratings, {p: ["rich"] * 5 for p in ratings}))
    for q, row in zip(range(1, 5), table.itertuples(), strict=True):
        rich = [r + (q % 2) for pairs in ratings.values() for r, _ in pairs]
        comparison = [c for pairs in ratings.values() for _, c in pairs]
        t, p = stats.ttest_rel(rich, comparison)
        assert row.F_ratings == pytest.approx(t**2, rel=1e-9)
        assert row.p_ratings == pytest.approx(p, rel=1e-7)
        assert row.df_ratings == 6 * 5 - 1
    one = analysis.likert_anova(_validation({"P": [(5, 3)]}, {"P": ["rich"]}))
    assert math.isnan(one["F_ratings"].iloc[0])
