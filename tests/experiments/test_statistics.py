"""The statistics: the paper-style row-level mixed model and the honest per-run model."""

import numpy as np
import pandas as pd
import pytest

from richpref.experiments import statistics

# The paper-style columns of `analyze` on `correlated_runs(effect=0.1, seed=3)`, computed by the
# code before the per-run model was added: adding it must not move them.
PAPER_STYLE = [
    # measure, mean_a, mean_b, final_a, final_b, effect, se, F, df2, p, anova_F, anova_p
    ("p_truth", 0.045034692290803, 0.071437275732895, 0.08944947320026601, 0.11924997683439902,
     0.026402583442091003, 0.02470020531503, 1.142593426450563, 525, 0.285104989720739,
     0.205722823950011, 0.669147482043014),
    ("close_mass", 0.08987215066043301, 0.14307449734580802, 0.182238438539939,
     0.23646102308132802, 0.053202346685376004, 0.04937537541389601, 1.161022821147836, 525,
     0.281253517308142, 0.210748652733824, 0.6654482514938741),
    ("map_alignment", -0.044294498303672006, -0.070686098103617, -0.08906407734791301,
     -0.11744478327652501, -0.026391599799945, 0.024696605411917, 1.141975819623549, 525,
     0.28523521372430405, 0.204811833499831, 0.6698239838791571),
    ("regret", 0.022138988061801, 0.036412726162841004, 0.042453535387671,
     0.059833676049473004, 0.01427373810104, 0.012344580891601, 1.336973342557753, 525,
     0.247568431398825, 0.252627691538831, 0.6365813273591),
]  # fmt: skip


def correlated_runs(
    truths=6, runs=4, steps=11, effect=0.0, run_sd=0.3, noise_sd=0.02, truth_sd=0.2, seed=0
):
    """Two arms whose every run's curve is a run offset plus a small noise: rows of a run agree.

    Arm ``rich`` is ``effect`` above arm ``comparison``; the other measures are noisy linear
    copies of ``p_truth``.
    """
    rng = np.random.default_rng(seed)
    truth_offset = rng.normal(0, truth_sd, truths)
    frames = []
    for a, arm in enumerate(("comparison", "rich")):
        t = np.repeat(np.arange(truths), runs)
        s = np.tile(np.arange(runs), truths)
        offset = truth_offset[t] + rng.normal(0, run_sd, truths * runs) + a * effect
        curve = (
            offset[:, None]
            + 0.01 * np.arange(steps)[None, :]
            + rng.normal(0, noise_sd, (truths * runs, steps))
        )
        frames.append(
            pd.DataFrame(
                {
                    "preset": "noisy",
                    "arm": arm,
                    "truth": np.repeat(t, steps),
                    "seed": np.repeat(s, steps),
                    "step": np.tile(np.arange(steps), truths * runs),
                    "p_truth": curve.ravel(),
                }
            )
        )
    out = pd.concat(frames, ignore_index=True)
    for measure, scale in (("close_mass", 2.0), ("map_alignment", -1.0), ("regret", 0.5)):
        out[measure] = out["p_truth"] * scale + rng.normal(0, 0.01, len(out))
    return out


def test_paper_style_columns_are_unchanged():
    stats = statistics.analyze(correlated_runs(effect=0.1, seed=3))
    columns = [
        "measure", "mean_a", "mean_b", "final_a", "final_b", "effect", "se", "F", "df2", "p",
        "anova_F", "anova_p",
    ]  # fmt: skip
    expected = pd.DataFrame(PAPER_STYLE, columns=columns)
    pd.testing.assert_frame_equal(
        stats[columns], expected, check_dtype=False, check_exact=False, rtol=1e-9
    )
    assert (stats.n == 528).all() and (stats.df1 == 1).all() and (stats.anova_df2 == 5).all()
    assert (stats.runs == 48).all() and (stats.df_runs == 46).all()


def test_run_level_test_holds_its_size_where_the_row_level_one_does_not():
    repetitions = 40
    row_hits = run_hits = 0
    for repetition in range(repetitions):
        table = correlated_runs(seed=100 + repetition)  # the arms do not differ
        row_hits += statistics.mixed_model(table, "p_truth", "comparison", "rich")["p"] < 0.05
        run_hits += statistics.run_model(table, "p_truth", "comparison", "rich")["p_runs"] < 0.05
    assert row_hits / repetitions > 0.4  # the paper-style F is wrongly significant
    assert run_hits / repetitions <= 0.125  # about 5 %


def test_run_level_test_detects_a_real_effect():
    table = correlated_runs(effect=0.5, seed=7)
    result = statistics.run_model(table, "p_truth", "comparison", "rich")
    row_level = statistics.mixed_model(table, "p_truth", "comparison", "rich")
    assert result["p_runs"] < 1e-3
    assert result["runs"] == 48 and result["df_runs"] == 46
    assert result["F_runs"] < row_level["F"]  # the same effect, an honest standard error
    assert result["se_runs"] > row_level["se"]


def test_run_means_has_one_row_per_run():
    table = correlated_runs(truths=3, runs=2, steps=5, seed=1)
    means = statistics.run_means(table, "regret", "comparison", "rich")
    assert len(means) == 2 * 3 * 2
    first = table[(table.arm == "rich") & (table.truth == 1) & (table.seed == 0)]
    row = means[(means.arm == "rich") & (means.truth == 1) & (means.seed == 0)]
    assert row["regret"].item() == pytest.approx(first["regret"].mean())
    assert row["treatment"].item() == 1.0


def test_constant_measure_gives_nan_not_an_error():
    table = correlated_runs(truths=3, runs=2, steps=5, seed=1).assign(regret=0.0)
    result = statistics.run_model(table, "regret", "comparison", "rich")
    assert np.isnan(result["F_runs"]) and np.isnan(result["p_runs"])


def test_markdown_names_both_tests():
    stats = statistics.analyze(correlated_runs(seed=2))
    text = statistics.to_markdown(stats)
    assert "mixed model (rows)" in text and "per-run model" in text
    assert "F(1,46)" in text and statistics.NOTE in text
    assert statistics.NOTE not in statistics.to_markdown(stats, note=False)


# ---------------------------------------------------------------- the judge's unit: the truth


def truth_interaction_runs(truths=6, seeds=25, steps=6, effect=0.0, interaction_sd=0.05, seed=0):
    """Two arms whose difference varies by truth (a truth x arm interaction, mean ``effect``).

    The seeds of one truth share its interaction draw, so they are correlated replicates of one
    truth: with 25 seeds per truth, a test that counts seeds as units sees a spurious effect
    whenever the truths' draws happen not to cancel.
    """
    rng = np.random.default_rng(seed)
    level = rng.normal(0.5, 0.1, truths)
    shift = effect + rng.normal(0, interaction_sd, truths)
    frames = []
    for a, arm in enumerate(("comparison", "rich")):
        for t in range(truths):
            runs = level[t] + a * shift[t] + rng.normal(0, 0.05, (seeds, 1))
            curve = runs + rng.normal(0, 0.01, (seeds, steps))
            frames.append(
                pd.DataFrame(
                    {
                        "preset": "noisy",
                        "arm": arm,
                        "truth": t,
                        "seed": np.repeat(np.arange(seeds), steps),
                        "step": np.tile(np.arange(steps), seeds),
                        "close_mass": curve.ravel(),
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def test_truth_level_test_holds_its_size_with_correlated_seeds():
    """No arm effect, truths disagree: the judge rejects at about alpha, the per-run model not."""
    repetitions, alpha = 200, 0.05
    judge = per_run = 0
    for repetition in range(repetitions):
        table = truth_interaction_runs(seed=1000 + repetition)
        judge += statistics.truth_test(table, "close_mass", "comparison", "rich")["p"] < alpha
        if repetition < 30:  # the mixed-model fits are slower
            fit = statistics.run_model(table, "close_mass", "comparison", "rich")
            per_run += fit["p_runs"] < alpha
    assert judge / repetitions == pytest.approx(alpha, abs=0.035)  # 200 draws: se 0.015
    assert per_run / 30 > 0.3  # seeds counted as units: wrongly significant


def test_truth_level_test_is_the_paired_test_and_the_rm_anova():
    from scipy.stats import ttest_rel

    table = truth_interaction_runs(effect=0.03, seed=4)
    result = statistics.truth_test(table, "close_mass", "comparison", "rich")
    means = table.groupby(["truth", "arm"])["close_mass"].mean().unstack()
    paired = ttest_rel(means["rich"], means["comparison"])
    assert result["p"] == pytest.approx(paired.pvalue, rel=1e-10)
    assert result["F"] == pytest.approx(paired.statistic**2, rel=1e-10)
    assert (result["unit"], result["units"], result["df"]) == ("truth", 6, 5)
    assert result["effect"] == pytest.approx((means["rich"] - means["comparison"]).mean())
    anova = statistics.rm_anova(table, "close_mass", "comparison", "rich")
    assert anova["anova_F"] == pytest.approx(result["F"], rel=1e-8)
    assert result["wins"] == int((means["rich"] > means["comparison"]).sum())
    assert result["below"] == int((means["rich"] < means["comparison"]).sum())


def test_truth_level_verdict_flips_with_a_real_effect():
    table = truth_interaction_runs(effect=0.2, seed=5)
    result = statistics.truth_test(table, "close_mass", "comparison", "rich")
    assert result["p"] < 1e-3 and result["effect"] > 0 and result["wins"] == 6
    assert result["mde"] < 0.2  # the effect is above what 6 truths can detect
    backwards = statistics.truth_test(table, "close_mass", "rich", "comparison")
    assert backwards["effect"] == pytest.approx(-result["effect"])
    assert backwards["p"] == pytest.approx(result["p"])


def test_several_domains_make_the_domain_the_unit():
    tables = [
        truth_interaction_runs(effect=e, seed=20 + k).assign(domain=k)
        for k, e in enumerate((0.1, 0.12, -0.05, 0.11, 0.09))
    ]
    table = pd.concat(tables, ignore_index=True)
    result = statistics.truth_test(table, "close_mass", "comparison", "rich")
    assert (result["unit"], result["units"], result["df"], result["truths"]) == ("domain", 5, 4, 30)
    per_domain = [
        statistics.truth_test(t, "close_mass", "comparison", "rich")["effect"] for t in tables
    ]
    assert result["effect"] == pytest.approx(np.mean(per_domain))
    assert result["wins"] == 4


def test_answer_counts_and_identical_streams():
    base = pd.DataFrame(
        {
            "preset": "skip",
            "truth": np.repeat([0, 1], 3),
            "seed": 0,
            "step": np.tile([0, 1, 2], 2),
            "query_type": "rich",
            "query": [-1, 4, 7, -1, 2, 3],
            "choice": [-1, 0, 1, -1, 1, 1],
            "feature": [-1, 2, -1, -1, -1, 0],
            "close_mass": 0.5,
        }
    )
    no_skip = base.assign(arm="no-skip", skips=0, feature=[-1, 2, 1, -1, 3, 0])
    skipping = base.assign(arm="skip-allowed", skips=[0, 0, 1, 0, 1, 1])
    table = pd.concat([no_skip, skipping], ignore_index=True)
    row = statistics.compare(table, "close_mass", "no-skip", "skip-allowed")
    assert (row.skips_a, row.answers_a, row.skips_b, row.answers_b) == (0, 4, 2, 4)
    assert not row.identical_streams
    same = pd.concat([skipping, skipping.assign(arm="copy")], ignore_index=True)
    assert statistics.identical_streams(same, "skip-allowed", "copy")
    # the same answers but another belief (a learner that updates differently): not one process
    other = skipping.assign(arm="other", close_mass=0.6)
    both = pd.concat([skipping, other], ignore_index=True)
    assert not statistics.identical_streams(both, "skip-allowed", "other")


def test_markdown_round_trip_keeps_what_the_judge_reads():
    stats = statistics.analyze(
        truth_interaction_runs(effect=0.05, seed=8).assign(
            p_truth=0.1, map_alignment=0.2, regret=0.3
        )
    )
    back = statistics.from_markdown(statistics.to_markdown(stats))
    assert len(back) == len(stats)
    row, original = back.iloc[1], stats.iloc[1]
    assert row.measure == original.measure == "close_mass"
    assert row.F_units == pytest.approx(original.F_units, abs=0.005)
    assert (row.units, row.df_units, row.wins_units) == (6, 5, original.wins_units)
    assert row.below_units == original.below_units
    assert row.p_units == pytest.approx(original.p_units, rel=1e-3)  # recomputed from F
    assert row.df2 == original.df2 and row.F == pytest.approx(original.F, abs=0.005)
    with pytest.raises(ValueError, match="no statistics table"):
        statistics.from_markdown("nothing here")


def test_one_truth_makes_the_run_the_unit():
    """The authors' single-truth design: the runs are the replicates, paired by seed."""
    from scipy.stats import ttest_rel

    table = truth_interaction_runs(truths=1, seeds=30, effect=0.02, seed=11)
    result = statistics.truth_test(table, "close_mass", "comparison", "rich")
    runs = table.groupby(["seed", "arm"])["close_mass"].mean().unstack()
    paired = ttest_rel(runs["rich"], runs["comparison"])
    assert (result["unit"], result["units"], result["df"], result["truths"]) == ("run", 30, 29, 1)
    assert result["p"] == pytest.approx(paired.pvalue, rel=1e-10)
    assert result["effect"] == pytest.approx((runs["rich"] - runs["comparison"]).mean())
    final = statistics.truth_test(table, "close_mass", "comparison", "rich", at="final")
    last = table[table.step == table.step.max()].groupby(["seed", "arm"])["close_mass"]
    last = last.mean().unstack()
    assert final["p"] == pytest.approx(ttest_rel(last["rich"], last["comparison"]).pvalue)
    # ... and the stats table says so, and reads back
    stats = statistics.analyze(table.assign(p_truth=0.1, map_alignment=0.2, regret=0.3))
    row = stats[stats.measure == "close_mass"].iloc[0]
    assert (row.unit, row.units) == ("run", 30)
    text = statistics.to_markdown(stats)
    assert "/30 runs b > a" in text
    back = statistics.from_markdown(text)
    assert back[back.measure == "close_mass"].iloc[0].unit == "run"


def test_one_truth_with_no_arm_effect_holds_its_size():
    """No effect at the truth: its runs are independent draws and the test keeps its size.

    (A truth x arm interaction is a real effect at one truth: ``interaction_sd=0``.)
    """
    repetitions, alpha = 200, 0.05
    rejected = sum(
        statistics.truth_test(
            truth_interaction_runs(truths=1, seeds=20, interaction_sd=0.0, seed=3000 + r),
            "close_mass",
            "comparison",
            "rich",
        )["p"]
        < alpha
        for r in range(repetitions)
    )
    assert rejected / repetitions == pytest.approx(alpha, abs=0.035)
