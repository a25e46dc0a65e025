"""Benchmark: the exact 2000-point grid vs particle beliefs, ground truths off the grid.

Issue 12's comparison at equal time per step. Ground truths are drawn uniformly (``--source
cone``, the default: on the part of the sphere where each weight has the sign every hypothesis
gives it; ``sphere``: anywhere), with :func:`richpref.experiments.runner.sphere_truths`, so
that no hypothesis equals one. Users answer
rich queries on the paper-sized driving domain, and each learner asks 40 queries by volume
removal, one run at a time (one BLAS thread, as a study's server would):

* ``grid``: :class:`~richpref.learning.Learner` over the domain's 2000 hypotheses (its table
  cached);
* ``particles-N``: :class:`~richpref.learning.ParticleLearner` with ``N`` particles
  (resampling and Metropolis-Hastings rejuvenation; moments streamed through the compiled
  kernel, as the particles move).

For each learner and model (``oracle``: users with beta = inf, learners modelling beta =
100; ``noisy``: the pilot's rich betas for both) it prints the median time per step (select +
observe) and, after 40 answers, the MAP's alignment with the truth, the posterior mean's,
and the close mass, each the mean over the truths. "Equal time" compares the grid with the
largest ``N`` whose step is no slower.

Usage: ``python benchmarks/bench_particles.py [--artifacts DIR] [--source cone] [--truths 8]
[--queries 40] [--particles 100 250 500 1000]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from _machine import machine  # noqa: E402


def _run(learner, user, delta_phi, truth, queries: int) -> dict:
    from richpref.learning import close_mass

    times = []
    for _ in range(queries):
        start = time.perf_counter()
        query = learner.select()
        choice, feature = user.answer(delta_phi[query])
        learner.observe(choice, None if feature < 0 else feature)
        times.append(time.perf_counter() - start)
    probs, points = learner.probabilities, learner.hypotheses
    if hasattr(learner, "map_estimate"):
        estimate = learner.map_estimate
    else:
        estimate = points[int(np.argmax(probs))]
    mean = probs @ points
    return {
        "step_s": float(np.median(times)),
        "map_alignment": float(estimate @ truth),
        "mean_alignment": float(mean @ truth / max(np.linalg.norm(mean), 1e-300)),
        "close_mass": float(close_mass(probs, points, truth)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--truths", type=int, default=8)
    parser.add_argument("--queries", type=int, default=40)
    parser.add_argument("--particles", type=int, nargs="+", default=[100, 250, 500, 1000])
    parser.add_argument("--source", choices=["cone", "sphere"], default="cone")
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)

    from richpref.authors import AUTHORS_ORACLE_BETA
    from richpref.experiments.runner import hypothesis_signs, sphere_truths
    from richpref.experiments.simulate import load_domain
    from richpref.experiments.users import SimulatedUser
    from richpref.learning import Learner, ObservationModel, ParticleLearner, PoolScorer
    from richpref.paper import NOISY_BETA_F, PILOT_BETA_C_RICH

    domain, _ = load_domain("paper", args.artifacts)
    signs = hypothesis_signs(domain.hypotheses) if args.source == "cone" else None
    truths = sphere_truths(range(args.truths), domain.hypotheses.shape[1], signs)
    nearest = (truths @ domain.hypotheses.T).max(axis=1)
    report = {
        "source": args.source,
        "queries": args.queries,
        "truths": args.truths,
        "grid_nearest_alignment": float(nearest.mean()),
    }
    oracle = ObservationModel("rich", beta_c=math.inf, beta_f=math.inf)
    near = ObservationModel("rich", beta_c=AUTHORS_ORACLE_BETA, beta_f=AUTHORS_ORACLE_BETA)
    noisy = ObservationModel("rich", beta_c=PILOT_BETA_C_RICH, beta_f=NOISY_BETA_F)
    # (user, learner): an exact-oracle learner over a finite grid is soon left with no
    # hypothesis that agrees with every answer of a truth off the grid; it models beta = 100.
    models = {"oracle": (oracle, near), "noisy": (noisy, noisy)}
    for name, (user_model, model) in models.items():
        scorer = PoolScorer(domain.hypotheses, domain.delta_phi, model, "volume_removal")
        learners = {
            "grid": lambda seed, scorer=scorer, model=model: Learner(
                None, None, model, scorer=scorer, seed=seed
            )
        }
        for n in args.particles:
            learners[f"particles-{n}"] = lambda seed, n=n, model=model: ParticleLearner(
                domain.delta_phi, model, num_particles=n, seed=seed, kernel="jax"
            )
        rows = {}
        for label, make in learners.items():
            runs = []
            for i, truth in enumerate(truths):
                user = SimulatedUser(user_model, truth, np.random.default_rng([7, i]))
                runs.append(_run(make(i), user, domain.delta_phi, truth, args.queries))
            rows[label] = {key: float(np.mean([r[key] for r in runs])) for key in runs[0]}
            print(name, label, json.dumps(rows[label]), flush=True)
        grid = rows["grid"]
        equal = [k for k in rows if k != "grid" and rows[k]["step_s"] <= grid["step_s"]]
        best = max(equal, key=lambda k: int(k.split("-")[1])) if equal else None
        rows["equal_time"] = best
        fastest = min(
            (k for k in rows if k.startswith("particles")), key=lambda k: rows[k]["step_s"]
        )
        rows["fastest_particles_over_grid_time"] = rows[fastest]["step_s"] / grid["step_s"]
        report[name] = rows
    print(json.dumps(report))
    print("grid's nearest hypothesis to the truths, mean dot:", report["grid_nearest_alignment"])


if __name__ == "__main__":
    main()
