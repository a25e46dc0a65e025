import numpy as np
import pandas as pd
import pytest
from tests.experiments.conftest import TINY_SCALE

from richpref.experiments import diagnostics
from richpref.experiments.runner import execute, make_tasks
from richpref.learning import Learner, metrics, objective_anatomy


def test_replayed_maps_give_the_stored_regret(small_artifact, noisy_preset):
    domain, directory = small_artifact
    tasks = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=4)
    table = pd.concat([execute(t).measures for t in tasks])
    for arm in noisy_preset.arms:
        maps = diagnostics.final_maps(table[table.arm == arm.name], arm, domain)
        probs = np.eye(domain.hypotheses.shape[0])[maps["map"]]
        truths = maps["truth"].to_numpy()
        recomputed = metrics.regret(
            probs, domain.test_features, domain.hypotheses[truths], domain.test_features[truths]
        )
        np.testing.assert_allclose(recomputed, maps["regret"], rtol=0, atol=1e-12)
    diagnosis = diagnostics.regret_by_feature(table, list(noisy_preset.arms), domain)
    assert len(diagnosis) == 7 * len(noisy_preset.arms)
    assert diagnosis["sign_error"].between(0, 1).all()
    for _, rows in diagnosis.groupby("arm"):
        # The contributions add up to the unclipped regret, which the clip can only raise.
        assert rows["contribution"].sum() <= rows["regret"].iloc[0] + 1e-12
    assert "| speed |" in diagnostics.to_markdown(diagnosis)
    profile = diagnostics.asked_profile(table, domain)
    assert list(profile.index) == [*sorted(set(table.arm)), "(pool)"]
    rich = table[(table.arm == noisy_preset.arms[1].name) & (table.step > 0)]
    expected = np.abs(domain.delta_phi[rich["query"].to_numpy()]).mean(axis=0)
    np.testing.assert_allclose(profile.loc[noisy_preset.arms[1].name].iloc[:7], expected)
    assert profile.loc["(pool)", "distinct"] == domain.delta_phi.shape[0]
    assert "| (pool) |" in diagnostics.profile_markdown(profile)


def test_replay_matches_a_learner_fed_the_same_answers(small_artifact, noisy_preset):
    domain, directory = small_artifact
    arm = noisy_preset.arms[1]
    task = next(t for t in make_tasks(noisy_preset, TINY_SCALE, domain, directory) if t.arm == arm)
    table = execute(task).measures
    maps = diagnostics.final_maps(table, arm, domain)
    for (truth, seed), run in table[table.step > 0].groupby(["truth", "seed"]):
        learner = Learner(domain.hypotheses, domain.delta_phi, arm.learner)
        for row in run.sort_values("step").itertuples():
            feature = None if row.feature < 0 else row.feature
            learner.observe(row.choice, feature, query_index=row.query)
        expected = int(np.argmax(learner.probabilities))
        assert maps.set_index(["truth", "seed"]).loc[(truth, seed), "map"] == expected


def test_anatomy_scores_each_query_under_the_belief_it_was_asked_with(small_artifact, noisy_preset):
    domain, directory = small_artifact
    tasks = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=4)
    table = pd.concat([execute(t).measures for t in tasks])
    anatomy = diagnostics.objective_anatomy(table, list(noisy_preset.arms), domain)
    assert list(anatomy.index) == [arm.name for arm in noisy_preset.arms]
    for arm in noisy_preset.arms:
        parts = []
        runs = table[(table.arm == arm.name) & (table.step > 0)].groupby(["truth", "seed"])
        for _, run in runs:
            learner = Learner(domain.hypotheses, domain.delta_phi, arm.learner)
            for row in run.sort_values("step").itertuples():
                every = objective_anatomy(
                    arm.learner, domain.hypotheses, domain.delta_phi, learner.probabilities
                )
                parts.append([every.noise[row.query], every.disagreement[row.query]])
                parts[-1].append(every.information[row.query])
                feature = None if row.feature < 0 else row.feature
                learner.observe(row.choice, feature, query_index=row.query)
        noise, disagreement, information = np.mean(parts, axis=0)
        row = anatomy.loc[arm.name]
        np.testing.assert_allclose(
            [row.noise, row.disagreement, row.information],
            [noise, disagreement, information],
            rtol=0,
            atol=1e-12,
        )
        assert row.volume_removal == pytest.approx(noise + disagreement, abs=1e-12)
    assert "| rich |" in diagnostics.anatomy_markdown(anatomy)


def test_the_anatomy_keeps_the_lowest_seeds_of_every_truth():
    table = pd.DataFrame(
        [
            {"arm": arm, "truth": truth, "seed": seed, "step": step}
            for arm in ("a", "b")
            for truth in range(4)
            for seed in range(10, 16)
            for step in range(3)
        ]
    )
    kept = diagnostics.anatomy_runs(table, max_runs=8)  # 8 runs over 4 truths: 2 seeds each
    runs = kept.groupby(["arm", "truth"])["seed"].unique()
    assert all(sorted(seeds) == [10, 11] for seeds in runs)
    assert len(kept) == 2 * 4 * 2 * 3  # every step of the kept runs
    assert diagnostics.anatomy_runs(table, max_runs=1000).equals(table)


def test_regret_clip_counts_negative_losses_by_brute_force(small_domain):
    domain = small_domain
    clip = diagnostics.regret_clip(domain)
    losses = []
    for t in domain.truths:
        theta = domain.hypotheses[t]
        for h in range(domain.hypotheses.shape[0]):
            for s in range(domain.test_features.shape[1]):
                own = float(theta @ domain.test_features[t, s])
                losses.append(own - float(theta @ domain.test_features[h, s]))
    losses = np.array(losses)
    assert clip["triples"] == losses.size
    assert clip["clipped"] == pytest.approx(np.mean(losses < 0))
    assert clip["mean_loss"] == pytest.approx(losses.mean())
    assert clip["clipped"] == 0.0  # best_known: every truth's trajectory is its best known
    # A table without the repair: swap a truth's trajectories for another hypothesis' worst.
    import dataclasses

    t = int(domain.truths[0])
    features = domain.test_features.copy()
    worst = np.argmin(np.einsum("d,hsd->hs", domain.hypotheses[t], features), axis=0)
    features[t] = features[worst, np.arange(features.shape[1])]
    broken = diagnostics.regret_clip(dataclasses.replace(domain, test_features=features), [t])
    assert broken["clipped"] > 0 and broken["min_loss"] < 0


def test_effective_features_counts_the_features_a_query_spans():
    from richpref.experiments.diagnostics import effective_features

    rows = np.array([[0.0, 2.0, 0.0], [1.0, 1.0, 1.0], [1.0, -1.0, 0.0], [0.0, 0.0, 0.0]])
    got = effective_features(rows)
    np.testing.assert_allclose(got[:3], [1.0, 3.0, 2.0])
    assert np.isnan(got[3])
    rng = np.random.default_rng(0)
    many = effective_features(rng.normal(size=(100, 7)))
    assert ((many >= 1.0) & (many <= 7.0)).all()


def test_query_shape_reads_each_asked_query(small_artifact, noisy_preset):
    from richpref.experiments.diagnostics import query_shape

    domain, directory = small_artifact
    tasks = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=4)
    table = pd.concat([execute(t).measures for t in tasks])
    shaped = query_shape(table, domain)
    assert len(shaped) == (table.step > 0).sum()
    asked = domain.delta_phi[shaped["query"].to_numpy()]
    np.testing.assert_allclose(shaped["query_norm"], np.linalg.norm(asked, axis=1))
    assert ((shaped["query_features"] >= 1) & (shaped["query_features"] <= asked.shape[1])).all()
