"""From stored results to statistics, figures, claims and ``report.md``."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from richpref.domains import artifact
from richpref.domains.artifact import artifact_kind
from richpref.experiments import claims as claims_lib
from richpref.experiments import diagnostics, statistics
from richpref.experiments.figures import preset_figures
from richpref.experiments.presets import PRESETS
from richpref.experiments.stats_markdown import unit_text
from richpref.experiments.storage import BELIEFS, ResultStore
from richpref.paper import MEASURES

LOGGER = logging.getLogger(__name__)


PAPER_KIND = "driving"
"""The kind of domain the paper's claims are about (:attr:`Domain.kind
<richpref.domains.domain.Domain.kind>`): presets run on another are reported on their own
domain, and judged by no claim of the paper."""


@dataclass(frozen=True)
class Analysis:
    """Paths of what :func:`analyze` wrote.

    Attributes:
        report: ``report.md``.
        stats_csv: ``stats.csv``, every comparison of arms.
        claims_csv: ``claims.csv``, the paper's claims judged; None when no preset ran on
            the paper's kind of domain (the report is then about the domain the runs had).
        figures: the figures' files.
    """

    report: Path
    stats_csv: Path
    claims_csv: Path | None
    figures: list[Path]


def analyze(out: str | Path) -> Analysis:
    """Analyses every preset stored under ``out``; writes CSV, Markdown, figures and a report.

    Raises:
        ValueError: if ``out`` holds no results.
    """
    out = Path(out)
    store = ResultStore(out)
    results = _current(store.read(), store.read_manifest())
    if results.empty:
        raise ValueError(f"no results under {out}; run `richpref simulate` first.")
    beliefs = store.read(kind=BELIEFS)
    LOGGER.info("statistics of %d rows, %d presets", len(results), results["preset"].nunique())
    stats = statistics.analyze(results)
    stats = pd.concat([stats, _query_shape_stats(results, store.read_manifest())])
    stats_csv = out / "stats.csv"
    stats.to_csv(stats_csv, index=False)
    (out / "stats.md").write_text(statistics.to_markdown(stats))
    kinds = preset_kinds(store.read_manifest(), results["preset"].unique())
    paper = [preset for preset, kind in kinds.items() if kind == PAPER_KIND]
    claims_csv, verdicts = None, None
    if paper:
        LOGGER.info("judging the claims on %d presets of the paper's domain", len(paper))
        verdicts = claims_lib.evaluate(
            stats[stats.preset.isin(paper)], results[results.preset.isin(paper)]
        )
        claims_csv = out / "claims.csv"
        verdicts.to_csv(claims_csv, index=False)
        (out / "claims.md").write_text(claims_lib.to_markdown(verdicts))
    else:
        for stale in ("claims.csv", "claims.md"):  # of an earlier analysis of other results
            (out / stale).unlink(missing_ok=True)
    figures = []
    LOGGER.info("figures of %d presets", results["preset"].nunique())
    for preset, table in results.groupby("preset", sort=True):
        preset_beliefs = beliefs[beliefs.preset == preset] if not beliefs.empty else beliefs
        figures += preset_figures(str(preset), table, preset_beliefs, out / "figures")
    report = out / "report.md"
    LOGGER.info("writing %s", report)
    report.write_text(_report(store, results, stats, verdicts, figures, out))
    return Analysis(report, stats_csv, claims_csv, figures)


QUERY_SHAPE_PRESETS = ("noisy", "authors_noisy")
"""Presets whose asked queries' norm and spread are compared between arms
(:func:`diagnostics.query_shape`; the pilot's claim about rich queries)."""


def _query_shape_stats(results: pd.DataFrame, manifest: dict) -> pd.DataFrame:
    """Rows of ``stats`` for the asked queries' norm and spread (comparison vs rich)."""
    rows = []
    for preset in QUERY_SHAPE_PRESETS:
        table = results[results.preset == preset]
        artifact_dir = manifest.get(f"preset:{preset}", {}).get("artifact")
        rich = [arm for arm in ("rich", "rich-plain-vr") if arm in set(table.arm)]
        if (
            table.empty
            or "comparison" not in set(table.arm)
            or not rich
            or not artifact_dir
            or not Path(artifact_dir).exists()
        ):
            continue
        shaped = diagnostics.query_shape(
            statistics.with_truth_units(table), artifact.load(artifact_dir)
        )
        for arm in rich:
            facts = statistics.pair_facts(shaped, "comparison", arm)
            for measure in diagnostics.QUERY_MEASURES:
                rows.append(asdict(statistics.compare(shaped, measure, "comparison", arm, facts)))
    return pd.DataFrame(rows)


def _current(results: pd.DataFrame, manifest: dict) -> pd.DataFrame:
    """Only the shards of each preset's latest ``simulate`` (as listed in the manifest).

    Earlier runs of a preset at another scale or batch size leave shards behind; mixing them
    would count runs twice or pool different domains. Presets the manifest does not list are
    kept whole.
    """
    if results.empty:
        return results
    keep = np.ones(len(results), dtype=bool)
    for preset in results["preset"].unique():
        entry = manifest.get(f"preset:{preset}")
        if entry is not None:
            rows = (results["preset"] == preset).to_numpy()
            keep[rows] = results.loc[rows, "task"].isin(set(entry["tasks"])).to_numpy()
    return results[keep].reset_index(drop=True)


def preset_kinds(manifest: dict, presets) -> dict[str, str]:
    """The kind of domain each preset ran on, by name.

    From the manifest's ``domain_kind``; for results written before it recorded one, from
    the preset's artifact where it still exists, and else the paper's (:data:`PAPER_KIND`):
    every earlier run without a kind was on the driving domain or names its artifact.
    """
    kinds = {}
    for preset in presets:
        info = manifest.get(f"preset:{preset}", {})
        kind = info.get("domain_kind")
        where = info.get("artifact")
        if kind is None and where and Path(where).exists():
            kind = artifact_kind(where)
        kinds[str(preset)] = kind or PAPER_KIND
    return kinds


MEASURE_TEXT = (
    "Measures: P(θ_GT), the belief mass with θ·θ_GT > 0.9, θ_GT·θ̂ for the MAP θ̂, and regret "
    "in the test situations; bands are ± one standard error over ground truths (seeds "
    "averaged first)."
)


def _report(store, results, stats, verdicts, figures, out: Path) -> str:
    manifest = store.read_manifest()
    if verdicts is not None:
        lines = _paper_header(verdicts)
    else:
        lines = _domain_header(manifest, results, stats)
    for preset, table in results.groupby("preset", sort=True):
        info = manifest.get(f"preset:{preset}", {})
        spec = PRESETS.get(str(preset))
        table = statistics.with_truth_units(table)
        runs = table.groupby(["arm"]).apply(
            lambda g: g[["truth", "seed"]].drop_duplicates().shape[0], include_groups=False
        )
        lines += [
            f"## {preset}",
            "",
            spec.description if spec else "",
            "",
            f"Scale `{info.get('scale', '?')}`: {_truths_text(table)}, "
            f"{int(runs.max())} runs per arm, {int(table.step.max())} queries.",
            "",
        ]
        for figure in figures:
            if figure.name.startswith(f"{preset}_"):
                lines += [f"![{figure.stem}]({figure.relative_to(out).as_posix()})", ""]
        rich = table[table.query_type == "rich"]
        if not rich.empty:
            last = rich[rich.step == rich.step.max()]
            rates = (last.groupby("arm")["skips"].mean() / int(rich.step.max())).sort_index()
            lines += [
                'Share of feature answers skipped ("I don\'t know"), by arm: '
                + ", ".join(f"{arm} {rate:.0%}" for arm, rate in rates.items()),
                "",
            ]
        lines += _synthesis_summary(table)
        lines += _beta_posterior(table)
        lines += _skip_evidence(str(preset), table, info)
        rows = stats[stats.preset == preset]
        if not rows.empty:
            # The note on which test is which goes under the first statistics table only.
            first = not any(line.startswith("| preset | measure |") for line in lines)
            lines += [statistics.to_markdown(rows, note=first), ""]
        lines += _regret_diagnosis(str(preset), table, info)
    return "\n".join(lines)


def _paper_header(verdicts: pd.DataFrame) -> list[str]:
    """The report's title and the paper's claims judged."""
    lines = [
        "# richpref: reproducing the simulations of Basu, Singhal & Dragan (HRI 2018)",
        "",
        f"Generated by `richpref analyze`. {MEASURE_TEXT}",
        "",
        "## Claims",
        "",
        claims_lib.to_markdown(verdicts),
    ]
    failing = verdicts[verdicts.reproduces.isin(["no", "partly", "not testable"])]
    if not failing.empty:
        lines += [
            "Claims marked **no** or **partly** did not reproduce as stated at this scale, and "
            "**not testable** ones could not be tested (their arms cannot differ); each "
            "carries a cause, and the documentation's Findings page has what we found when "
            "investigating them.",
            "",
        ]
    decides = claims_lib.what_the_scale_decides(verdicts)
    return lines + ([decides] if decides else [])


HEADLINE = (("oracle", "comparison", "rich"), ("noisy", "comparison", "rich"))
"""The contrasts a report on another domain opens with: (preset, baseline, treatment)."""


def _domain_header(manifest: dict, results: pd.DataFrame, stats: pd.DataFrame) -> list[str]:
    """The title, the domain and the headline contrasts of a report on another domain.

    No claim of the paper is judged here: they are about the driving domain. What the runs
    can say is how rich queries compared with comparisons on *this* domain, by the same
    truth-level test the claims use.
    """
    infos = [manifest.get(f"preset:{p}", {}) for p in sorted(results["preset"].unique())]
    names = sorted({info.get("domain_name", "?") for info in infos})
    lines = [
        f"# richpref on {', '.join(names)}: rich queries against comparisons",
        "",
        f"Generated by `richpref analyze` on the results under this folder. {MEASURE_TEXT} "
        "These runs are on a domain other than the paper's driving domain, so no claim of the "
        "paper is judged: this report is about the domain itself.",
        "",
        "## The domain",
        "",
    ]
    for where in sorted({info.get("artifact") for info in infos if info.get("artifact")}):
        lines += _domain_facts(where)
    rows = [
        row
        for preset, baseline, treatment in HEADLINE
        for row in stats[
            (stats.preset == preset)
            & (stats.arm_a == baseline)
            & (stats.arm_b == treatment)
            & stats.measure.isin(MEASURES)
        ].itertuples()
    ]
    if rows:
        lines += [
            "## Rich queries against comparisons",
            "",
            "Each measure's mean over the learning curve and after the last query, comparison "
            "(a) against rich queries (b), and the paired test over ground truths of each "
            "truth's mean (seeds averaged first; the unit that was replicated), with how many "
            "truths had b above a. Higher is better but for regret. A p-value on few truths "
            "decides little: each preset's own table below has the other tests.",
            "",
            "| preset | measure | mean a | mean b | final a | final b | truth level |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in rows:
            lines.append(
                f"| {row.preset} | {row.measure} | {row.mean_a:.3g} | {row.mean_b:.3g} | "
                f"{row.final_a:.3g} | {row.final_b:.3g} | {unit_text(row)} |"
            )
        lines.append("")
    return lines


def _domain_facts(where: str) -> list[str]:
    """What an artifact's domain is: its features, queries, hypotheses and situations."""
    if not Path(where).exists():
        return [f"`{where}` (no longer there: its description is not shown).", ""]
    domain = artifact.load(where, verify=False)
    sizes = domain.summary()
    described = domain.source.feature_descriptions
    features = ", ".join(
        f"{name} ({described[name]})" if name in described else name
        for name in domain.feature_names
    )
    return [
        f"`{where}`: {domain.source.name}, features {features}.",
        "",
        ", ".join(f"{n} {key.removeprefix('num_').replace('_', ' ')}" for key, n in sizes.items())
        + ".",
        "",
    ]


def _truths_text(table: pd.DataFrame) -> str:
    """``"20 ground truths"``, or ``"3 domain draws x 20 ground truths"`` for several draws."""
    truths = table.truth.nunique()
    if "domain" in table:
        draws = table["domain"].nunique()
        return f"{draws} domain draws x {truths // draws} ground truths"
    return f"{truths} ground truths"


BETA_STEPS = (0, 10, 20, 40)
"""The answer counts at which the report shows an online-beta arm's posterior over beta."""


def _beta_posterior(table: pd.DataFrame) -> list[str]:
    """The online-beta arms' posterior over their beta grid, at a few answer counts.

    For each online arm: the posterior mass on the factor the users' betas really are (the
    arm's name says it: ``user-2x-online``), and the posterior mean of beta_c against the
    users' own, by answer count; means over runs.
    """
    columns = sorted(c for c in table.columns if c.startswith("beta_posterior_"))
    online = table.dropna(subset=columns[:1]) if columns else table.iloc[:0]
    if online.empty:
        return []
    header = " | ".join(f"after {s}" for s in BETA_STEPS)
    lines = [
        "### What the online learner believes about beta",
        "",
        "Posterior mass on the users' true noise level (their betas / the pilot's), and the "
        "posterior mean of beta_c against the users' beta_c, by answers seen (means over "
        "runs; the prior puts its mass at the pilot's level, 1x).",
        "",
        f"| arm | users' beta_c | P(true level): {header} | mean beta_c: {header} |",
        "|---|---|" + "---|" * (2 * len(BETA_STEPS)),
    ]
    for arm, rows in online.groupby("arm", sort=True):
        factor = arm.split("-")[1]  # "user-2x-online..." -> "2x"
        column = f"beta_posterior_{factor}"
        if column not in rows:
            continue
        steps = [s for s in BETA_STEPS if s <= rows.step.max()]
        mass = [rows.loc[rows.step == s, column].mean() for s in steps]
        means = [rows.loc[rows.step == s, "beta_c_learned"].mean() for s in steps]
        pad = [""] * (len(BETA_STEPS) - len(steps))
        lines.append(
            f"| {arm} | {rows['beta_c_user'].iloc[0]:.3g} | "
            + " | ".join([f"{m:.2f}" for m in mass] + pad)
            + " | "
            + " | ".join([f"{m:.3g}" for m in means] + pad)
            + " |"
        )
    return [*lines, ""]


def _skip_evidence(preset: str, table: pd.DataFrame, info: dict) -> list[str]:
    """What the skipped feature answers would have said, for arms whose users skip."""
    spec = PRESETS.get(preset)
    artifact_dir = info.get("artifact")
    if (
        spec is None
        or "skips" not in table
        or not artifact_dir
        or not Path(artifact_dir).exists()
        or "domain" in table  # one domain's hypotheses per replay
    ):
        return []
    last = table[table.step == table.step.max()]
    skipping = [
        arm
        for arm in spec.arms
        if arm.name in set(last.arm) and last.loc[last.arm == arm.name, "skips"].sum() > 0
    ]
    if not skipping:
        return []
    domain = artifact.load(artifact_dir)
    lines = [
        "### What a skipped feature answer would have said",
        "",
        "For every asked query, the feature answer's expected evidence for the true theta "
        "under the belief of the time (`learning.anatomy.feature_evidence`: how much it would "
        "raise log b(theta_GT) on average, in nats), over the queries the users skipped and "
        "those they answered (at most "
        f"{diagnostics.ANATOMY_MAX_RUNS} runs per arm). Eq. 8 skips where the feature "
        "probabilities are near uniform; this says whether that is where the answer would "
        "have told little.",
        "",
        "| arm | skipped | evidence if answered (skipped) | answered | evidence (answered) |",
        "|---|---|---|---|---|",
    ]
    for arm in skipping:
        found = diagnostics.skip_evidence(table, arm, domain)
        if found:
            lines.append(
                f"| {arm.name} | {found['skipped']} | {found['evidence_skipped']:.4f} | "
                f"{found['answered']} | {found['evidence_answered']:.4f} |"
            )
    return [*lines, ""]


def _synthesis_summary(table: pd.DataFrame) -> list[str]:
    """One line per synthesising arm: how often it beat the pool, by how much, how fast."""
    if "objective" not in table or table["objective"].isna().all():
        return []
    lines = ["Synthesised queries (richpref.driving.synthesis), over every step of every run:", ""]
    for arm, group in table.dropna(subset=["objective"]).groupby("arm", sort=True):
        gain = group["objective"] / group["pool_objective"].where(group["pool_objective"] > 0) - 1
        lines.append(
            f"- {arm}: synthesised {group['synthesised'].mean():.0%} of the queries; objective "
            f"{gain.mean():+.1%} over the best pool query's on average (minimum "
            f"{gain.min():+.1%}); {group['synthesis_seconds'].median():.2f} s per query (median)."
        )
    return [*lines, ""]


def _regret_diagnosis(preset: str, table: pd.DataFrame, info: dict) -> list[str]:
    """The regret-by-feature table of the preset's volume-removal arms (noisy users only)."""
    spec = PRESETS.get(preset)
    artifact_dir = info.get("artifact")
    diagnosed = ("noisy", "authors_noisy")
    if (
        preset not in diagnosed
        or spec is None
        or not artifact_dir
        or not Path(artifact_dir).exists()
    ):
        return []
    arms = [  # pool arms only: the diagnosis reads each asked query from the pool
        a
        for a in spec.arms
        if a.acquisition == "volume_removal" and a.synthesis is None and a.name in set(table.arm)
    ]
    domain = artifact.load(artifact_dir)
    diagnosis = diagnostics.regret_by_feature(table, arms, domain)
    clip = diagnostics.regret_clip(domain, np.unique(table.truth.to_numpy()))
    return [
        "### What each arm asks",
        "",
        "Mean |ΔΦ_i| of the queries each arm asked (over all runs and steps), against the "
        "pool's mean, and how many distinct queries it asked.",
        "",
        diagnostics.profile_markdown(diagnostics.asked_profile(table, domain)),
        *_anatomy_section(spec, table, domain),
        "### Where the regret comes from",
        "",
        "Each arm's regret after the last query, split into the features' contributions "
        "(before the clip at zero), with the share of runs whose MAP weight has the wrong "
        "sign and the mean absolute weight error (beliefs rebuilt from the stored answers).",
        "",
        diagnostics.to_markdown(diagnosis),
        "",
        "Regret's clip at zero: over every (ground truth, hypothesis, test situation) triple "
        f"of this domain ({clip['triples']:.0f}), the truth's own trajectory loses to another "
        f"hypothesis' in {clip['clipped']:.2%} (most negative loss {clip['min_loss']:.3g}), so "
        "the clip is active in at most that share of any run's situations and the unclipped "
        "regret equals the clipped one wherever it is 0 % (each hypothesis' trajectory is the "
        "best the optimiser found for it among all hypotheses', `best_known`).",
        "",
    ]


def _anatomy_section(spec, table: pd.DataFrame, domain) -> list[str]:
    """The table of what each arm's asked queries were worth under the belief of the time."""
    arms = [a for a in spec.arms if a.name in set(table.arm)]
    return [
        "### What the asked queries were worth",
        "",
        "Each asked query's expected volume removed (eq. 7) split into answer noise within "
        "hypotheses, E_b[1 - Σ_a P(a|θ)²], and disagreement between hypotheses, "
        "Σ_a Var_b P(a|θ), with the mutual information between the answer and θ, all under "
        "the learner's belief when it asked the query (rebuilt from the stored answers) and "
        "averaged over runs and steps (at most "
        f"{diagnostics.ANATOMY_MAX_RUNS} runs per arm: the lowest seeds of every ground "
        "truth). Only disagreement and information tell hypotheses "
        "apart: an arm whose volume removed is mostly noise is choosing queries the user "
        "answers at random. Comparison arms have 2 answers, rich arms 14, so compare the "
        "parts within a query type; information is comparable across them.",
        "",
        diagnostics.anatomy_markdown(diagnostics.objective_anatomy(table, arms, domain)),
    ]


def results_table(out: str | Path) -> pd.DataFrame:
    """All stored results under ``out`` (one row per run and query count)."""
    return ResultStore(out).read()
