"""The paper's claims as data: one :class:`PaperClaim` record per claim, in :data:`CLAIMS`.

A record says which preset, arms and measures a claim rests on, the direction the paper
states, its significance level and numbers, and, for a claim that does not reproduce at paper
scale, the cause we found and the command that shows it. How a record is judged is
:mod:`richpref.experiments.claims` (which re-exports everything here).

One piece above 500 lines because it is a table: one record per claim, each beside the
paper's words it encodes; there is no logic here beyond validating a record.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal, get_args

from richpref.authors import (
    AUTHORS_BETA_C_COMPARISON,
    AUTHORS_BETA_C_RICH,
    AUTHORS_BETA_F,
    AUTHORS_ORACLE_BETA,
    AUTHORS_SWEEP_BETA_F_USER,
)
from richpref.experiments.statistics import HIGHER_IS_BETTER
from richpref.paper import (
    FIG4_BETA_C_COMPARISON,
    FIG4_BETA_C_RICH,
    NOISY_BETA_F,
    PILOT_BETA_C_RICH,
)

Direction = Literal["higher", "lower", "equivalent", "increasing", "between"]
"""How a claim's arms are compared (the rules are :mod:`richpref.experiments.claims`'s)."""
DIRECTIONS: tuple[str, ...] = get_args(Direction)
"""``higher``/``lower``: arm b's measure above/below arm a's; ``increasing``: rises along the
arms; ``between``: rises along the arms from the first arm's level to the last's."""
POINTS = ("curve average", "final")
"""Where on the learning curve a claim is judged (every claim today: the curve's average)."""
CAUSES = ("method property", "authors' setting", "authors' defect", "our choice", "undetermined")
"""Why a claim does not reproduce at paper scale (a record's ``cause``)."""
ALPHA_CONVENTIONAL = 0.05
"""The level every row is also read at (``holds_at_05``), beside the claim's own alpha."""


@dataclass(frozen=True)
class PaperClaim:
    """One claim of the paper (or one control of ours) as data.

    Attributes:
        id: Short stable identifier.
        statement: The claim in words.
        paper: What the paper reports, as text.
        preset: The preset whose results test it.
        arms: ``(a, b)`` for ``higher``/``lower`` (b is the arm the claim is about); the sweep
            in order for ``increasing``; lower reference, sweep, upper reference for
            ``between``.
        measures: The measures judged (see :data:`richpref.paper.MEASURES`).
        direction: One of :data:`DIRECTIONS`.
        alpha: Significance level of a ``higher``/``lower`` claim (the paper's); None for
            trends.
        at: One of :data:`POINTS`.
        paper_values: The paper's numbers as ``(name, value)`` pairs, None if it gives none.
        parameter: The swept parameter's name, for a trend's description.
        cause: One of :data:`CAUSES` for a claim that does not reproduce at paper scale, None
            for one that does.
        shown_by: The command and arms that show the cause (None without a cause).
        needs_skips: The claim is about users skipping: it is ``not testable`` when arm b's
            users skipped no feature answer (the arms then differ in nothing that happened).
        alpha_source: Where ``alpha`` comes from (the paper's reported level by default).
        margin_arms: For ``equivalent``: ``(c, d)`` of the same preset whose truth-level mean
            difference (d - c) is the reference range the margin is a fraction of.
        margin_fraction: For ``equivalent``: the margin as a fraction of that range.
    """

    id: str
    statement: str
    paper: str
    preset: str
    arms: tuple[str, ...]
    measures: tuple[str, ...]
    direction: Direction
    alpha: float | None = None
    at: str = "curve average"
    paper_values: tuple[tuple[str, float], ...] | None = None
    parameter: str | None = None
    cause: str | None = None
    shown_by: str | None = None
    needs_skips: bool = False
    alpha_source: str = "the paper's reported level"
    margin_arms: tuple[str, str] | None = None
    margin_fraction: float = 0.1


_WORDS = {
    "p_truth": "assign higher P(theta_GT)",
    "close_mass": "put more mass near theta_GT",
    "map_alignment": "give a MAP estimate better aligned with theta_GT",
    "regret": "give lower regret",
}
_ORACLE_PAPER = {
    "p_truth": ("F(1,778) = 374.02, p < .0001", 374.02, 1e-4),
    "close_mass": ("F(1,778) = 33.60, p < .0001", 33.60, 1e-4),
    "map_alignment": ("F(1,778) = 4.89, p = .02", 4.89, 0.05),
    "regret": ("F(1,778) = 10.14, p < .01", 10.14, 0.01),
}
_NOISY_PAPER = "F(1,1e+5) > 335, p < .0001 for all four measures"


def _direction(measure: str) -> str:
    return "higher" if HIGHER_IS_BETTER[measure] else "lower"


_ORACLE_REGRET = (
    "richpref simulate oracle --scale paper: arms comparison, rich (20 runs each; see "
    "BENCHMARKS.md for the optimiser change)"
)
_SKIP_RULE = (
    "richpref simulate skip --scale paper: arms no-skip, skip-allowed (a user skips exactly "
    "when every feature probability is within epsilon of uniform, i.e. when the feature "
    "answer would say almost nothing)"
)
_AUTHORS_NOISY = (
    "richpref simulate authors_noisy --scale paper: arm rich-information_gain beats "
    "comparison on every measure in the same domain; the report's asked-query profile"
)

_NOISY_SELECTION = (
    "richpref simulate noisy --scale paper, then richpref analyze: arms comparison-betac=5.65, "
    "rich-random and rich-information_gain beat rich (volume removal); the report's "
    "asked-query profile and regret by feature"
)

_AUTHORS_CLAIMS: tuple[PaperClaim, ...] = (
    *(
        PaperClaim(
            f"authors-oracle-{measure}",
            f"Authors' reading: with oracle answers (model beta = {AUTHORS_ORACLE_BETA:g}), "
            f"rich queries {_WORDS[measure]} than comparison-only queries.",
            paper,
            "authors_oracle",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            alpha,
            paper_values=(("F", value), ("df2", 778.0)),
            # Right direction, weaker than the paper's p: a model beta of 100 is not an
            # oracle (our exact-oracle arms reproduce close mass at p < .0001).
            cause="authors' setting" if measure == "close_mass" else None,
            shown_by=(
                "richpref simulate authors_oracle --scale paper against richpref simulate "
                "oracle --scale paper: arms comparison, rich"
            )
            if measure == "close_mass"
            else None,
        )
        for measure, (paper, value, alpha) in _ORACLE_PAPER.items()
    ),
    *(
        PaperClaim(
            f"authors-noisy-{measure}",
            f"Authors' reading: with noisy users (comparison-only beta_c = "
            f"{AUTHORS_BETA_C_COMPARISON:g}; rich {AUTHORS_BETA_C_RICH:g}, beta_f = "
            f"{AUTHORS_BETA_F:g}), rich queries {_WORDS[measure]} than comparison-only queries.",
            _NOISY_PAPER,
            "authors_noisy",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            paper_values=(("F at least", 335.0), ("df2", 1e5)),
            # As cirlf_eps.py runs it (the skip-aware objective, epsilon = 0.06) rich queries
            # win on P(theta_GT) on 20/20 truths but not on the other measures, while rich
            # queries chosen by information gain in the same domain win on all four: the
            # objective, not the feature answers, is what limits them.
            cause=None if measure == "p_truth" else "method property",
            shown_by=None if measure == "p_truth" else _AUTHORS_NOISY,
        )
        for measure in _WORDS
    ),
    PaperClaim(
        "authors-sweep-interpolates",
        "Authors' reading: as the simulated beta_f rises (beta_c = 100, model beta_f = 2.5), "
        "rich-query performance interpolates between comparison-only and oracle performance.",
        "Fig. 5: monotone improvement from the comparison-only level to the oracle level",
        "authors_beta_sweep",
        (
            "comparison",
            *(f"rich-betaf_s={b:g}" for b in AUTHORS_SWEEP_BETA_F_USER),
            "rich-oracle",
        ),
        ("close_mass", "p_truth"),
        "between",
        parameter="beta_f_s",
        # With near-noise-free comparisons (beta_c = 100) every rich arm stays below
        # comparison-only: the learner's beta_f = 2.5 feature model and volume removal's
        # query choice cost more than the feature answers bring.
        cause="method property",
        shown_by=(
            "richpref simulate authors_beta_sweep --scale paper: arms comparison, "
            "rich-betaf_s=40, rich-oracle"
        ),
    ),
    PaperClaim(
        "authors-skip-helps",
        "Authors' reading: allowing users to say 'I don't know' helps (more mass near theta_GT).",
        "close-theta mass 0.8 vs 0.6 after 40 queries (one truth)",
        "authors_skip",
        ("no-skip", "skip-allowed"),
        ("close_mass",),
        "higher",
        0.05,
        paper_values=(("close_mass no-skip", 0.6), ("close_mass skip-allowed", 0.8)),
        needs_skips=True,
    ),
    PaperClaim(
        "authors-skip-modeling-hurts",
        "Authors' reading: modelling skips with the authors' code's objective hurts compared "
        "with allowing but not modelling them.",
        "close-theta mass 0.23 vs 0.9 (one truth)",
        "authors_skip",
        ("skip-allowed", "skip-modeled"),
        ("close_mass",),
        "lower",
        0.05,
        paper_values=(("close_mass skip-allowed", 0.9), ("close_mass skip-modeled", 0.23)),
        # Their user never skips and their objective does not follow eq. 9-10, yet modelling
        # skips helps here as it does with ours: neither explains the paper's result.
        cause="undetermined",
        shown_by=(
            "richpref simulate authors_skip --scale paper: arms skip-allowed, skip-modeled, "
            "skip-modeled-eq10 (skip rates in the report)"
        ),
    ),
)
"""The same claims under the authors' code's reading (domain, betas, user and objective)."""

CLAIMS: tuple[PaperClaim, ...] = (
    *(
        PaperClaim(
            f"oracle-{measure}",
            f"With oracle users, rich queries {_WORDS[measure]} than comparison-only queries.",
            paper,
            "oracle",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            alpha,
            paper_values=(("F", value), ("df2", 778.0)),
            # With the converged optimiser the regret gap (0.129 vs 0.105 averaged over the
            # curve) is within noise for 20 runs; with the old 20-iteration optimiser it was
            # significant, partly from the optimiser's own gaps.
            cause="undetermined" if measure == "regret" else None,
            shown_by=_ORACLE_REGRET if measure == "regret" else None,
        )
        for measure, (paper, value, alpha) in _ORACLE_PAPER.items()
    ),
    *(
        PaperClaim(
            f"noisy-{measure}",
            f"With noisy users, rich queries {_WORDS[measure]} than comparison-only queries.",
            _NOISY_PAPER,
            "noisy",
            ("comparison", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            paper_values=(("F at least", 335.0), ("df2", 1e5)),
            # Rich volume removal asks queries where the user's feature noise spreads the
            # answers, rarely speed, and gets the speed weight's sign wrong.
            cause="method property" if measure == "regret" else None,
            shown_by=_NOISY_SELECTION if measure == "regret" else None,
        )
        for measure in _WORDS
    ),
    *(
        PaperClaim(
            f"noisy-control-{measure}",
            f"Control (not in the paper): rich queries {_WORDS[measure]} than comparison-only "
            f"queries answered with the rich block's beta_c = {PILOT_BETA_C_RICH:g}, i.e. the "
            "feature answers help beyond the pilot's more accurate rich-block comparisons.",
            "not tested in the paper",
            "noisy",
            ("comparison-betac=5.65", "rich"),
            (measure,),
            _direction(measure),
            1e-4,
            cause="method property",
            shown_by=_NOISY_SELECTION,
        )
        for measure in ("p_truth", "close_mass")
    ),
    PaperClaim(
        "fig4-converges-faster",
        "With Fig. 4's noise as the authors' code sets it (comparison-only beta_c = "
        f"{AUTHORS_BETA_C_COMPARISON:g}; rich beta_c = {AUTHORS_BETA_C_RICH:g}, beta_f = "
        f"{AUTHORS_BETA_F:g}), rich queries concentrate the belief near theta_GT faster than "
        "comparison-only queries.",
        "Fig. 4 scatter (qualitative)",
        "noisy_fig4",
        ("comparison", "rich"),
        ("close_mass",),
        "higher",
        0.05,
    ),
    PaperClaim(
        "fig4-caption-converges-faster",
        "The same with Fig. 4's caption read literally (comparison-only beta_c = "
        f"{FIG4_BETA_C_COMPARISON:g}, rich beta_c = {FIG4_BETA_C_RICH:g}).",
        "Fig. 4 scatter (qualitative)",
        "noisy_fig4_caption",
        ("comparison", "rich"),
        ("close_mass",),
        "higher",
        0.05,
        # The caption's superscripts are swapped relative to the text's pilot values
        # (1.6 and 5.65) and the authors' code (2 and 5).
        cause="authors' setting",
        shown_by=(
            "richpref simulate noisy_fig4_caption --scale paper (caption: comparison beta_c = "
            f"{FIG4_BETA_C_COMPARISON:g}, rich {FIG4_BETA_C_RICH:g}) against richpref simulate "
            f"noisy_fig4 --scale paper (code: {AUTHORS_BETA_C_COMPARISON:g}, "
            f"{AUTHORS_BETA_C_RICH:g}): arms comparison, rich"
        ),
    ),
    PaperClaim(
        "sweep-interpolates",
        "As the simulated beta_f goes from 0 to inf, rich-query performance interpolates between "
        "comparison-only and oracle performance.",
        "Fig. 5: monotone improvement from the comparison-only level to the oracle level",
        "beta_sweep",
        (
            "comparison",
            *(f"rich-betaf_s={b}" for b in ("0", "0.5", "1", "2.5", "5", "10", "inf")),
            "rich-oracle",
        ),
        ("close_mass", "p_truth"),
        "between",
        parameter="beta_f_s",
        # A learner that models feature answers with beta_f_m = 2.5 discounts perfect ones:
        # the sweep rises from the comparison-only level but stops short of the oracle model.
        cause="method property",
        shown_by=(
            "richpref simulate beta_sweep --scale paper: arm rich-betaf_s=inf (model beta_f = "
            f"{NOISY_BETA_F:g}) against rich-oracle (model beta_f = inf)"
        ),
    ),
    *(
        PaperClaim(
            f"sweep-lower-betaf-{low}",
            "Fig. 5: rich-query performance does not decrease significantly when the users' "
            f"beta_f is {low} rather than the model's {NOISY_BETA_F:g} (equivalent within a "
            "tenth of the range from comparison-only to oracle rich queries that the sweep "
            "interpolates over).",
            "'The algorithm performance does not decrease significantly with lower values of "
            "beta_f' (no test given)",
            "beta_sweep",
            ("rich-betaf_s=2.5", f"rich-betaf_s={low}"),
            ("close_mass", "p_truth"),
            "equivalent",
            0.05,
            alpha_source="conventional (the paper gives no test)",
            margin_arms=("comparison", "rich-oracle"),
        )
        for low in ("1", "0.5")
    ),
    PaperClaim(
        "skip-modeled-like-comparison",
        "With the skip modelled (eq. 10), rich-query performance is comparable with "
        "comparison-only queries (equivalent within a tenth of what feature answers gain when "
        "users never skip).",
        "'This performance is comparable with the case when no feature query is made' "
        "(no test given)",
        "skip",
        ("comparison", "skip-modeled"),
        ("close_mass", "p_truth"),
        "equivalent",
        0.05,
        alpha_source="conventional (the paper gives no test)",
        margin_arms=("comparison", "no-skip"),
    ),
    PaperClaim(
        "skip-helps",
        "Allowing users to say 'I don't know' helps: more mass near theta_GT than answering "
        "every feature query.",
        "close-theta mass 0.8 vs 0.6; P(theta_GT) 0.016 vs 0.012 after 40 queries (one truth)",
        "skip",
        ("no-skip", "skip-allowed"),
        ("close_mass",),
        "higher",
        0.05,
        paper_values=(("close_mass no-skip", 0.6), ("close_mass skip-allowed", 0.8)),
        cause="method property",
        shown_by=_SKIP_RULE,
        needs_skips=True,
    ),
    PaperClaim(
        "skip-allowed-p-truth",
        "Allowing skips raises P(theta_GT).",
        "0.012 -> 0.016 after 40 queries (one truth)",
        "skip",
        ("no-skip", "skip-allowed"),
        ("p_truth",),
        "higher",
        0.05,
        paper_values=(("p_truth no-skip", 0.012), ("p_truth skip-allowed", 0.016)),
        cause="method property",
        shown_by=_SKIP_RULE,
        needs_skips=True,
    ),
    PaperClaim(
        "skip-modeling-hurts",
        "Modelling skips in the learner (skip-aware objective, eq. 10) hurts compared with "
        "allowing but not modelling them.",
        "close-theta mass 0.23 vs 0.9; P(theta_GT) 0.003 vs 0.016 (one truth)",
        "skip",
        ("skip-allowed", "skip-modeled"),
        ("close_mass",),
        "lower",
        0.05,
        paper_values=(
            ("close_mass skip-allowed", 0.9),
            ("close_mass skip-modeled", 0.23),
            ("p_truth skip-allowed", 0.016),
            ("p_truth skip-modeled", 0.003),
        ),
        # The skip-aware objective picks queries users answer (1 % skipped); why the paper's
        # learner lost so much is not settled.
        cause="undetermined",
        shown_by="richpref simulate skip --scale paper: arms skip-allowed, skip-modeled",
    ),
    *(
        PaperClaim(
            f"pilot-queries-{name}",
            "Rich queries (volume removal) are queries with "
            + ("lower norms" if name == "low-norm" else "differences along fewer features")
            + " than comparison-only ones, in the authors' clip-normalised domain.",
            "Section 5.2: 'Our algorithm selects queries with low norms that differ along "
            "only very few features' (no test given)",
            "authors_noisy",
            ("comparison", "rich-plain-vr"),
            (measure,),
            "lower",
            0.05,
            alpha_source="conventional (the paper gives no test)",
        )
        for name, measure in (("low-norm", "query_norm"), ("few-features", "query_features"))
    ),
    PaperClaim(
        "skip-evidence-helps",
        "Control (not in the paper): with users who skip by eq. 8, a learner that also "
        "uses the skip itself as evidence (skip likelihood, epsilon_m = epsilon_s) assigns "
        "higher P(theta_GT) than one that only changes the query objective (eq. 10).",
        "not tested in the paper (its text updates a skip with P(c | theta) alone)",
        "skip_factorial",
        ("eq8-eq10", "eq8-eq10-lik"),
        ("p_truth",),
        "higher",
        0.05,
        needs_skips=True,
        alpha_source="conventional (not a claim of the paper)",
    ),
    PaperClaim(
        "skip-evidence-epsilon-mismatch-hurts",
        "Control (not in the paper): the skip likelihood with the authors' code's "
        "epsilon_m = 0.06 against users' epsilon_s = 0.066 assigns lower P(theta_GT) than "
        "with the users' own epsilon.",
        "not tested in the paper (a candidate mechanism for its 'modelling skips hurts')",
        "skip_factorial",
        ("eq8-eq10-lik", "eq8-eq10-lik-eps0.06"),
        ("p_truth",),
        "lower",
        0.05,
        alpha_source="conventional (not a claim of the paper)",
    ),
    PaperClaim(
        "skip-evidence-without-skips-hurts",
        "Control (not in the paper): with users who never skip, a learner that takes every "
        "named feature as evidence that the user would not have skipped (skip likelihood) "
        "assigns lower P(theta_GT) than the same learner without it (both eq. 10).",
        "not tested in the paper (a learner modelling a skip rule its users do not follow)",
        "skip_factorial",
        ("never-eq10", "never-eq10-lik"),
        ("p_truth",),
        "lower",
        0.05,
        alpha_source="conventional (not a claim of the paper)",
    ),
    PaperClaim(
        "skip-modeling-hurts-704",
        "In the authors' design for their skip result (one ground truth, near their weights "
        "row 704, 100 runs): with users who skip by eq. 8, the skip-aware objective (eq. 10) "
        "puts less mass near theta_GT than plain volume removal.",
        "close-theta mass 0.23 vs 0.9; P(theta_GT) 0.003 vs 0.016 (one truth)",
        "skip_factorial_704",
        ("eq8-vr", "eq8-eq10"),
        ("close_mass", "p_truth"),
        "lower",
        0.05,
        paper_values=(
            ("close_mass skip-allowed", 0.9),
            ("close_mass skip-modeled", 0.23),
            ("p_truth skip-allowed", 0.016),
            ("p_truth skip-modeled", 0.003),
        ),
        needs_skips=True,
    ),
    PaperClaim(
        "skip-evidence-epsilon-mismatch-hurts-704",
        "Control (not in the paper), at the authors' one truth: the skip likelihood with "
        "epsilon_m = 0.06 against users' epsilon_s = 0.066 assigns lower P(theta_GT) than "
        "with the users' own epsilon.",
        "not tested in the paper (a candidate mechanism for its 'modelling skips hurts')",
        "skip_factorial_704",
        ("eq8-eq10-lik", "eq8-eq10-lik-eps0.06"),
        ("p_truth",),
        "lower",
        0.05,
        alpha_source="conventional (not a claim of the paper)",
    ),
    *(
        PaperClaim(
            f"beta-online-{factor}x{'-ig' if suffix else ''}",
            f"Beyond the paper: with users at {factor}x the pilot's betas, a learner that "
            "learns beta online puts more mass near theta_GT than one with the pilot's betas "
            f"fixed ({'information gain' if suffix else 'volume removal'}).",
            "not in the paper",
            "beta_online",
            (f"user-{factor}x-fixed{suffix}", f"user-{factor}x-online{suffix}"),
            ("close_mass",),
            "higher",
            0.05,
            alpha_source="conventional (not a claim of the paper)",
        )
        for suffix in ("", "-information_gain")
        for factor in ("0.5", "1", "2")
    ),
    *_AUTHORS_CLAIMS,
)


def _replicated(claims: tuple[PaperClaim, ...]) -> tuple[PaperClaim, ...]:
    """Each pairwise claim on a preset that has a ``<preset>_domains`` twin, judged there."""
    from richpref.experiments.presets import PRESETS

    out = []
    for claim in claims:
        twin = PRESETS.get(f"{claim.preset}_domains")
        if twin is None or claim.direction not in ("higher", "lower"):
            continue
        if not set(claim.arms) <= {arm.name for arm in twin.arms}:
            continue
        out.append(
            dataclasses.replace(
                claim,
                id=f"{claim.id}-domains",
                statement=f"{claim.statement} (Across independent domain draws.)",
                preset=twin.name,
                cause=None,
                shown_by=None,
                alpha=max(claim.alpha, ALPHA_CONVENTIONAL),
                alpha_source=(
                    "conventional: with a few domain draws as the units the paper's level is "
                    "out of reach (p < .0001 needs |t| > 100 with 3 draws)"
                    if claim.alpha < ALPHA_CONVENTIONAL
                    else claim.alpha_source
                ),
            )
        )
    return tuple(out)


CLAIMS = (*CLAIMS, *_replicated(CLAIMS))
"""Every claim :func:`evaluate` checks, in report order; the ``-domains`` records judge a claim
again on its preset's domain draws (:data:`~richpref.experiments.presets.DOMAIN_REPLICATED`)."""
