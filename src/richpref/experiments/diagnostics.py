"""Diagnostics that replay stored runs: where a learner's regret comes from.

Every results row stores the query asked and the answer given, so the belief of any run at
any step can be rebuilt exactly from its answers (eq. 2 with a uniform prior) without
simulating again. :func:`regret_by_feature` uses that to split each arm's final regret into
the seven features' contributions and to count sign errors of the MAP weights;
:func:`objective_anatomy` to score each asked query under the belief it was asked with.
:func:`regret_clip` checks how often regret's clip at zero could change a value.
:func:`skip_evidence` asks what the skipped feature answers would have said.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from richpref.domains.domain import Domain
from richpref.experiments.presets import Arm
from richpref.learning.anatomy import asked_anatomy, feature_evidence
from richpref.learning.belief import replay, uniform

RUN_CHUNK = 128
"""Runs replayed together."""
SIGN_THRESHOLD = 0.05
"""A weight counts for sign errors when ``|theta_GT_i|`` exceeds this."""


def final_maps(table: pd.DataFrame, arm: Arm, domain: Domain) -> pd.DataFrame:
    """Each run's MAP hypothesis after its last answer, rebuilt from the stored answers.

    Args:
        table: one arm's results rows (all steps of its runs).
        arm: the arm (its learner's model rebuilds the belief).
        domain: the driving domain the runs used.

    Returns:
        One row per run: ``truth``, ``seed``, ``map`` (hypothesis index), ``regret`` (stored,
        after the last query).
    """
    answered = table[table.step > 0].sort_values(["truth", "seed", "step"])
    runs = answered.groupby(["truth", "seed"], sort=True)
    keys = list(runs.groups)
    shape = (len(keys), -1)
    queries = answered["query"].to_numpy().reshape(shape)
    choices = answered["choice"].to_numpy().reshape(shape)
    features = answered["feature"].to_numpy().reshape(shape)
    log_belief = np.zeros((len(keys), domain.hypotheses.shape[0]))
    for start in range(0, len(keys), RUN_CHUNK):  # bounds the (runs, H, 2, d) temporaries
        rows = slice(start, start + RUN_CHUNK)
        log_belief[rows] = replay(
            arm.learner,
            domain.hypotheses,
            domain.delta_phi,
            queries[rows],
            choices[rows],
            features[rows],
        )
    last = table[table.step == table.step.max()].set_index(["truth", "seed"])
    return pd.DataFrame(
        {
            "truth": [k[0] for k in keys],
            "seed": [k[1] for k in keys],
            "map": np.argmax(log_belief, axis=1),
            "regret": last.loc[keys, "regret"].to_numpy(),
        }
    )


def regret_by_feature(table: pd.DataFrame, arms: list[Arm], domain: Domain) -> pd.DataFrame:
    """Each arm's final regret split by feature, with the MAP's sign errors and weight errors.

    The regret of a run is ``mean_e max(0, sum_i theta_GT_i (Phi_e,i(theta_GT) -
    Phi_e,i(theta_hat)))``; the contribution of feature ``i`` is its term averaged over test
    situations and runs (before the clip, so contributions sum to the unclipped regret).

    Returns:
        One row per (arm, feature): ``contribution``, ``sign_error`` (share of runs whose MAP
        weight has the other sign, among truths with ``|theta_GT_i| > 0.05``),
        ``abs_error`` (mean ``|theta_hat_i - theta_GT_i|``); and the arm's ``regret``.
    """
    rows = []
    for arm in arms:
        maps = final_maps(table[table.arm == arm.name], arm, domain)
        truth, learned = maps["truth"].to_numpy(), maps["map"].to_numpy()
        theta, theta_hat = domain.hypotheses[truth], domain.hypotheses[learned]
        terms = theta[:, None, :] * (domain.test_features[truth] - domain.test_features[learned])
        contribution = terms.mean(axis=1).mean(axis=0)  # (7,)
        counted = np.abs(theta) > SIGN_THRESHOLD
        wrong = (np.sign(theta_hat) != np.sign(theta)) & counted
        for i, name in enumerate(domain.feature_names):
            rows.append(
                {
                    "arm": arm.name,
                    "feature": name,
                    "contribution": float(contribution[i]),
                    "sign_error": float(wrong[:, i].sum() / max(1, counted[:, i].sum())),
                    "abs_error": float(np.abs(theta_hat[:, i] - theta[:, i]).mean()),
                    "regret": float(maps["regret"].mean()),
                }
            )
    return pd.DataFrame(rows)


def regret_clip(domain: Domain, truths: np.ndarray | None = None) -> dict[str, float]:
    """How often the clip at zero in :func:`richpref.learning.metrics.regret` is active.

    Regret clips each test situation's loss ``theta_GT . (Phi_s(theta_GT) - Phi_s(theta_hat))``
    at zero. Whatever the MAP ``theta_hat`` of a run, it is one of the hypotheses, so checking
    every (truth, hypothesis, situation) triple bounds how often any run's clip can act.

    Args:
        domain: the driving domain (its regret tables).
        truths: ground-truth hypothesis indices (default: the domain's).

    Returns:
        ``triples`` (how many were checked), ``clipped`` (the share with a negative loss),
        ``min_loss`` (the most negative, 0 if none) and ``mean_loss`` (over all triples, in the
        regret tables' units).
    """
    truths = domain.truths if truths is None else np.asarray(truths)
    theta = domain.hypotheses[truths]  # (T, d)
    features = domain.test_features  # (H, S, d)
    own = np.einsum("td,tsd->ts", theta, features[truths])  # (T, S)
    other = np.einsum("td,hsd->ths", theta, features)  # (T, H, S)
    loss = own[:, None, :] - other
    return {
        "triples": float(loss.size),
        "clipped": float(np.mean(loss < 0)),
        "min_loss": float(min(loss.min(), 0.0)),
        "mean_loss": float(loss.mean()),
    }


def asked_profile(table: pd.DataFrame, domain: Domain) -> pd.DataFrame:
    """What each arm asks: the mean ``|delta_phi_i|`` of its asked queries, per feature.

    Returns:
        One row per arm and a last row ``(pool)`` with the pool's own mean, columns the
        features and ``distinct`` (how many different queries the arm asked over all runs).
    """
    asked = table[table.step > 0]
    rows, distinct = {}, {}
    for arm, group in asked.groupby("arm", sort=True):
        queries = group["query"].to_numpy()
        rows[arm] = np.abs(domain.delta_phi[queries]).mean(axis=0)
        distinct[arm] = np.unique(queries).size
    rows["(pool)"] = np.abs(domain.delta_phi).mean(axis=0)
    distinct["(pool)"] = domain.delta_phi.shape[0]
    profile = pd.DataFrame(rows, index=list(domain.feature_names)).T
    profile["distinct"] = pd.Series(distinct)
    return profile


QUERY_MEASURES = {"query_norm": False, "query_features": False}
"""The asked-query measures :func:`query_shape` adds (higher is better: neither; the pilot's
claim is that rich queries are *lower* on both)."""


def effective_features(delta_phi: np.ndarray) -> np.ndarray:
    """``(sum_i |x_i|)^2 / sum_i x_i^2`` per row, in [1, d]: how many features a query spans.

    1 for a difference along one feature, ``d`` for equal differences along all of them.

    Args:
        delta_phi: ``(..., d)``.

    Returns:
        ``(...)``; NaN for a zero row.
    """
    squares = np.sum(delta_phi**2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sum(np.abs(delta_phi), axis=-1) ** 2 / squares


def query_shape(table: pd.DataFrame, domain: Domain) -> pd.DataFrame:
    """The asked queries' norm and spread over features, one row per answered step.

    Tests the pilot paragraph's "our algorithm selects queries with low norms that differ
    along only very few features" (Section 5.2) on stored runs: ``query_norm`` is the asked
    query's ``|delta_phi|`` as the learner saw it (1 throughout on a unit-normalised domain;
    the authors' clip-normalised domain keeps small differences small), ``query_features``
    its :func:`effective_features`.

    Returns:
        The answered rows of ``table`` (step > 0, pool queries only) with both columns added.
    """
    rows = table[(table.step > 0) & (table["query"] >= 0)].copy()
    asked = domain.delta_phi[rows["query"].to_numpy()]
    rows["query_norm"] = np.linalg.norm(asked, axis=-1)
    rows["query_features"] = effective_features(asked)
    return rows


ANATOMY_MAX_RUNS = 200
"""Runs per arm the anatomy table scores at most (every step of each is replayed and scored)."""


def anatomy_runs(table: pd.DataFrame, max_runs: int = ANATOMY_MAX_RUNS) -> pd.DataFrame:
    """The rows of at most ``max_runs`` runs per arm: the lowest seeds of every ground truth.

    With ``T`` ground truths an arm keeps the runs of its ``ceil(max_runs / T)`` lowest seeds
    of each truth, so every truth stays represented (all runs when there are few enough).
    """
    seeds = table.groupby(["arm", "truth"])["seed"].rank(method="dense")
    per_truth = table.groupby("arm")["truth"].transform("nunique")
    return table[seeds <= np.ceil(max_runs / per_truth)]


def replayed_beliefs(model, domain: Domain, queries, choices, features):
    """Each run's belief before each of its answers, rebuilt from the stored answers.

    Runs are replayed :data:`RUN_CHUNK` at a time (eq. 2 from a uniform prior).

    Args:
        model: the learner's observation model.
        domain: the domain the runs used.
        queries: ``(num_runs, num_answers)`` pool indices.
        choices: the choices, the same shape.
        features: the features (or ``NO_FEATURE``), the same shape.

    Yields:
        ``(runs, t, probs)``: a slice of the runs, the answer's position and their beliefs
        before answer ``t``, ``(len(runs), num_hypotheses)``.
    """
    for start in range(0, queries.shape[0], RUN_CHUNK):  # bounds the (runs, H, 2, d) arrays
        runs = slice(start, start + RUN_CHUNK)
        log_belief = uniform(domain.hypotheses.shape[0], queries[runs].shape[0])
        for t in range(queries.shape[1]):
            yield runs, t, np.exp(log_belief)
            step = slice(t, t + 1)
            log_belief = replay(
                model,
                domain.hypotheses,
                domain.delta_phi,
                queries[runs, step],
                choices[runs, step],
                features[runs, step],
                log_prior=log_belief,
            )


def objective_anatomy(
    table: pd.DataFrame, arms: list[Arm], domain: Domain, max_runs: int = ANATOMY_MAX_RUNS
) -> pd.DataFrame:
    """Each arm's asked queries split into eq. 7's noise and disagreement, with their information.

    Every run's belief is rebuilt step by step from its stored answers (eq. 2, uniform prior,
    the arm's learner model), and the query asked at step ``t`` is scored under the belief
    after ``t - 1`` answers, the one the learner chose it with
    (:func:`richpref.learning.anatomy.asked_anatomy`). At most ``max_runs`` runs per arm are
    scored (:func:`anatomy_runs`): at the paper's scale (2000 runs of 40 queries per arm) all
    of them would take most of the analysis.

    Args:
        table: results rows (all steps of the runs), of the arms in ``arms`` and maybe others.
        arms: the arms to score (each one's learner model rebuilds its beliefs).
        domain: the driving domain the runs used.
        max_runs: runs per arm at most (:func:`anatomy_runs`).

    Returns:
        One row per arm (the index), the means over runs and steps of ``noise``,
        ``disagreement``, ``volume_removal`` (their sum) and ``information`` (nats).
    """
    rows = {}
    table = anatomy_runs(table, max_runs)
    for arm in arms:
        answered = table[(table.arm == arm.name) & (table.step > 0)]
        answered = answered.sort_values(["truth", "seed", "step"])
        num_runs = answered.groupby(["truth", "seed"]).ngroups
        if num_runs == 0:
            continue
        shape = (num_runs, -1)
        queries = answered["query"].to_numpy().reshape(shape)
        choices = answered["choice"].to_numpy().reshape(shape)
        features = answered["feature"].to_numpy().reshape(shape)
        sums = np.zeros(3)
        for runs, t, probs in replayed_beliefs(arm.learner, domain, queries, choices, features):
            parts = asked_anatomy(
                arm.learner, domain.hypotheses, domain.delta_phi[queries[runs, t]], probs
            )
            sums += [p.sum() for p in parts]
        noise, disagreement, information = sums / queries.size
        rows[arm.name] = {
            "noise": noise,
            "disagreement": disagreement,
            "volume_removal": noise + disagreement,
            "information": information,
            "runs": num_runs,
        }
    return pd.DataFrame.from_dict(rows, orient="index")


def skip_evidence(
    table: pd.DataFrame, arm: Arm, domain: Domain, max_runs: int = ANATOMY_MAX_RUNS
) -> dict[str, float]:
    """The evidence about theta_GT in skipped and in answered feature answers of one arm.

    Every run's belief is rebuilt step by step from its stored answers, and each asked query
    gets :func:`~richpref.learning.anatomy.feature_evidence` under the belief it was asked
    with: what its feature answer would add to log b(theta_GT) on average, whether or not the
    user skipped it. The learner's model gives the feature likelihoods (the skip arms' users
    share its betas).

    Returns:
        ``skipped`` and ``answered`` (how many), ``evidence_skipped`` and
        ``evidence_answered`` (mean nats), or ``{}`` for an arm with no rich answers or
        ground truths off the grid.
    """
    rows = anatomy_runs(table[table.arm == arm.name], max_runs)
    answered = rows[rows.step > 0].sort_values(["truth", "seed", "step"])
    if answered.empty or not arm.learner.is_rich or "truth_source" in answered:
        return {}
    keys = answered.groupby(["truth", "seed"], sort=True)
    shape = (keys.ngroups, -1)
    queries, choices, features = (
        answered[c].to_numpy().reshape(shape) for c in ("query", "choice", "feature")
    )
    truths = answered["truth"].to_numpy().reshape(shape)[:, 0]
    evidence = np.zeros(queries.shape)
    for runs, t, probs in replayed_beliefs(arm.learner, domain, queries, choices, features):
        evidence[runs, t] = feature_evidence(
            arm.learner,
            domain.hypotheses,
            domain.delta_phi[queries[runs, t]],
            choices[runs, t],
            probs,
            truths[runs],
        )
    skipped = features == -1
    return {
        "skipped": int(skipped.sum()),
        "answered": int((~skipped).sum()),
        "evidence_skipped": float(evidence[skipped].mean()) if skipped.any() else float("nan"),
        "evidence_answered": float(evidence[~skipped].mean()) if (~skipped).any() else float("nan"),
    }


def anatomy_markdown(anatomy: pd.DataFrame) -> str:
    """A Markdown table of :func:`objective_anatomy`."""
    lines = [
        "| arm | noise | disagreement | volume removed (sum) | information (nats) | runs |",
        "|---|---|---|---|---|---|",
    ]
    for arm, row in anatomy.iterrows():
        lines.append(
            f"| {arm} | {row.noise:.3f} | {row.disagreement:.3f} | {row.volume_removal:.3f} "
            f"| {row.information:.3f} | {int(row.runs)} |"
        )
    return "\n".join(lines) + "\n"


def profile_markdown(profile: pd.DataFrame) -> str:
    """A Markdown table of :func:`asked_profile`."""
    names = [c for c in profile.columns if c != "distinct"]
    lines = [
        "| arm | " + " | ".join(names) + " | distinct queries |",
        "|---" * (len(names) + 2) + "|",
    ]
    for arm, row in profile.iterrows():
        values = " | ".join(f"{row[name]:.3f}" for name in names)
        lines.append(f"| {arm} | {values} | {int(row['distinct'])} |")
    return "\n".join(lines) + "\n"


def to_markdown(diagnosis: pd.DataFrame) -> str:
    """A feature-by-arm Markdown table of :func:`regret_by_feature`."""
    arms = list(dict.fromkeys(diagnosis["arm"]))
    head = "| feature | " + " | ".join(f"{a}: regret part / sign errors / abs. error" for a in arms)
    lines = [head + " |", "|---" * (len(arms) + 1) + "|"]
    for name in dict.fromkeys(diagnosis["feature"]):
        cells = []
        for arm in arms:
            row = diagnosis[(diagnosis.arm == arm) & (diagnosis.feature == name)].iloc[0]
            cells.append(f"{row.contribution:.3f} / {row.sign_error:.0%} / {row.abs_error:.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    totals = [f"{diagnosis[diagnosis.arm == a].regret.iloc[0]:.3f}" for a in arms]
    lines.append("| regret (clipped, as measured) | " + " | ".join(totals) + " |")
    return "\n".join(lines) + "\n"
