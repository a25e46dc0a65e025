"""How many pool queries a person can tell apart: the perceptibility criterion's pass rates.

For the quick and the default (paper) driving domains, the share of pool queries whose two
user cars get at least ``d`` apart at some time step, for several ``d`` around the default
(one car length, 0.09), with the quantiles of the largest separation and of each drive's
travel. The study shows only the queries passing the default. With ``--participants N``, N
simulated participants also take the study on the last scale's domain with and without the
filter, under volume removal and information gain, and the share of the asked queries below
one car length is reported. Travel is each drive's displacement, start to end; the share of
queries whose shorter drive travels at least ``d`` is reported for the same ``d``, and the
share passing both defaults (one car length each).

With ``--rendered``, the same for the frame-rendered domains of the examples (Pendulum-v1,
horizon 40; MountainCarContinuous-v0, horizon 80; the default ``FeatureDomainConfig``): the
share of each pool that passes the domain's default threshold (the median of its pool's
distances, :func:`~richpref.study._domains.default_min_distance`), and what the frames show:
for ``--sample`` queries on each side of the threshold, the largest share of pixels that
differ between the two trajectories' frames at one time, raw and with the study's trail.

Usage: ``python benchmarks/bench_perceptibility.py [--artifacts DIR] [--scales quick paper]
[--participants 10] [--rendered] [--sample 40]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from _machine import machine
from richpref.driving.perceptibility import (
    DomainPaths,
    PerceptibilityCriterion,
    perceptible_queries,
    visibility,
)
from richpref.driving.world import CAR_LENGTH, CAR_WIDTH
from richpref.experiments.simulate import load_domain
from richpref.study.config import StudyConfig
from richpref.study.db import open_database
from richpref.study.service import Study, export_tables
from richpref.study.simulate import participant_for, run_participant

THRESHOLDS = (0.01, CAR_WIDTH / 2, CAR_WIDTH, CAR_LENGTH, 1.5 * CAR_LENGTH, 2 * CAR_LENGTH)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--scales", nargs="+", default=["quick", "paper"])
    parser.add_argument("--participants", type=int, default=0)
    parser.add_argument("--rendered", action="store_true")
    parser.add_argument("--sample", type=int, default=40)
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)
    if args.rendered:
        print(json.dumps(rendered(args.artifacts, args.sample), indent=2))
        return
    report = {}
    for scale in args.scales:
        domain, _ = load_domain(scale, args.artifacts)
        start = time.perf_counter()
        paths = DomainPaths.of(domain)
        chosen = perceptible_queries(domain, PerceptibilityCriterion(), paths)
        seconds = time.perf_counter() - start
        everything = np.arange(domain.delta_phi.shape[0])
        measured = visibility(*paths.query(domain, everything))
        travel = np.minimum(measured.travel_a, measured.travel_b)
        quantiles = (0.1, 0.25, 0.5, 0.75, 0.9)
        report[scale] = {
            "pool_queries": int(everything.size),
            "study_queries": int(chosen.size),
            "rollouts_and_criterion_s": round(seconds, 2),
            "pass_share_by_min_separation": {
                f"{d:.4f}": round(float((measured.separation >= d).mean()), 3) for d in THRESHOLDS
            },
            "pass_share_by_min_travel": {
                f"{d:.4f}": round(float((travel >= d).mean()), 3) for d in THRESHOLDS
            },
            "pass_share_separation_only": round(
                float((measured.separation >= CAR_LENGTH).mean()), 3
            ),
            "separation_quantiles": dict(
                zip(
                    map(str, quantiles),
                    np.quantile(measured.separation, quantiles).round(3).tolist(),
                    strict=True,
                )
            ),
            "shorter_displacement_quantiles": dict(
                zip(
                    map(str, quantiles),
                    np.quantile(travel, quantiles).round(3).tolist(),
                    strict=True,
                )
            ),
            "correlation_separation_vs_scaled_delta_norm": round(
                float(np.corrcoef(measured.separation, domain.delta_norm)[0, 1]), 3
            ),
        }
    if args.participants:
        report["asked_without_and_with_the_filter"] = asked(
            domain, measured.separation, args.participants
        )
    print(json.dumps(report, indent=2))


def asked(domain, separation: np.ndarray, participants: int) -> dict:
    """How imperceptible the queries are that simulated participants are asked."""
    results = {}
    for objective in ("volume_removal", "information_gain"):
        for min_separation in (0.0, CAR_LENGTH):
            with tempfile.TemporaryDirectory() as tmp:
                engine, sessions = open_database(f"{tmp}/bench.db")
                config = StudyConfig(acquisition=objective, min_separation=min_separation)
                study = Study(domain, sessions, config)
                for k in range(participants):
                    run_participant(study, participant_for(domain, k))
                training = export_tables(sessions)["training"]
                engine.dispose()
            below = separation[training["query_index"].to_numpy()] < CAR_LENGTH
            results[f"{objective}, min_separation={min_separation}"] = {
                "asked": int(below.size),
                "share_below_one_car_length": round(float(below.mean()), 3),
                "by_block": training.assign(below=below)
                .groupby("block")["below"]
                .mean()
                .round(3)
                .to_dict(),
                "median_separation": round(
                    float(np.median(separation[training["query_index"].to_numpy()])), 3
                ),
            }
    return results


def pixel_share(domain, query: int, trail: bool) -> float:
    """The largest share of pixels differing (> 16 in a channel) between a query's frames."""
    from richpref.study._domains import downscaled, with_trail

    situation = int(domain.train_situations[domain.query_env[query]])
    pair = []
    for actions in domain.query_actions(query):
        frames = np.stack([downscaled(f) for f in domain.source.frames(situation, actions)])
        pair.append((with_trail(frames) if trail else frames).astype(np.int16))
    return float((np.abs(pair[0] - pair[1]).max(axis=-1) > 16).mean(axis=(1, 2)).max())


RENDERED = {"Pendulum-v1": ("PENDULUM", 40), "MountainCarContinuous-v0": ("MOUNTAIN_CAR", 80)}
"""The rendered domains measured, with their feature set and horizon (as in examples/)."""


def rendered(artifacts: Path, sample: int) -> dict:
    """Each rendered domain's default threshold, pass share, and pixel differences."""
    from richpref.domains import classic_control
    from richpref.domains.artifact import load_or_build
    from richpref.domains.build import FeatureDomainConfig
    from richpref.domains.gymnasium_source import GymnasiumSource
    from richpref.study._domains import FrameContent

    report = {}
    for env_id, (features, horizon) in RENDERED.items():
        source = GymnasiumSource(env_id, getattr(classic_control, features), horizon=horizon)
        start = time.perf_counter()
        domain, _, _ = load_or_build(source, FeatureDomainConfig(), artifacts)
        built = time.perf_counter() - start
        start = time.perf_counter()
        content = FrameContent(domain, StudyConfig(queries_per_block=1, validation_items=1))
        measured = time.perf_counter() - start
        distances = content.distances
        shown = distances >= content.min_distance
        rng = np.random.default_rng(0)

        sides = {}
        for name, mask in (("shown", shown), ("left_out", ~shown)):
            picked = rng.permutation(np.flatnonzero(mask))[:sample]
            raw = [pixel_share(domain, int(q), False) for q in picked]
            trailed = [pixel_share(domain, int(q), True) for q in picked]
            sides[name] = {
                "queries": int(picked.size),
                "median_pixel_share": round(float(np.median(raw)), 4),
                "median_pixel_share_with_trail": round(float(np.median(trailed)), 4),
            }
        report[env_id] = {
            "pool_queries": int(distances.size),
            "default_min_distance": round(content.min_distance, 4),
            "pass_share": round(float(shown.mean()), 3),
            "distance_quartiles": np.quantile(distances, [0.25, 0.5, 0.75]).round(4).tolist(),
            "build_s": round(built, 1),
            "distances_s": round(measured, 2),
            **sides,
        }
    return report


if __name__ == "__main__":
    main()
