import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from tests.learning import reference

from richpref.driving.world import FEATURE_NAMES
from richpref.learning import estimate_beta_c, estimate_beta_f
from richpref.study import analysis
from richpref.study.service import export_tables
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


def test_beta_estimates_use_the_map_of_all_answers_as_reference(make_study, study_domain):
    study = make_study()
    for k in range(3):
        run_participant(study, participant_for(study_domain, k))
    training = export_tables(study._sessions)["training"]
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
        assert (
            betas.loc[code, "beta_f"]
            == estimate_beta_f(study_domain.delta_phi[q], c, f, theta, beta_c_rich).beta
        )
        qc, cc, _ = (np.array(x) for x in zip(*answers["comparison"], strict=True))
        assert (
            betas.loc[code, "beta_c_comparison"]
            == estimate_beta_c(study_domain.delta_phi[qc], cc, theta).beta
        )
        assert betas.loc[code, "skips"] == int((f == -1).sum())


def test_the_report_and_figure_are_written(make_study, study_domain, tmp_path):
    study = make_study()
    for k in range(4):
        run_participant(study, participant_for(study_domain, k))
    result = analysis.analyze_tables(export_tables(study._sessions), study_domain, study.config)
    written = analysis.write(result, tmp_path / "out")
    names = {p.name for p in written}
    assert {"likert.csv", "betas.csv", "study.png", "study.pdf", "study_report.md"} <= names
    report = (tmp_path / "out" / "study_report.md").read_text()
    assert "repeated-measures ANOVA" in report and "| Q4 |" in report and "β" in report
    assert len(pd.read_csv(tmp_path / "out" / "betas.csv")) == 4
    empty = analysis.analyze_tables(
        export_tables(make_study(db=tmp_path / "e.db")._sessions), None, study.config
    )
    assert "No participant" in analysis.to_markdown(empty)
