"""Benchmark: queries synthesised through the simulator vs the best pool query (issue 13).

On the default (paper-sized) driving domain, beliefs are taken from pool learners after 0, 5,
10, 20 and 40 answers of noisy simulated users (the pilot's betas) for ``--truths`` ground
truths (the domain's first ones): the stated distribution of beliefs the gains are over. At
each belief, :class:`~richpref.driving.synthesis.QuerySynthesizer` synthesises one query and
the benchmark records:

* ``time``: per model (comparison, rich) and objective (information gain, volume removal) the
  first call (JIT compilation and run) and then the median seconds per synthesised query,
  split into the pool's warm-start scoring and the rest (the compiled ascent of every restart
  and the exact float64 scoring of the candidates); the objective reached over the best pool
  query's (relative gain: median, minimum, never below 0) and the share of beliefs where a
  synthesised query won.
* ``normalisation``: rich queries by information gain and by volume removal, with the pool's
  minimum-norm criterion (the default) and without it (``min_delta_norm=0``), under the
  default ``"unit"`` reading and under ``"clip"`` (the same pool, each difference divided by
  ``max(1, norm)``): the share of synthesised queries whose scaled difference is at most 0.1
  (what the pool drops as negligible), their median norm, the share a person can tell apart
  (the study's perceptibility criterion, one car length), and the gain; the pool's own
  queries for reference.
* ``steps``: the gain and time at 20, 60 and 150 Adam steps (the default is 60).

Usage: ``python benchmarks/bench_synthesis.py [--artifacts DIR] [--truths 3] [--case time
normalisation steps]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from _machine import machine

STEPS = (0, 5, 10, 20, 40)


def _beliefs(domain, model, truths: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Beliefs, asked masks and answer counts after ``STEPS`` answers of noisy users."""
    from richpref.experiments.users import SimulatedUser
    from richpref.learning import Learner

    out = []
    for i, truth in enumerate(domain.truths[:truths]):
        user = SimulatedUser(model, domain.hypotheses[truth], np.random.default_rng([13, i]))
        learner = Learner(domain.hypotheses, domain.delta_phi, model, "information_gain")
        for step in range(max(STEPS) + 1):
            if step in STEPS:
                out.append((learner.probabilities.copy(), learner.asked[0].copy(), step))
            query = learner.select()
            choice, feature = user.answer(domain.delta_phi[query])
            learner.observe(choice, None if feature < 0 else feature)
    return out


def _synthesise(synthesizer, beliefs) -> dict:
    """Times and gains of one synthesizer over ``beliefs`` (the first call timed apart)."""
    probs, asked, _ = beliefs[0]
    began = time.perf_counter()
    synthesizer.synthesize(probs, asked, rng=0)
    first = time.perf_counter() - began
    totals, pools, gains, won, queries = [], [], [], [], []
    answers = np.array([b[2] for b in beliefs])
    for i, (probs, asked, _) in enumerate(beliefs):
        began = time.perf_counter()
        synthesizer.pool_candidates(probs, asked)
        pools.append(time.perf_counter() - began)
        began = time.perf_counter()
        query = synthesizer.synthesize(probs, asked, rng=i)
        totals.append(time.perf_counter() - began)
        gains.append(query.objective / query.pool_objective - 1.0)
        won.append(query.synthesised)
        queries.append(query)
    return {
        "first_call_s": first,
        "median_s": float(np.median(totals)),
        "max_s": float(np.max(totals)),
        "pool_warm_start_s": float(np.median(pools)),
        "ascent_and_exact_s": float(np.median(totals) - np.median(pools)),
        "gain_median": float(np.median(gains)),
        "gain_q25": float(np.quantile(gains, 0.25)),
        "gain_q75": float(np.quantile(gains, 0.75)),
        "gain_mean": float(np.mean(gains)),
        "gain_min": float(np.min(gains)),
        "gain_max": float(np.max(gains)),
        "gain_median_by_answers": {
            str(step): float(np.median(np.array(gains)[answers == step]))
            for step in np.unique(answers).tolist()
        },
        "synthesised_share": float(np.mean(won)),
        "_queries": queries,
    }


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--truths", type=int, default=3)
    parser.add_argument(
        "--case",
        nargs="+",
        default=["time", "normalisation", "steps"],
        choices=["time", "normalisation", "steps"],
    )
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)

    from richpref.driving.perceptibility import (
        DomainPaths,
        PerceptibilityCriterion,
        perceptible_queries,
        visibility,
    )
    from richpref.driving.synthesis import QuerySynthesizer, SynthesisConfig
    from richpref.experiments.simulate import load_domain
    from richpref.learning import ObservationModel
    from richpref.paper import NOISY_BETA_F, PILOT_BETA_C_COMPARISON, PILOT_BETA_C_RICH

    domain, directory = load_domain("paper", args.artifacts)
    print(
        json.dumps(
            {
                "artifact": str(directory),
                "hypotheses": len(domain.hypotheses),
                "pool": int(domain.delta_phi.shape[0]),
            }
        ),
        flush=True,
    )
    rich = ObservationModel("rich", beta_c=PILOT_BETA_C_RICH, beta_f=NOISY_BETA_F)
    comparison = ObservationModel("comparison", beta_c=PILOT_BETA_C_COMPARISON)
    beliefs = {"rich": _beliefs(domain, rich, args.truths)}
    models = {"rich": rich, "comparison": comparison}
    report: dict = {"beliefs": len(beliefs["rich"]), "after_answers": list(STEPS)}
    scorers: dict = {}

    def synthesizer(model, acquisition, config=None, on=domain):
        """A synthesizer sharing one pool scorer (its table) per domain, model and objective."""
        from richpref.learning import PoolScorer

        key = (id(on), model, acquisition)
        if key not in scorers:
            scorers[key] = PoolScorer(on.hypotheses, on.delta_phi, model, acquisition)
        return QuerySynthesizer(on, model, acquisition, config=config, scorer=scorers[key])

    if "time" in args.case:
        beliefs["comparison"] = _beliefs(domain, comparison, args.truths)
        for name, model in models.items():
            for acquisition in ("information_gain", "volume_removal"):
                row = _synthesise(synthesizer(model, acquisition), beliefs[name])
                report[f"time/{name}/{acquisition}"] = _public(row)
                print(name, acquisition, json.dumps(_public(row)), flush=True)

    if "normalisation" in args.case:
        criterion = PerceptibilityCriterion()
        world = domain.config.world
        # The same pool under the "clip" reading: each difference divided by max(1, norm).
        clip = dataclasses.replace(
            domain, config=dataclasses.replace(domain.config, delta_normalization="clip")
        )
        pairs = domain.train_features[domain.query_env[:, None], domain.query_pair]
        clip = dataclasses.replace(clip, delta_phi=clip.query_delta(pairs[:, 0], pairs[:, 1]))
        readings = {
            "unit": (domain, beliefs["rich"]),
            "clip": (clip, _beliefs(clip, rich, args.truths)),
        }
        perceptible = perceptible_queries(domain, criterion, DomainPaths.of(domain))
        report["normalisation/pool"] = {
            "norm_at_most_0.1_share": float(np.mean(domain.delta_norm <= 0.1)),
            "median_norm": float(np.median(domain.delta_norm)),
            "perceptible_share": perceptible.size / domain.delta_phi.shape[0],
        }
        print("pool", json.dumps(report["normalisation/pool"]), flush=True)
        for reading, (on, at) in readings.items():
            for acquisition in ("information_gain", "volume_removal"):
                for label, config in (
                    ("criterion", SynthesisConfig()),
                    ("none", SynthesisConfig(min_delta_norm=0.0)),
                ):
                    row = _synthesise(synthesizer(rich, acquisition, config, on), at)
                    made = [q for q in row["_queries"] if q.synthesised]
                    norms = np.array([q.delta_norm for q in made] or [math.nan])
                    seen = np.array([math.nan])
                    if made:
                        states = np.stack([q.states(world) for q in made])
                        seen = criterion.passes(visibility(states[:, 0], states[:, 1]))
                    out = {
                        **_public(row),
                        "norm_at_most_0.1_share": float(np.mean(norms <= 0.1)),
                        "median_norm": float(np.median(norms)),
                        "perceptible_share": float(np.mean(seen)),
                    }
                    key = f"normalisation/{reading}/{acquisition}/{label}"
                    report[key] = out
                    print(key, json.dumps(out), flush=True)

    if "steps" in args.case:
        for steps in (20, 60, 150):
            config = dataclasses.replace(SynthesisConfig(), steps=steps)
            row = _public(
                _synthesise(synthesizer(rich, "information_gain", config), beliefs["rich"])
            )
            report[f"steps/{steps}"] = row
            print("steps", steps, json.dumps(row), flush=True)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
