"""The demo: oracle and noisy simulated users teaching the random toy domain.

Four conditions (comparison-only vs rich queries, each with an oracle and with a noisy user at
the paper's pilot-estimated noise), every run advanced together by one batched learner, and
the four measures averaged over runs after every query.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from richpref.experiments.users import answer_batch, make_users
from richpref.learning import Learner, ObservationModel, all_measures
from richpref.toy import ToyDomain, make_toy_domain

MEASURES = ("p_truth", "close_mass", "map_alignment", "regret")


@dataclass(frozen=True)
class Condition:
    """One arm: how the simulated user answers and how the learner models it."""

    name: str
    user: ObservationModel
    learner: ObservationModel
    acquisition: str = "volume_removal"


def demo_conditions() -> list[Condition]:
    """The oracle (beta = inf) and noisy (beta_c = 1.6 / 5.65, beta_f = 2.5) arms."""
    inf = math.inf
    oracle_c = ObservationModel("comparison", beta_c=inf)
    oracle_r = ObservationModel("rich", beta_c=inf, beta_f=inf)
    noisy_c = ObservationModel("comparison", beta_c=1.6)
    noisy_r = ObservationModel("rich", beta_c=5.65, beta_f=2.5)
    return [
        Condition("oracle comparison", oracle_c, oracle_c),
        Condition("oracle rich", oracle_r, oracle_r),
        Condition("noisy comparison", noisy_c, noisy_c),
        Condition("noisy rich", noisy_r, noisy_r),
    ]


def run_condition(
    condition: Condition, domain: ToyDomain, *, num_queries: int, num_runs: int, seed: int
) -> dict[str, np.ndarray]:
    """Runs ``num_runs`` runs of one condition, cycling through the domain's ground truths.

    Returns:
        Each measure's values, shape ``(num_queries + 1, num_runs)`` (row t: after t answers).
    """
    truth_index = domain.truths[np.arange(num_runs) % domain.truths.size]
    users = make_users(condition.user, domain.hypotheses[truth_index], seed)
    learner = Learner(
        domain.hypotheses,
        domain.delta_phi,
        condition.learner,
        condition.acquisition,
        num_runs=num_runs,
        seed=seed,
    )
    history = {name: [] for name in MEASURES}

    def record() -> None:
        values = all_measures(
            learner.probabilities, domain.hypotheses, truth_index, domain.test_features
        )
        for name in MEASURES:
            history[name].append(values[name])

    record()
    for _ in range(num_queries):
        queries = learner.select()
        choices, features = answer_batch(users, domain.delta_phi[queries])
        learner.observe(choices, features)
        record()
    return {name: np.array(values) for name, values in history.items()}


def run_demo(
    *,
    num_queries: int = 20,
    num_runs: int = 20,
    seed: int = 0,
    domain: ToyDomain | None = None,
    on_condition: Callable[[Condition], None] | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Runs every demo condition on the toy domain.

    Args:
        num_queries: answers per run.
        num_runs: runs per condition (ground truths cycle through the domain's).
        seed: seeds the domain (unless given) and the users.
        domain: the domain; a default toy domain from ``seed`` if omitted.
        on_condition: called after each condition finishes (for progress display).

    Returns:
        ``{condition name: {measure: (num_queries + 1, num_runs) array}}``.
    """
    domain = domain or make_toy_domain(seed=seed)
    results = {}
    for index, condition in enumerate(demo_conditions()):
        results[condition.name] = run_condition(
            condition, domain, num_queries=num_queries, num_runs=num_runs, seed=seed + index
        )
        if on_condition is not None:
            on_condition(condition)
    return results
