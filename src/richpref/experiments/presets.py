"""The paper's simulation experiments as named, documented configurations (Sections 4-5).

Each preset (:data:`PRESETS`) is a :class:`~richpref.experiments.arms.Preset`: arms
(:class:`~richpref.experiments.arms.Arm`: how the simulated user answers and how the learner
models it) run on the same ground truths, seeds and number of queries, at a ``quick`` scale
(minutes, small domain) or the ``paper`` scale (the paper's numbers), on the driving domain of
:func:`domain_config`. The types live in :mod:`~richpref.experiments.arms` and are re-exported.

The module is one piece above 500 lines because it is the catalog: one record per preset,
read as a table, with the claims' records (:mod:`~richpref.experiments.claim_records`) citing
its arms by name; there is no logic here beyond building the records.
"""

from __future__ import annotations

import dataclasses
import math

from richpref.authors import (
    AUTHORS_BETA_C_COMPARISON,
    AUTHORS_BETA_C_RICH,
    AUTHORS_BETA_F,
    AUTHORS_EPSILON,
    AUTHORS_ORACLE_BETA,
    AUTHORS_SWEEP_BETA_C,
    AUTHORS_SWEEP_BETA_F_USER,
)
from richpref.driving.pool import DomainConfig, OptimizerConfig
from richpref.driving.synthesis import SynthesisConfig
from richpref.experiments.arms import (  # re-exported: the presets' types
    READINGS,
    SCALES,
    Arm,
    Preset,
    Reading,
    Scale,
    TruthSource,
    stable_hash,
)
from richpref.learning import AcquisitionName, ObservationModel
from richpref.paper import (
    FIG4_BETA_C_COMPARISON,
    FIG4_BETA_C_RICH,
    NOISY_BETA_F,
    PILOT_BETA_C_COMPARISON,
    PILOT_BETA_C_RICH,
    PILOT_EPSILON,
)

__all__ = [
    "AUTHORS_TRUTH_704",
    "BETA_FACTORS",
    "DOMAIN_REPLICATED",
    "INF",
    "PRESETS",
    "QUICK_DOMAIN",
    "READINGS",
    "SCALES",
    "SKIP_LAPSE",
    "SKIP_LEARNERS",
    "SKIP_USERS",
    "SPHERE_PARTICLES",
    "SYNTHESIS",
    "Arm",
    "Preset",
    "Reading",
    "Scale",
    "TruthSource",
    "authors_domain",
    "domain_config",
    "get_preset",
    "stable_hash",
]

INF = math.inf
SPHERE_PARTICLES = 250
"""Particles of preset ``off_grid``'s particle arms: the most whose step is no slower than the
exact grid's with oracle users on the paper domain (0.105 s vs 0.124 s; with noisy users the
grid's step is 0.040 s and no particle count matches it: 250 take 0.102 s;
``benchmarks/bench_particles.py``)."""
SYNTHESIS = SynthesisConfig()
"""The settings of the synthesising arms of presets ``synthesis_oracle`` and ``synthesis_noisy``."""
BETA_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""The grid of the online-beta learners of preset ``beta_online``: the pilot's betas times these."""


def _rich(beta_c: float, beta_f: float, epsilon: float | None = None) -> ObservationModel:
    return ObservationModel("rich", beta_c=beta_c, beta_f=beta_f, epsilon=epsilon)


def _comparison(beta_c: float) -> ObservationModel:
    return ObservationModel("comparison", beta_c=beta_c)


def _same(
    name: str, model: ObservationModel, acquisition: AcquisitionName = "volume_removal"
) -> Arm:
    return Arm(name, model, model, acquisition)


def _with_extras(arms: list[Arm]) -> tuple[Arm, ...]:
    """Adds information-gain and random-selection twins of every volume-removal arm."""
    extra = []
    for arm in arms:
        for acquisition in ("information_gain", "random"):
            extra.append(
                dataclasses.replace(arm, name=f"{arm.name}-{acquisition}", acquisition=acquisition)
            )
    return (*arms, *extra)


def _synthesis_arms(comparison: ObservationModel, rich: ObservationModel) -> tuple[Arm, ...]:
    """Pool and synthesised twins of comparison and rich queries, by volume removal and IG."""
    arms = []
    for query, model in (("comparison", comparison), ("rich", rich)):
        for acquisition, suffix in (
            ("volume_removal", ""),
            ("information_gain", "-information_gain"),
        ):
            arms.append(Arm(f"{query}{suffix}", model, model, acquisition))
            arms.append(
                Arm(f"{query}{suffix}-synthesised", model, model, acquisition, synthesis=SYNTHESIS)
            )
    return tuple(arms)


SKIP_USERS = ("never", "eq8")
"""The skip factorial's users: they never skip, or skip by eq. 8 at the pilot's epsilon_s."""
SKIP_LEARNERS = ("vr", "eq10", "eq10-lik", "eq10-lik-eps0.06")
"""The skip factorial's learners: plain volume removal (eq. 7, skips not modelled); the
skip-aware objective (eq. 10, epsilon_m = epsilon_s), which changes only the query choice; the
same with the skip as evidence in the update (``ObservationModel.skip_likelihood``); and that
with the authors' code's epsilon_m = 0.06 against the users' 0.066."""
SKIP_LAPSE = 1e-6
"""The skip factorial's lapse in the skip likelihood (``ObservationModel.skip_lapse``): with
epsilon_m = 0.06 against the users' 0.066, every hypothesis can contradict a skip (a quick-scale
run did, and eq. 8's exact indicator leaves no belief); each contradiction still costs a
hypothesis a factor of a million."""


AUTHORS_TRUTH_704 = (0.75, -0.5, 0.5, -0.75, -1.0, 0.5, -0.5)
"""Row 704 of the authors' ``weights2000.npy`` (raw grid weights: lanes, fences, road, cars,
speed, rightlane, reverse), one of their 20 hard-coded ground truths and the one truth of a
100-run execution of their noisy and skip scripts (``docs/authors-code.md``). Our grid is
another draw of 2000 plausible grid points and does not hold this one: preset
``skip_factorial_704`` runs at the hypothesis nearest to it (cosine 0.992 on the paper's domain)."""


def _skip_factorial(beta_c: float, beta_f: float) -> tuple[Arm, ...]:
    """Every (user skip rule, learner) pair of :data:`SKIP_USERS` x :data:`SKIP_LEARNERS`."""
    never = _rich(beta_c, beta_f)
    eq8 = _rich(beta_c, beta_f, PILOT_EPSILON)
    with_evidence = dataclasses.replace(eq8, skip_likelihood=True, skip_lapse=SKIP_LAPSE)
    learners = {
        "vr": (never, "volume_removal"),
        "eq10": (eq8, "skip_volume_removal"),
        "eq10-lik": (with_evidence, "skip_volume_removal"),
        "eq10-lik-eps0.06": (
            dataclasses.replace(with_evidence, epsilon=AUTHORS_EPSILON),
            "skip_volume_removal",
        ),
    }
    return tuple(
        Arm(f"{user_name}-{name}", user, learner, acquisition)
        for user_name, user in (("never", never), ("eq8", eq8))
        for name, (learner, acquisition) in learners.items()
    )


def _presets() -> dict[str, Preset]:
    beta_c1, beta_c2, beta_f = PILOT_BETA_C_COMPARISON, PILOT_BETA_C_RICH, NOISY_BETA_F
    oracle_c, oracle_r = _comparison(INF), _rich(INF, INF)
    noisy_c, noisy_r = _comparison(beta_c1), _rich(beta_c2, beta_f)
    fig4_c, fig4_r = _comparison(FIG4_BETA_C_COMPARISON), _rich(FIG4_BETA_C_RICH, beta_f)
    code_c = _comparison(AUTHORS_BETA_C_COMPARISON)
    code_r = _rich(AUTHORS_BETA_C_RICH, AUTHORS_BETA_F)
    code_skip = _rich(AUTHORS_BETA_C_RICH, AUTHORS_BETA_F, AUTHORS_EPSILON)
    big = AUTHORS_ORACLE_BETA
    skipping = _rich(beta_c2, beta_f, PILOT_EPSILON)
    sweep = (0.0, 0.5, 1.0, 2.5, 5.0, 10.0, INF)
    presets = [
        Preset(
            "oracle",
            "Oracle users (beta_s = beta_m = inf): comparison-only vs rich queries (Fig. 2).",
            _with_extras([_same("comparison", oracle_c), _same("rich", oracle_r)]),
            {"quick": Scale(6, 1, 30), "paper": Scale(20, 1, 40)},
        ),
        Preset(
            "noisy",
            "Noisy users at the pilot-estimated noise, modelled exactly: comparison-only "
            f"beta_c = {beta_c1:g}; rich beta_c = {beta_c2:g}, beta_f = {beta_f:g} (Fig. 3).",
            (
                *_with_extras([_same("comparison", noisy_c), _same("rich", noisy_r)]),
                # A control the paper does not run: comparison-only queries answered as
                # accurately as the rich block's comparisons, to separate the feature answers'
                # contribution from the pilot's higher beta_c for rich queries.
                _same("comparison-betac=5.65", _comparison(beta_c2)),
                # Another: users (and the model) naming a feature whose weighted difference
                # favours their choice (the sign-consistent score described after eq. 5),
                # which tells the learner the sign of a weight as well as its size.
                _same("rich-signed", dataclasses.replace(noisy_r, feature_score="signed")),
                # An ablation of eq. 7: rich queries chosen by the disagreement part of the
                # expected volume removed alone, without its answer-noise part.
                _same("rich-disagreement", noisy_r, "disagreement"),
            ),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 100, 40)},
        ),
        Preset(
            "noisy_fig4",
            "The noisy scatter figure (Fig. 4) with the betas the authors' code runs: "
            f"comparison-only beta_c = {AUTHORS_BETA_C_COMPARISON:g}, rich beta_c = "
            f"{AUTHORS_BETA_C_RICH:g}, beta_f = {AUTHORS_BETA_F:g} (the caption's '5 and 2' "
            "with the code's assignment).",
            (_same("comparison", code_c), _same("rich", code_r)),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 50, 40)},
        ),
        Preset(
            "noisy_fig4_caption",
            "Fig. 4's caption read literally: beta^c1 = "
            f"{FIG4_BETA_C_COMPARISON:g} for comparison-only and beta^c2 = {FIG4_BETA_C_RICH:g} "
            f"for rich queries, beta_f = {beta_f:g} (the text's definition of c1 and c2; "
            "the reverse of the pilot's ordering and of the authors' code).",
            (_same("comparison", fig4_c), _same("rich", fig4_r)),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 50, 40)},
        ),
        Preset(
            "beta_sweep",
            f"The simulated user's beta_f from 0 to inf with the model's beta_f = {beta_f:g} and "
            "noise-free comparisons (beta_c = inf for user and model); comparison-only and "
            "oracle rich queries for reference (Fig. 5).",
            (
                _same("comparison", oracle_c),
                *(Arm(f"rich-betaf_s={b:g}", _rich(INF, b), _rich(INF, beta_f)) for b in sweep),
                _same("rich-oracle", oracle_r),
            ),
            {"quick": Scale(6, 3, 30), "paper": Scale(20, 20, 40)},
        ),
        Preset(
            "skip",
            f"'I don't know' (Figs. 6-7): noisy users (beta_c = {beta_c2:g}, beta_f = {beta_f:g}) "
            f"who never skip, who skip with epsilon_s = {PILOT_EPSILON:g}, and the same with a "
            "learner that models skipping (epsilon_m = epsilon_s, skip-aware objective eq. 10); "
            f"comparison-only queries (beta_c = {beta_c1:g}) for reference.",
            (
                _same("no-skip", noisy_r),
                Arm("skip-allowed", skipping, noisy_r),
                Arm("skip-modeled", skipping, skipping, "skip_volume_removal"),
                # the paper's "comparable with the case when no feature query is made"
                _same("comparison", noisy_c),
            ),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 25, 40)},
        ),
        Preset(
            "skip_factorial",
            "'I don't know', every combination: users who never skip or skip by eq. 8 "
            f"(epsilon_s = {PILOT_EPSILON:g}; beta_c = {beta_c2:g}, beta_f = {beta_f:g}) x "
            "learners with plain volume removal, the skip-aware objective (eq. 10, "
            "epsilon_m = epsilon_s), eq. 10 with the skip as evidence in the update, and that "
            f"with the authors' code's epsilon_m = {AUTHORS_EPSILON:g}.",
            _skip_factorial(beta_c2, beta_f),
            # 5 seeds per truth at paper scale (the truth is the unit): with the skip
            # likelihood the belief concentrates without exact zeros, and every step of a
            # 100-run task re-scores near-ties in float64 (over 5 minutes a task).
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 5, 40)},
        ),
        Preset(
            "skip_factorial_704",
            "The skip factorial in the authors' design for their skip figures: one ground "
            "truth (the hypothesis nearest to their weights row 704), 100 repetitions, judged "
            "with the run as the unit (a claim about this truth alone).",
            _skip_factorial(beta_c2, beta_f),
            {"quick": Scale(1, 20, 30), "paper": Scale(1, 100, 40)},
            reproduce=("paper",),
            truth_weights=(AUTHORS_TRUTH_704,),
        ),
        Preset(
            "beta_online",
            "Users noisier or more careful than the pilot (their betas 0.5x, 1x and 2x the "
            f"pilot's rich beta_c = {beta_c2:g}, beta_f = {beta_f:g}): a learner with the "
            "pilot's betas fixed vs one that learns beta online (a joint belief over "
            f"beta = the pilot's x {{{', '.join(f'{f:g}' for f in BETA_FACTORS)}}}, "
            "log-normal prior around the pilot's); queries by volume removal and by "
            "information gain.",
            tuple(
                Arm(
                    f"user-{factor:g}x-{kind}{suffix}",
                    _rich(beta_c2 * factor, beta_f * factor),
                    noisy_r,
                    acquisition,
                    beta_factors=None if kind == "fixed" else BETA_FACTORS,
                )
                # Information gain beside volume removal: volume removal rewards answer
                # noise, so its choice of queries depends on beta itself.
                for acquisition, suffix in (
                    ("volume_removal", ""),
                    ("information_gain", "-information_gain"),
                )
                for factor in (0.5, 1.0, 2.0)
                for kind in ("fixed", "online")
            ),
            # The truth is the unit: 2 seeds per truth at the quick scale and 3 at the paper's
            # (4 and 5 before the information-gain arms doubled the arms).
            {"quick": Scale(6, 2, 40), "paper": Scale(20, 3, 40)},
        ),
        Preset(
            "off_grid",
            "Ground truths off the grid (uniform on the part of the sphere where each weight "
            "has the sign every hypothesis gives it), rich queries: the exact "
            f"belief over the grid's hypotheses vs {SPHERE_PARTICLES} particles (the grid's "
            "time per step with oracle users), for oracle users and for noisy ones at the "
            "pilot's betas. "
            "The oracle users' learners model beta = "
            f"{big:g}: with the truth off the grid, an exact-oracle belief over a finite grid "
            "soon has no hypothesis left that agrees with every answer.",
            (
                Arm("oracle-grid", oracle_r, _rich(big, big)),
                Arm("oracle-particles", oracle_r, _rich(big, big), num_particles=SPHERE_PARTICLES),
                _same("noisy-grid", noisy_r),
                Arm("noisy-particles", noisy_r, noisy_r, num_particles=SPHERE_PARTICLES),
            ),
            {"quick": Scale(6, 1, 30), "paper": Scale(20, 1, 40)},
            truths="cone",
        ),
        *(
            Preset(
                f"synthesis_{users}",
                f"Queries synthesised through the simulator vs the pool's, {description}: "
                "comparison and rich queries, by information gain and by volume removal; the "
                "synthesis starts from the best pool queries and random controls "
                "(richpref.driving.synthesis) and never asks a query the learner scores below "
                "the best pool query's.",
                _synthesis_arms(comparison, rich),
                scales,
                # At paper scale each synthesised query takes ~0.8 s: hours, not minutes.
                reproduce=("quick",),
            )
            for users, description, comparison, rich, scales in (
                (
                    "oracle",
                    "oracle users (the learners model beta = inf; the gradient follows a "
                    "surrogate with beta = 20)",
                    oracle_c,
                    oracle_r,
                    {"quick": Scale(6, 1, 20), "paper": Scale(20, 1, 40)},
                ),
                (
                    "noisy",
                    f"noisy users (comparison-only beta_c = {beta_c1:g}; rich beta_c = "
                    f"{beta_c2:g}, beta_f = {beta_f:g}; user = model)",
                    noisy_c,
                    noisy_r,
                    {"quick": Scale(6, 2, 20), "paper": Scale(20, 10, 40)},
                ),
            )
        ),
        # The authors' code's reading: their domain units and betas (richpref.authors).
        Preset(
            "authors_oracle",
            "The authors' reading of the oracle runs: noise-free answers (argmax), the model's "
            f"beta_c = beta_f = {big:g} (not an exact oracle), on the authors' domain.",
            (
                Arm("comparison", oracle_c, _comparison(big)),
                Arm("rich", oracle_r, _rich(big, big)),
                Arm("comparison-information_gain", oracle_c, _comparison(big), "information_gain"),
                Arm("rich-information_gain", oracle_r, _rich(big, big), "information_gain"),
            ),
            {"quick": Scale(6, 1, 30), "paper": Scale(20, 1, 40)},
            reading="authors",
        ),
        Preset(
            "authors_noisy",
            "The authors' reading of the noisy runs (Figs. 3-4): comparison-only beta_c = "
            f"{AUTHORS_BETA_C_COMPARISON:g} (baseline.py); rich queries as cirlf_eps.py runs "
            f"them, beta_c = {AUTHORS_BETA_C_RICH:g}, beta_f = {AUTHORS_BETA_F:g}, its skip-aware "
            f"objective with epsilon = {AUTHORS_EPSILON:g} and a user who never skips (arm "
            "rich); the same betas by plain volume removal, which no committed script of "
            "theirs runs (arm rich-plain-vr); on the authors' domain.",
            (
                _same("comparison", code_c),
                Arm(
                    "rich",
                    code_skip,
                    code_skip,
                    "authors_code_skip_volume_removal",
                    user_skip_rule="authors-code",
                ),
                _same("rich-plain-vr", code_r),
                _same("comparison-information_gain", code_c, "information_gain"),
                _same("rich-information_gain", code_r, "information_gain"),
            ),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 20, 40)},
            reading="authors",
        ),
        Preset(
            "authors_beta_sweep",
            "The authors' reading of the beta_f sweep (Fig. 5): beta_c = "
            f"{AUTHORS_SWEEP_BETA_C:g} for user and model, the model's beta_f = "
            f"{AUTHORS_BETA_F:g}, the user's beta_f over the values their code lists; "
            "comparison-only (beta_c = 100) and oracle answers with the model's betas = 100 for "
            "reference; on the authors' domain.",
            (
                _same("comparison", _comparison(AUTHORS_SWEEP_BETA_C)),
                *(
                    Arm(
                        f"rich-betaf_s={b:g}",
                        _rich(AUTHORS_SWEEP_BETA_C, b),
                        _rich(AUTHORS_SWEEP_BETA_C, AUTHORS_BETA_F),
                    )
                    for b in AUTHORS_SWEEP_BETA_F_USER
                ),
                Arm("rich-oracle", oracle_r, _rich(big, big)),
            ),
            # 2 seeds per truth at paper scale: with beta = 100 models the belief collapses
            # without reaching exact zeros, so every step re-scores the whole pool in float64
            # (near-ties); 100-run tasks took about 5 minutes each.
            {"quick": Scale(6, 3, 30), "paper": Scale(20, 2, 40)},
            reading="authors",
        ),
        Preset(
            "authors_skip",
            "The authors' reading of 'I don't know' (Figs. 6-7): beta_c = "
            f"{AUTHORS_BETA_C_RICH:g}, beta_f = {AUTHORS_BETA_F:g}, epsilon = "
            f"{AUTHORS_EPSILON:g}; users skip by the authors' code's test (which never fires "
            "at these settings); the learner models skips with the authors' code's objective "
            "or with eq. 10; on the authors' domain.",
            (
                _same("no-skip", code_r),
                Arm("skip-allowed", code_skip, code_r, user_skip_rule="authors-code"),
                Arm(
                    "skip-modeled",
                    code_skip,
                    code_skip,
                    "authors_code_skip_volume_removal",
                    user_skip_rule="authors-code",
                ),
                Arm(
                    "skip-modeled-eq10",
                    code_skip,
                    code_skip,
                    "skip_volume_removal",
                    user_skip_rule="authors-code",
                ),
            ),
            {"quick": Scale(6, 4, 30), "paper": Scale(20, 20, 40)},
            reading="authors",
        ),
    ]
    by_name = {p.name: p for p in presets}
    for base, arms, scales in DOMAIN_REPLICATED:
        spec = by_name[base]
        chosen = tuple(arm for arm in spec.arms if arm.name in arms)
        by_name[f"{base}_domains"] = Preset(
            f"{base}_domains",
            f"{spec.description} Replicated over independent domain draws (the domain's "
            "seed and its ground truths), so that a method property can be told from one "
            "draw of the domain.",
            chosen,
            scales,
            spec.reading,
            spec.truths,
        )
    return by_name


DOMAIN_REPLICATED: tuple[tuple[str, tuple[str, ...], dict[str, Scale]], ...] = (
    ("oracle", ("comparison", "rich"), {"quick": Scale(6, 1, 30, 5), "paper": Scale(20, 1, 40, 3)}),
    *(
        (base, arms, {"quick": Scale(6, 2, 30, 5), "paper": Scale(20, 20, 40, 3)})
        for base, arms in (
            ("noisy", ("comparison", "rich")),
            ("noisy_fig4", ("comparison", "rich")),
            ("skip", ("no-skip", "skip-allowed", "skip-modeled")),
        )
    ),
)
"""The presets whose claims the quick and the paper scale disagree on, each rerun as
``<base>_domains`` on several domain draws (:attr:`Scale.domains`): 5 at the quick scale, 3
of the paper's size (fewer seeds per truth: the truth and the domain are the units)."""

PRESETS: dict[str, Preset] = _presets()


def get_preset(name: str) -> Preset:
    """A preset by name.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}.") from None


QUICK_DOMAIN = DomainConfig(
    num_train_envs=12,
    num_test_envs=5,
    test_starts_per_env=2,
    num_hypotheses=500,
    num_truths=20,
    min_plausible_fraction=0.9,
    scale_samples=500,
    optimizer=OptimizerConfig(num_restarts=2, num_samples=256),
)
"""The small driving domain of the ``quick`` scale (about 2000 queries, builds in ~20 s)."""


def authors_domain(base: DomainConfig) -> DomainConfig:
    """``base`` in the authors' code's units: their reading of "scaled delta_phi to norm <= 1".

    Rewards on raw features, differences divided by their fixed scales and then by
    ``max(1, |k|)``, their ``reverse`` feature (:mod:`richpref.driving.pool`,
    :mod:`richpref.driving.features`). Their learning scripts filter no query by size, but
    their pool generator keeps a pair only if ``|theta_0 . k| > 0.2`` for one fixed
    ``theta_0`` of theirs (``trajoptimize.py:92``); we keep pairs with ``|k| > 0.2``, the
    weakest filter theirs implies (``|theta_0 . k| <= |k|``). Without any filter a tenth of
    the pool has ``|k| < 0.002``, and volume removal asks only such queries (every hypothesis
    predicts every answer at chance, which maximises eq. 7) and never moves the belief.
    Plausible rewards need
    only 65 % of the training environments: on raw features, of 1000 candidates of the paper
    domain's 40 environments the best reaches 78 %, 148 reach 65 % and 6 reach 75 % (the
    authors chose their 19 by hand).
    """
    return dataclasses.replace(
        base,
        units="authors",
        delta_normalization="clip",
        min_delta_norm=0.2,
        min_plausible_fraction=0.65,
        world=dataclasses.replace(base.world, reverse_feature="authors"),
    )


def domain_config(scale: str, reading: str = "ours") -> DomainConfig:
    """The driving domain of a scale: :data:`QUICK_DOMAIN` or the paper-sized default.

    Args:
        scale: ``"quick"`` or ``"paper"``.
        reading: ``"ours"`` or ``"authors"`` (:func:`authors_domain` of the same sizes).
    """
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; choose one of {SCALES}.")
    if reading not in READINGS:
        raise ValueError(f"unknown reading {reading!r}; choose one of {READINGS}.")
    base = QUICK_DOMAIN if scale == "quick" else DomainConfig()
    return authors_domain(base) if reading == "authors" else base
