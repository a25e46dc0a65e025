import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from richpref.experiments.executors import run_tasks
from richpref.experiments.presets import PRESETS, get_preset
from richpref.experiments.runner import MEASURES, execute, make_tasks
from richpref.experiments.storage import ResultStore

from .conftest import TINY_SCALE, fast_synthesis


@pytest.fixture(scope="module")
def tasks(small_artifact, noisy_preset):
    domain, directory = small_artifact
    return make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=3)


def test_tasks_cover_every_run_once(tasks):
    assert len(tasks) == 2 * 2  # two arms, four runs in batches of three
    runs = [
        (t.arm.name, truth, seed)
        for t in tasks
        for truth, seed in zip(t.truths, t.seeds, strict=True)
    ]
    assert len(runs) == len(set(runs)) == 2 * 2 * 2
    assert len({t.key for t in tasks}) == len(tasks)


def test_execute_gives_a_tidy_table(tasks, small_artifact):
    domain, _ = small_artifact
    result = execute(tasks[0])
    table = result.measures
    assert len(table) == len(tasks[0].truths) * (TINY_SCALE.num_queries + 1)
    for column in (*MEASURES, "arm", "query_type", "beta_c_user", "beta_c_model", "step", "truth"):
        assert column in table
    start = table[table.step == 0]
    np.testing.assert_allclose(start.p_truth, 1 / domain.hypotheses.shape[0])
    # regret clips each situation's loss at zero, so ">= 0" could not fail; what can is that
    # the clip never acts here: every (truth, hypothesis, situation) loss is >= 0 unclipped
    from richpref.experiments.diagnostics import regret_clip

    assert regret_clip(domain)["clipped"] == 0.0
    assert (start.regret > 0).any()  # the prior's MAP is not every truth's
    asked = table[table.step > 0].groupby("run")["query"].nunique()
    assert (asked == TINY_SCALE.num_queries).all()  # never re-asked
    beliefs = result.beliefs
    seed0 = sum(s == 0 for s in tasks[0].seeds)
    assert len(beliefs) == seed0 * domain.hypotheses.shape[0]
    np.testing.assert_allclose(beliefs.groupby("truth").probability.sum(), 1.0)
    assert beliefs["dot_truth"].max() == pytest.approx(1.0)


def test_a_run_does_not_depend_on_its_batch(small_artifact, noisy_preset):
    domain, directory = small_artifact
    big = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=4)[1]
    small = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=1)[4:8]
    together = execute(big).measures.drop(columns=["run", "task"])
    apart = pd.concat([execute(t).measures for t in small]).drop(columns=["run", "task"])
    key = ["truth", "seed", "step"]
    together, apart = (d.sort_values(key, ignore_index=True) for d in (together, apart))
    pd.testing.assert_frame_equal(together, apart, check_exact=False, rtol=1e-12)


@pytest.mark.slow
def test_inline_and_process_executors_agree_and_resume(tmp_path, tasks):
    inline = ResultStore(tmp_path / "inline")
    summary = run_tasks(tasks, inline, executor="inline")
    assert summary.computed == len(tasks)
    again = run_tasks(tasks, inline, executor="inline")
    assert again.computed == 0 and again.skipped == len(tasks)
    process = ResultStore(tmp_path / "process")
    run_tasks(tasks, process, executor="process", workers=2)
    pd.testing.assert_frame_equal(inline.read(), process.read())


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path, tasks):
    reference = ResultStore(tmp_path / "ref")
    run_tasks(tasks, reference, executor="inline")
    store = ResultStore(tmp_path / "interrupted")

    class Interrupt(Exception):
        pass

    def stop_after_two(done, total, rate):
        if done == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_tasks(tasks, store, executor="inline", progress=stop_after_two)
    assert sum(store.is_done(t) for t in tasks) == 2
    # A half-written shard (e.g. the machine died mid-copy) is detected and redone.
    broken = store.path(tasks[3])
    broken.parent.mkdir(parents=True, exist_ok=True)
    broken.write_bytes(b"PAR1 truncated")
    assert not store.is_done(tasks[3])
    summary = run_tasks(tasks, store, executor="inline")
    assert summary.computed == len(tasks) - 2
    pd.testing.assert_frame_equal(store.read(), reference.read())


def test_presets_are_complete():
    assert {"oracle", "noisy", "noisy_fig4", "beta_sweep", "skip"} <= set(PRESETS)
    for preset in PRESETS.values():
        assert preset.description
        for scale in ("quick", "paper"):
            assert preset.scale(scale).num_queries > 0
    sweep = get_preset("beta_sweep")
    user_betas = {arm.user.beta_f for arm in sweep.arms if arm.name.startswith("rich-betaf")}
    assert {0.0, 0.5, 1.0, 2.5, 5.0, 10.0, math.inf} <= user_betas
    assert all(arm.learner.beta_c == math.inf for arm in sweep.arms)
    skip = get_preset("skip")
    by_name = {a.name: a for a in skip.arms}
    assert by_name["skip-modeled"].acquisition == "skip_volume_removal"
    assert by_name["comparison"].learner.query == "comparison"
    assert get_preset("noisy").scale("paper").seeds_per_truth == 100
    with pytest.raises(ValueError, match="unknown preset"):
        get_preset("nope")
    with pytest.raises(ValueError, match="unknown scale"):
        get_preset("noisy").scale("huge")


@pytest.mark.slow
def test_a_failing_task_does_not_discard_the_others(tmp_path, tasks):
    import functools

    from richpref.experiments.executors import TaskFailedError

    from . import flaky

    store = ResultStore(tmp_path)
    fn = functools.partial(flaky.fail_for, key=tasks[1].key)
    with pytest.raises(TaskFailedError, match="1 of 4 tasks failed"):
        run_tasks(tasks, store, executor="process", workers=2, fn=fn)
    assert [store.is_done(t) for t in tasks] == [True, False, True, True]
    summary = run_tasks(tasks, store, executor="inline")  # the rerun does only the failed one
    assert summary.computed == 1


def test_analysis_reads_only_the_latest_tasks_of_a_preset(tmp_path, small_artifact, noisy_preset):
    from richpref.experiments.report import _current

    domain, directory = small_artifact
    store = ResultStore(tmp_path)
    old = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=4)
    new = make_tasks(noisy_preset, TINY_SCALE, domain, directory, runs_per_task=2)
    run_tasks(old + new, store, executor="inline")
    everything = store.read()
    assert len(everything) == 2 * 2 * 4 * (TINY_SCALE.num_queries + 1)  # both batchings
    store.write_manifest({"preset:noisy": {"tasks": [t.key for t in new]}})
    current = _current(everything, store.read_manifest())
    assert len(current) == len(everything) // 2
    assert set(current.task) == {t.key for t in new}
    assert not current.duplicated(["arm", "truth", "seed", "step"]).any()


def test_too_many_queries_for_the_pool_is_a_clear_error(small_artifact, noisy_preset):
    import dataclasses

    domain, directory = small_artifact
    scale = dataclasses.replace(TINY_SCALE, num_queries=domain.delta_phi.shape[0] + 1)
    with pytest.raises(ValueError, match="pool has only"):
        make_tasks(noisy_preset, scale, domain, directory)


def test_the_authors_reading_presets_and_domain():
    """Their betas, their domain, their user and objective; our presets untouched by them."""
    from richpref import authors
    from richpref.experiments.presets import Arm, domain_config
    from richpref.experiments.runner import arm_hash
    from richpref.learning import ObservationModel

    assert domain_config("paper").units == "random-controls"
    for scale in ("quick", "paper"):
        theirs, ours = domain_config(scale, "authors"), domain_config(scale)
        assert theirs.units == "authors" and theirs.delta_normalization == "clip"
        assert theirs.world.reverse_feature == "authors" and theirs.min_delta_norm == 0.2
        assert theirs.num_train_envs == ours.num_train_envs  # the same sizes
    with pytest.raises(ValueError, match="reading"):
        domain_config("quick", "theirs")
    readings = {name: preset.reading for name, preset in PRESETS.items()}
    assert {n for n, r in readings.items() if r == "authors"} == {
        "authors_oracle",
        "authors_noisy",
        "authors_beta_sweep",
        "authors_skip",
    }
    noisy = {arm.name: arm for arm in get_preset("authors_noisy").arms}
    assert noisy["comparison"].user.beta_c == authors.AUTHORS_BETA_C_COMPARISON == 2.0
    assert (noisy["rich"].user.beta_c, noisy["rich"].user.beta_f) == (5.0, 2.5)
    fig4 = {arm.name: arm for arm in get_preset("noisy_fig4").arms}  # the code's assignment
    caption = {arm.name: arm for arm in get_preset("noisy_fig4_caption").arms}
    assert (fig4["comparison"].user.beta_c, fig4["rich"].user.beta_c) == (2.0, 5.0)
    assert (caption["comparison"].user.beta_c, caption["rich"].user.beta_c) == (5.0, 2.0)
    oracle = {arm.name: arm for arm in get_preset("authors_oracle").arms}
    assert oracle["rich"].user.beta_c == math.inf and oracle["rich"].learner.beta_f == 100.0
    sweep = get_preset("authors_beta_sweep").arms
    users = [a.user.beta_f for a in sweep if a.name.startswith("rich-betaf_s=")]
    assert tuple(users) == authors.AUTHORS_SWEEP_BETA_F_USER
    assert all(a.learner.beta_c == 100.0 for a in sweep if a.name.startswith("rich-betaf"))
    skip = {arm.name: arm for arm in get_preset("authors_skip").arms}
    assert skip["skip-modeled"].acquisition == "authors_code_skip_volume_removal"
    assert skip["skip-modeled-eq10"].acquisition == "skip_volume_removal"
    assert skip["skip-allowed"].user_skip_rule == "authors-code"
    assert skip["skip-allowed"].describe()["user_skip_rule"] == "authors-code"
    # The default rule adds nothing to an arm's description, so its seeds are unchanged.
    plain = get_preset("skip").arms[1]
    assert "user_skip_rule" not in plain.describe()
    assert arm_hash(plain) == arm_hash(dataclasses.replace(plain, user_skip_rule="eq8"))
    with pytest.raises(ValueError, match="needs a user model with an epsilon"):
        Arm("x", ObservationModel("rich"), ObservationModel("rich"), user_skip_rule="authors-code")
    with pytest.raises(ValueError, match="user_skip_rule"):
        Arm("x", ObservationModel("rich"), ObservationModel("rich"), user_skip_rule="never")


def test_an_authors_code_user_never_skips_in_a_run(small_artifact):
    """The arms of authors_skip run end to end; their users' skip test never fires."""
    domain, directory = small_artifact
    preset = get_preset("authors_skip")
    tasks = make_tasks(preset, TINY_SCALE, domain, directory)
    results = pd.concat([execute(task).measures for task in tasks])
    assert set(results.arm) == {arm.name for arm in preset.arms}
    assert results.skips.max() == 0
    by_rule = (results.user_skip_rule == "authors-code").to_numpy()
    np.testing.assert_array_equal(by_rule, (results.arm != "no-skip").to_numpy())


def test_online_beta_arms_run_and_learn_beta(small_artifact):
    """beta_online runs end to end; its online arms carry their grid, the fixed ones none."""
    domain, directory = small_artifact
    preset = get_preset("beta_online")
    assert len(preset.arms) == 12  # 3 user noise levels x fixed/online x VR/IG
    assert {a.acquisition for a in preset.arms} == {"volume_removal", "information_gain"}
    tasks = make_tasks(preset, TINY_SCALE, domain, directory)
    results = pd.concat([execute(task).measures for task in tasks])
    assert set(results.arm) == {arm.name for arm in preset.arms}
    online = results.arm.str.contains("-online").to_numpy()
    assert (results.beta_factors[online] == "0.25,0.5,1,2,4").all()
    assert results.beta_factors[~online].isna().all()
    assert results[list(MEASURES)].notna().all().all()
    start = results[results.step == 0]
    np.testing.assert_allclose(start.p_truth, 1 / domain.hypotheses.shape[0])
    asked = results[results.step > 0].groupby(["arm", "run"])["query"].nunique()
    assert (asked == TINY_SCALE.num_queries).all()
    # the online arms record beta's posterior mean: the prior's at step 0, then it moves
    assert results.beta_c_learned[~online].isna().all()
    arm = next(a for a in preset.arms if a.beta_factors is not None)
    grid = arm.beta_grid()
    prior_mean = np.asarray(grid.prior) @ grid.betas
    first = results[online & (results.step == 0).to_numpy()]
    np.testing.assert_allclose(
        first[["beta_c_learned", "beta_f_learned"]], [prior_mean] * len(first)
    )
    last = results[online & (results.step == TINY_SCALE.num_queries).to_numpy()]
    assert not np.allclose(last.beta_c_learned, prior_mean[0])
    # ... and the posterior itself, one column per factor of the grid: a distribution whose
    # mean is the recorded mean
    columns = [f"beta_posterior_{f:g}x" for f in arm.beta_factors]
    posterior = results.loc[online, columns].to_numpy()
    np.testing.assert_allclose(posterior.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(first[columns], [grid.prior] * len(first), atol=1e-12)
    np.testing.assert_allclose(
        posterior @ grid.betas, results.loc[online, ["beta_c_learned", "beta_f_learned"]]
    )
    assert results.loc[~online, columns].isna().all().all()


def test_beta_factors_are_validated_and_leave_other_arms_alone():
    from richpref.experiments.presets import Arm
    from richpref.experiments.runner import arm_hash
    from richpref.learning import ObservationModel

    noisy = ObservationModel("rich", beta_c=5.0, beta_f=2.0)
    plain = Arm("x", noisy, noisy)
    assert "beta_factors" not in plain.describe() and plain.beta_grid() is None
    online = Arm("x", noisy, noisy, beta_factors=[0.5, 1, 2])
    assert online.beta_factors == (0.5, 1.0, 2.0)
    assert online.describe()["beta_factors"] == "0.5,1,2"
    assert arm_hash(online) != arm_hash(plain)
    np.testing.assert_allclose(online.beta_grid().betas[:, 0], [2.5, 5.0, 10.0])
    with pytest.raises(ValueError, match=r"arm 'x': beta_factors: .*infinite beta"):
        Arm("x", noisy, ObservationModel("rich", beta_c=math.inf, beta_f=2.0), beta_factors=(1,))
    with pytest.raises(ValueError, match="arm 'x': beta_factors: factors must be positive"):
        Arm("x", noisy, noisy, beta_factors=(0.0,))


def test_truths_off_the_grid_with_grid_and_particle_beliefs(small_artifact):
    """The off_grid preset: truths no hypothesis equals, exact and particle beliefs."""
    from richpref.experiments.runner import (
        hypothesis_signs,
        sphere_truths,
        task_truths,
        truth_test_features,
    )

    domain, directory = small_artifact
    preset = get_preset("off_grid")
    tasks = make_tasks(preset, TINY_SCALE, domain, directory)
    assert {t.truth_source for t in tasks} == {"cone"}
    grid_twin = dataclasses.replace(tasks[0], truth_source="hypotheses")
    assert grid_twin.key != tasks[0].key
    results = pd.concat([execute(task).measures for task in tasks])
    assert set(results.arm) == {arm.name for arm in preset.arms}
    assert results.p_truth.isna().all()  # no hypothesis is the truth
    assert (results.truth_source == "cone").all()
    particles = results.arm.str.endswith("particles").to_numpy()
    assert results.regret[particles].isna().all()
    assert results.regret[~particles].notna().all()
    assert results[["close_mass", "map_alignment"]].notna().all().all()
    asked = results[results.step > 0].groupby(["arm", "run"])["query"].nunique()
    assert (asked == TINY_SCALE.num_queries).all()
    # the truths: seeded, unit, none a hypothesis, with the signs every hypothesis has
    signs = hypothesis_signs(domain.hypotheses)
    truths = sphere_truths(range(TINY_SCALE.num_truths), domain.hypotheses.shape[1], signs)
    np.testing.assert_allclose(np.linalg.norm(truths, axis=1), 1.0)
    assert (truths @ domain.hypotheses.T).max() < 1 - 1e-6
    per_truth = task_truths(tasks[0], domain.hypotheses)[:: TINY_SCALE.seeds_per_truth]
    np.testing.assert_array_equal(truths, per_truth)
    fixed = signs != 0
    assert fixed.any() and np.all(np.sign(truths[:, fixed]) == signs[fixed])
    free = sphere_truths(range(50), 7)
    assert np.all((free > 0).mean(axis=0) > 0.2)  # the full sphere has both signs
    # the truths' trajectories: never beaten under their own reward by a stored one
    features = truth_test_features(domain, truths)
    own = np.einsum("rd,rsd->rs", truths, features)
    stored = np.einsum("rd,hsd->rhs", truths, domain.test_features)
    assert np.all(own[:, None, :] >= stored - 1e-12)


def test_grid_truth_measures_are_all_measures(small_artifact, noisy_preset):
    """The runner's measures for truths of the grid are exactly all_measures'."""
    from richpref.learning import all_measures
    from richpref.learning.metrics import truth_measures

    domain, _ = small_artifact
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(domain.hypotheses.shape[0]), size=3)
    truths = domain.truths[:3]
    expected = all_measures(probs, domain.hypotheses, truths, domain.test_features)
    got = truth_measures(
        probs,
        domain.hypotheses,
        domain.hypotheses[truths],
        truths,
        domain.test_features,
        domain.test_features[truths],
    )
    for name in MEASURES:
        np.testing.assert_array_equal(got[name], expected[name])


def test_particle_arms_are_validated():
    from richpref.experiments.presets import Arm, Preset, Scale
    from richpref.learning import ObservationModel

    noisy = ObservationModel("rich", beta_c=5.0, beta_f=2.0)
    assert Arm("x", noisy, noisy, num_particles=300).describe()["num_particles"] == 300
    assert "num_particles" not in Arm("x", noisy, noisy).describe()
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="num_particles must be a positive integer"):
            Arm("x", noisy, noisy, num_particles=bad)
    with pytest.raises(ValueError, match="truths must be 'hypotheses', 'sphere' or 'cone'"):
        Preset("p", "d", (Arm("x", noisy, noisy),), {"quick": Scale(1, 1)}, truths="cube")


def test_synthesis_arms_run_and_never_ask_below_the_pool(small_artifact):
    domain, directory = small_artifact
    preset = fast_synthesis(get_preset("synthesis_noisy"))
    assert len(preset.arms) == 8
    synthesising = [a for a in preset.arms if a.synthesis is not None]
    assert {a.name for a in synthesising} == {
        f"{q}{s}-synthesised" for q in ("comparison", "rich") for s in ("", "-information_gain")
    }
    rich = next(a for a in synthesising if a.name == "rich-information_gain-synthesised")
    scale = dataclasses.replace(TINY_SCALE, num_queries=3)
    (task,) = make_tasks(dataclasses.replace(preset, arms=(rich,)), scale, domain, directory)
    table = execute(task).measures
    assert (table.queries == "synthesised").all()
    asked = table[table.step > 0]
    assert (asked.objective >= asked.pool_objective).all()
    assert set(asked.synthesised) <= {0.0, 1.0} and asked.synthesised.mean() > 0
    assert ((asked["query"] == -1) == (asked.synthesised == 1)).all()
    assert (asked.synthesis_seconds > 0).all()
    assert table[table.step == 0][["objective", "synthesised"]].isna().all().all()
    assert table[list(MEASURES)].notna().all().all()
    # a run does not depend on its batch, and the same seeds give the same numbers
    apart = make_tasks(
        dataclasses.replace(preset, arms=(rich,)), scale, domain, directory, runs_per_task=1
    )
    alone = pd.concat([execute(t).measures for t in apart])
    columns = ["truth", "seed", "step", *MEASURES, "objective", "query", "choice", "feature"]
    key = ["truth", "seed", "step"]
    together, alone = (d[columns].sort_values(key, ignore_index=True) for d in (table, alone))
    pd.testing.assert_frame_equal(together, alone, check_exact=False, rtol=1e-12)


def test_synthesis_arms_are_validated_and_leave_other_arms_alone(small_domain):
    from richpref.driving.synthesis import SynthesisConfig
    from richpref.experiments.presets import Arm
    from richpref.experiments.runner import Task, arm_hash
    from richpref.learning import ObservationModel
    from richpref.toy import make_toy_domain

    noisy = ObservationModel("rich", beta_c=5.0, beta_f=2.0)
    plain, synth = Arm("x", noisy, noisy), Arm("x", noisy, noisy, synthesis=SynthesisConfig())
    assert "queries" not in plain.describe() and synth.describe()["queries"] == "synthesised"
    assert arm_hash(plain) != arm_hash(synth)
    assert arm_hash(synth) != arm_hash(Arm("x", noisy, noisy, synthesis=SynthesisConfig(steps=10)))
    with pytest.raises(ValueError, match="random selection has nothing"):
        Arm("x", noisy, noisy, "random", synthesis=SynthesisConfig())
    with pytest.raises(ValueError, match="not built"):
        Arm("x", noisy, noisy, num_particles=10, synthesis=SynthesisConfig())
    with pytest.raises(TypeError, match="SynthesisConfig"):
        Arm("x", noisy, noisy, synthesis={"steps": 3})
    toy = make_toy_domain()
    task = Task("p", synth, (int(toy.truths[0]),), (0,), 2, "unused", "h")
    with pytest.raises(ValueError, match="driving simulator"):
        execute(task, domain=toy)


def test_skips_count_every_asked_query_synthesised_or_not(small_artifact):
    # A synthesised query's index is -1 (it is not in the pool); its skips count all the same.
    from richpref.driving.synthesis import SynthesisConfig
    from richpref.experiments.presets import Arm
    from richpref.experiments.runner import Task, _table
    from richpref.learning import ObservationModel

    domain, _ = small_artifact
    rich = ObservationModel("rich", beta_c=5.0, beta_f=2.0)
    arm = Arm("x", rich, rich, synthesis=SynthesisConfig())
    task = Task("p", arm, (int(domain.truths[0]),), (0,), 3, "a", "h")
    queries = np.array([[-1], [-1], [5], [-1]])
    features = np.array([[-1], [-1], [-1], [2]])
    table = _table(task, domain, {}, queries, np.zeros_like(queries), features)
    assert table.skips.tolist() == [0, 1, 2, 2]


def test_a_preset_on_several_domain_draws(small_artifact, tmp_path, monkeypatch):
    """Scale.domains builds a domain per draw (seeds 0, 1, ...), each run on its own truths."""
    from tests.conftest import SMALL

    from richpref.experiments import presets, simulate, statistics
    from richpref.experiments.storage import ResultStore

    domain, directory = small_artifact
    base = presets.get_preset("noisy_domains")
    preset = dataclasses.replace(
        base, scales={"quick": presets.Scale(3, 1, 3, domains=2)}, arms=base.arms[:2]
    )
    monkeypatch.setitem(presets.PRESETS, preset.name, preset)
    artifacts = tmp_path / "artifacts"
    artifacts.mkdir()
    (artifacts / directory.name).symlink_to(directory)  # draw 0 is the shared small domain
    results, _ = simulate.simulate(
        preset.name, "quick", tmp_path / "out", domain=SMALL, artifacts=artifacts, executor="inline"
    )
    assert sorted(results["domain"].unique()) == [0, 1]
    assert len({t for t in results["task"]}) == 4  # 2 arms x 2 draws
    manifest = ResultStore(tmp_path / "out").read_manifest()[f"preset:{preset.name}"]
    assert manifest["domains"] == 2 and len(set(manifest["domain_hashes"])) == 2
    # draw 0 is the scale's domain itself: its runs equal the single-domain ones
    single = dataclasses.replace(preset, scales={"quick": presets.Scale(3, 1, 3)})
    ones = [
        execute(t).measures for t in make_tasks(single, single.scale("quick"), domain, directory)
    ]
    first = pd.concat(ones).sort_values(["arm", "truth", "step"]).reset_index(drop=True)
    draw0 = results[results.domain == 0].sort_values(["arm", "truth", "step"])
    np.testing.assert_array_equal(draw0["p_truth"].to_numpy(), first["p_truth"].to_numpy())
    # the judge's unit becomes the draw; the truths stay distinct across draws
    units = statistics.with_truth_units(results)
    assert units["truth"].nunique() == 6
    test = statistics.truth_test(results, "close_mass", "comparison", "rich")
    assert (test["unit"], test["units"], test["truths"]) == ("domain", 2, 6)
    with pytest.raises(ValueError, match="runs on 2 domain draws"):
        simulate.simulate(preset.name, "quick", tmp_path / "x", artifact_path=directory)


def test_scale_is_validated():
    from richpref.experiments.presets import Scale

    with pytest.raises(ValueError, match=r"Scale\.domains must be a positive integer"):
        Scale(2, 1, 3, domains=0)
    with pytest.raises(ValueError, match=r"Scale\.num_truths"):
        Scale(0, 1)


def test_nearest_hypotheses_is_the_largest_cosine():
    from richpref.experiments.runner import nearest_hypotheses

    rng = np.random.default_rng(0)
    hypotheses = rng.normal(size=(50, 4))
    hypotheses /= np.linalg.norm(hypotheses, axis=1, keepdims=True)
    weights = np.vstack([3.0 * hypotheses[17], rng.normal(size=(3, 4))])
    indices, cosines = nearest_hypotheses(hypotheses, weights)
    assert indices[0] == 17 and cosines[0] == pytest.approx(1.0)
    for k, w in enumerate(weights):  # brute force: every hypothesis' cosine
        best = max(range(50), key=lambda h: hypotheses[h] @ w / np.linalg.norm(w))
        assert indices[k] == best
        assert cosines[k] == pytest.approx(hypotheses[best] @ w / np.linalg.norm(w))
    with pytest.raises(ValueError, match="have 3 entries"):
        nearest_hypotheses(hypotheses, np.ones((1, 3)))
    with pytest.raises(ValueError, match="all zero"):
        nearest_hypotheses(hypotheses, np.zeros((1, 4)))


def test_a_truth_given_by_its_weights_runs_at_the_nearest_hypothesis(small_artifact):
    """skip_factorial_704's design: one given truth, its runs at the nearest hypothesis."""
    from richpref.experiments.presets import AUTHORS_TRUTH_704, Scale

    domain, directory = small_artifact
    preset = get_preset("skip_factorial_704")
    assert preset.truth_weights == (AUTHORS_TRUTH_704,)
    weights = np.asarray(AUTHORS_TRUTH_704)
    expected = int(np.argmax(domain.hypotheses @ (weights / np.linalg.norm(weights))))
    scale = Scale(1, 2, 3)
    tasks = make_tasks(preset, scale, domain, directory)
    assert len(tasks) == len(preset.arms)
    assert {t.truths for t in tasks} == {(expected, expected)}
    table = execute(tasks[0]).measures
    assert set(table.truth) == {expected}
    rank = list(domain.truths).index(expected) if expected in domain.truths else -1
    assert set(table.truth_rank) == {rank}
    start = table[table.step == 0]
    np.testing.assert_allclose(start.p_truth, 1 / domain.hypotheses.shape[0])


def test_a_preset_with_given_truths_is_checked():
    from richpref.experiments.presets import Preset, Scale

    arms = get_preset("oracle").arms[:1]
    with pytest.raises(ValueError, match="gives 1; make them equal"):
        Preset("x", "x", arms, {"quick": Scale(2, 1, 3)}, truth_weights=((1.0, 0.0),))
    with pytest.raises(ValueError, match="needs truths='hypotheses'"):
        Preset("x", "x", arms, {"quick": Scale(1, 1, 3)}, truths="sphere", truth_weights=((1.0,),))
    with pytest.raises(ValueError, match="all zero"):
        Preset("x", "x", arms, {"quick": Scale(1, 1, 3)}, truth_weights=((0.0, 0.0),))
