"""The learned reward driving a policy: normalised true return after rich vs comparison queries.

Where the policy is a trajectory optimiser (the driving domain's, or the cross-entropy
optimiser of any other domain), the policy trained on a learned reward is the optimum stored
for the MAP hypothesis in each test situation (``Domain.test_features``), and the policy
trained on the true reward is the truth's own. This benchmark reports, beside the paper's
regret, the normalised return ``(learned - random) / (true - random)`` under the true reward
(:func:`richpref.learning.normalised_return`), the random policy being uniform random action
sequences (:func:`richpref.domains.build.random_test_features`).

Pool learners (``--acquisition``, volume removal by default, as the paper) ask ``rich`` or
``comparison`` queries of noisy simulated users (the pilot's betas, as the ``noisy`` preset),
for the domain's first ``--truths`` ground truths and ``--seeds`` user seeds each, all runs of
an arm in one batched learner. The unit of the comparison is the truth: each truth's measure
is its seeds' mean, and the table gives the mean over truths with its standard error across
them, and a paired t-test across truths of rich minus comparison.

With ``--demonstrations N``, each run first sees N demonstrations of its truth (a Boltzmann
demonstrator, ``--beta-d``, choosing among the plausible rewards' optima in a random training
situation; :mod:`richpref.learning.demonstration`) as the learners' prior, and the table
starts at 0 queries: what the demonstrations alone are worth.

Usage: ``python benchmarks/bench_policy.py [--artifacts DIR] [--domain DIR] [--truths 10]
[--seeds 3] [--acquisition volume_removal] [--random-samples 32] [--demonstrations 0]
[--beta-d 5]``; ``--domain`` is any built artifact (``pool build``), the paper's driving one
by default.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy import stats

from _machine import machine

AFTER = (5, 10, 20)


def demonstration_priors(domain, thetas: np.ndarray, count: int, beta_d: float) -> np.ndarray:
    """Each run's belief after ``count`` simulated demonstrations of its truth, ``(R, H)``."""
    from richpref.learning.demonstration import demonstration_prior, sample_demonstration

    rng = np.random.default_rng([17, count])
    alternatives = domain.train_features / domain.scale / domain.norm  # (E, K, d)
    priors = []
    for theta in thetas:
        demos = []
        for env in rng.integers(alternatives.shape[0], size=count):
            choices = alternatives[env]
            demos.append((choices, sample_demonstration(theta, choices, beta_d, rng)))
        priors.append(demonstration_prior(domain.hypotheses, demos, beta_d))
    return np.array(priors)


def run_arm(domain, model, acquisition: str, truths: np.ndarray, seeds: int, prior=None) -> dict:
    """MAP beliefs of every (truth, seed) run after each count in :data:`AFTER` (0 too)."""
    from richpref.experiments.users import answer_batch, make_users
    from richpref.learning import Learner

    thetas = np.repeat(domain.hypotheses[truths], seeds, axis=0)
    users = make_users(model, thetas, seed=[7, int(truths.size), seeds])
    learner = Learner(
        domain.hypotheses,
        domain.delta_phi,
        model,
        acquisition,
        num_runs=len(thetas),
        seed=3,
        prior=prior,
    )
    beliefs = {0: learner.probabilities.copy()}
    for step in range(1, max(AFTER) + 1):
        queries = learner.select()
        choices, features = answer_batch(users, domain.delta_phi[queries])
        learner.observe(choices, features)
        if step in AFTER:
            beliefs[step] = learner.probabilities.copy()
    return beliefs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    parser.add_argument("--domain", type=Path, default=None)
    parser.add_argument("--truths", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--acquisition", default="volume_removal")
    parser.add_argument("--random-samples", type=int, default=32)
    parser.add_argument("--demonstrations", type=int, default=0)
    parser.add_argument("--beta-d", type=float, default=5.0)
    args = parser.parse_args()
    print(json.dumps(machine()), flush=True)

    from richpref.domains import artifact
    from richpref.domains.build import random_test_features
    from richpref.learning import ObservationModel, normalised_return, regret
    from richpref.paper import NOISY_BETA_F, PILOT_BETA_C_COMPARISON, PILOT_BETA_C_RICH

    if args.domain is None:
        from richpref.experiments.simulate import load_domain

        domain, directory = load_domain("paper", args.artifacts)
    else:
        domain, directory = artifact.load(args.domain), args.domain
    began = time.perf_counter()
    random = random_test_features(domain, args.random_samples, seed=11)
    random_s = time.perf_counter() - began
    truths = np.asarray(domain.truths[: args.truths])
    models = {
        "rich": ObservationModel("rich", beta_c=PILOT_BETA_C_RICH, beta_f=NOISY_BETA_F),
        "comparison": ObservationModel("comparison", beta_c=PILOT_BETA_C_COMPARISON),
    }
    thetas = np.repeat(domain.hypotheses[truths], args.seeds, axis=0)
    truth_features = domain.test_features[np.repeat(truths, args.seeds)]
    prior = None
    if args.demonstrations:
        prior = demonstration_priors(domain, thetas, args.demonstrations, args.beta_d)
    per_truth: dict = {}
    began = time.perf_counter()
    for arm, model in models.items():
        beliefs = run_arm(domain, model, args.acquisition, truths, args.seeds, prior)
        for step, probs in beliefs.items():
            measures = {
                "normalised_return": normalised_return(
                    probs, domain.test_features, thetas, truth_features, random
                ),
                "regret": regret(probs, domain.test_features, thetas, truth_features),
            }
            for name, values in measures.items():
                per_truth[arm, step, name] = np.nanmean(values.reshape(truths.size, -1), axis=1)
    learn_s = time.perf_counter() - began
    report = {
        "artifact": str(directory),
        "hypotheses": len(domain.hypotheses),
        "pool": int(domain.delta_phi.shape[0]),
        "test_situations": int(domain.test_features.shape[1]),
        "truths": int(truths.size),
        "seeds": args.seeds,
        "acquisition": args.acquisition,
        "demonstrations": args.demonstrations,
        "beta_d": args.beta_d,
        "random_features_s": round(random_s, 2),
        "learning_s": round(learn_s, 2),
        "rows": [],
    }
    for step in (0, *AFTER):
        for name in ("normalised_return", "regret"):
            rich, comparison = per_truth["rich", step, name], per_truth["comparison", step, name]
            test = stats.ttest_rel(rich, comparison, nan_policy="omit")
            report["rows"].append(
                {
                    "after": step,
                    "measure": name,
                    "rich": round(float(np.nanmean(rich)), 4),
                    "rich_se": round(float(stats.sem(rich, nan_policy="omit")), 4),
                    "comparison": round(float(np.nanmean(comparison)), 4),
                    "comparison_se": round(float(stats.sem(comparison, nan_policy="omit")), 4),
                    "paired_t_p": round(float(test.pvalue), 4),
                }
            )
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
