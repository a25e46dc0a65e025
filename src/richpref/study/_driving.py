"""The driving study's content: what a study on the driving domain shows, on its canvas.

:class:`DrivingContent` is the driving domain's extension point of the study's content seam
(:class:`~richpref.study._participants.StudyContent`'s "what to show"; any other domain's is
:class:`~richpref.study._domains.FrameContent`): the perceptible pool queries
(:mod:`~richpref.driving.perceptibility`), the validation situations (one start of each test
environment before any environment repeats), the drives as states the browser draws beside
the other car, the road's geometry, and the drives of synthesised queries rolled out from
their stored controls.
"""

from __future__ import annotations

import functools
import json

import numpy as np

from richpref.domains.domain import Domain
from richpref.driving import artifact
from richpref.driving.extension import driving_parts
from richpref.driving.perceptibility import DomainPaths, perceptible_queries, visibility
from richpref.driving.synthesis import SynthesizedQuery
from richpref.driving.world import CAR_LENGTH, CAR_WIDTH
from richpref.study._synthesis import stored_delta_phi, synthesised_text
from richpref.study.answers import Apartness
from richpref.study.config import FEATURE_LABELS, StudyConfig


def _states(array: np.ndarray) -> list[list[float]]:
    """A drive's states for JSON: float64, rounded to 6 decimals."""
    return np.round(np.asarray(array, dtype=np.float64), 6).tolist()


class DrivingContent:
    """What a study on the driving domain shows (module docstring).

    Args:
        domain: the built driving domain.
        config: the study's settings (its perceptibility criterion).
        report: called with the name of each start-up stage.

    Raises:
        ValueError: for ``min_distance`` (the driving criterion is ``min_separation`` and
            ``min_travel``), or more queries per block than pass the criterion.
    """

    def __init__(self, domain: Domain, config: StudyConfig, report=lambda stage: None) -> None:
        self.domain, self.config = domain, config
        self.parts = driving_parts(domain)
        if config.min_distance:
            raise ValueError(
                "min_distance applies to rendered domains; the driving study's criterion "
                "is min_separation and min_travel."
            )
        self.feature_names = tuple(domain.feature_names)
        report("rolling out every drive of the domain")
        self.paths = DomainPaths.of(domain)
        self._drives = functools.lru_cache(maxsize=1024)(self._roll_out)
        report("choosing the queries people can tell apart")
        self._queries = perceptible_queries(domain, config.criterion(), self.paths)

    def queries(self) -> np.ndarray:
        """The pool queries whose drives pass the perceptibility criterion, ``(Q,)``."""
        return self._queries

    def too_few(self, count: int) -> str:
        """Why ``queries_per_block`` exceeds the ``count`` queries this content shows."""
        config = self.config
        return (
            f"queries_per_block={config.queries_per_block} exceeds the {count} queries of the "
            f"pool ({self.domain.delta_phi.shape[0]}) whose drives pass the perceptibility "
            f"criterion (min_separation={config.min_separation}, min_travel="
            f"{config.min_travel}); ask fewer queries, lower the criterion, or build a larger "
            "domain."
        )

    def settings(self) -> dict[str, str]:
        """The settings a study database records for the domain (a restart must match)."""
        domain_config = self.domain.config
        return {
            "domain": artifact.config_hash(domain_config),
            "domain_config": json.dumps(artifact.config_to_dict(domain_config)),
        }

    def features(self) -> list[dict]:
        """The features as ``meta()`` lists them: name, label and plain-language text."""
        return [
            {"name": name, "label": FEATURE_LABELS[name][0], "text": FEATURE_LABELS[name][1]}
            for name in self.feature_names
        ]

    def meta(self) -> dict:
        """The road's geometry, which the browser draws the drives on."""
        world = self.domain.config.world
        return {
            "world": {
                "lane_centers": list(world.lane_centers),
                "lane_width": world.lane_width,
                "fences": list(world.fences),
                "road_half_width": world.road_half_width,
                "dt": world.dt,
                "car_length": CAR_LENGTH,
                "car_width": CAR_WIDTH,
            }
        }

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """One start of each test environment (in a random order) before any repeats."""
        spe = self.domain.config.test_starts_per_env
        num_envs = self.domain.test_features.shape[1] // spe
        starts = rng.permuted(np.tile(np.arange(spe), (num_envs, 1)), axis=1)
        return [
            int(env * spe + starts[env, round_])
            for round_ in range(spe)
            for env in rng.permutation(num_envs)
        ]

    def query_payload(self, row) -> dict:
        """A training query's drives as the browser draws them, left and right.

        A synthesised query's drives are its controls rolled out from its start state, beside
        the other car of its training environment.
        """
        domain = self.domain
        sign = 1.0 if row.a_on_left else -1.0
        if getattr(row, "synthesised", None) is not None:
            env = SynthesizedQuery.from_json(json.loads(row.synthesised)).env
            drive_a, drive_b = self._drives(row.synthesised)
            delta_phi = np.asarray(stored_delta_phi(row.synthesised))
        else:
            env, (a, b) = domain.query_env[row.query_index], domain.query_pair[row.query_index]
            drive_a, drive_b = self.paths.train[env, a], self.paths.train[env, b]
            delta_phi = domain.delta_phi[row.query_index]
        left, right = (drive_a, drive_b) if row.a_on_left else (drive_b, drive_a)
        return {
            "kind": str(self.parts.train.kinds[env]),
            "left": _states(left),
            "right": _states(right),
            "other": _states(self.paths.train_other[env]),
            # The learner's view of the query, left minus right (for simulated participants).
            "delta_phi": np.round(sign * delta_phi, 9).tolist(),
        }

    def validation_payload(self, situation: int, left: int, right: int) -> dict:
        """Hypotheses ``left``'s and ``right``'s optimal drives in a test situation."""
        features = self.domain.test_features
        return {
            "kind": str(self.parts.test.kinds[situation]),
            "left": _states(self.paths.test[left, situation]),
            "right": _states(self.paths.test[right, situation]),
            "other": _states(self.paths.test_other[situation]),
            # Each trajectory's features (the units of the learner), for simulated participants.
            "left_features": np.round(features[left, situation], 9).tolist(),
            "right_features": np.round(features[right, situation], 9).tolist(),
        }

    def sprite(self, key: str, split: str, where: int, which: int) -> None:
        """None: the driving study draws its drives on canvases, from the states."""
        return None

    def apartness(self, row) -> Apartness:
        """A training query's drives (pool or synthesised) against the perceptibility criterion."""
        if getattr(row, "synthesised", None) is not None:
            a, b = self._drives(row.synthesised)
        else:
            env, (i, j) = (
                self.domain.query_env[row.query_index],
                self.domain.query_pair[row.query_index],
            )
            a, b = self.paths.train[env, i], self.paths.train[env, j]
        return self._apartness(a, b)

    def situation_apartness(self, situation: int, first: int, second: int) -> Apartness:
        """Two hypotheses' optimal drives in a test situation, against the criterion."""
        return self._apartness(
            self.paths.test[first, situation], self.paths.test[second, situation]
        )

    def _apartness(self, a: np.ndarray, b: np.ndarray) -> Apartness:
        measured = visibility(a[None], b[None])
        travel = float(min(measured.travel_a[0], measured.travel_b[0]))
        apart = bool(self.config.criterion().passes(measured)[0])
        return Apartness(float(measured.separation[0]), travel, apart)

    # ------------------------------------------------------------ synthesised queries
    def perceptible(self, query: SynthesizedQuery) -> bool:
        """Whether a synthesised query's two drives, as :meth:`query_payload` draws them, pass."""
        a, b = self._drives(synthesised_text(query))
        return bool(self.config.criterion().passes(visibility(a[None], b[None]))[0])

    def pool_query(self, query: SynthesizedQuery) -> SynthesizedQuery:
        """The pool query a synthesis found best, as a query that was not synthesised."""
        domain, best = self.domain, query.pool_query
        env, pair = int(domain.query_env[best]), domain.query_pair[best]
        return SynthesizedQuery(
            delta_phi=domain.delta_phi[best].copy(),
            controls=domain.train_actions[env, pair].copy(),
            start=self.parts.train.starts[env].copy(),
            env=env,
            objective=query.pool_objective,
            pool_query=best,
            pool_objective=query.pool_objective,
            synthesised=False,
            delta_norm=float(domain.delta_norm[best]),
            seconds=query.seconds,
        )

    def _roll_out(self, text: str) -> np.ndarray:
        """The drives A and B of a stored synthesised query, ``(2, T + 1, 4)`` (read-only)."""
        states = SynthesizedQuery.from_json(json.loads(text)).states(self.domain.config.world)
        states.setflags(write=False)
        return states
