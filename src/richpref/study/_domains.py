"""The study on any built domain but driving: what it shows, as the domain's own frames.

The driving study draws the cars' states on canvases; any other domain is shown by its own
rendered frames (:meth:`~richpref.domains.protocol.TrajectorySource.frames`), downscaled to at
most :data:`MAX_WIDTH` pixels wide and sent as PNG data URLs, which the browser animates side
by side. :class:`FrameContent` gives the :class:`~richpref.study.service.Study` of such a
domain the queries it may show (those whose two trajectories are at least
``StudyConfig.min_distance`` apart by the domain's own ``distance``), the validation
situations, the payloads and the features' labels; the rest of the study is the same for
every domain. (The driving domain's content is :class:`~richpref.study._driving.
DrivingContent`, which draws the cars on the road's canvas.)

Rendered frames are kept in a bounded in-memory cache (:data:`CACHED_TRAJECTORIES`): they can
always be rendered again, and the database never holds them. The server's threads render one
at a time (a source renders through one environment).
"""

from __future__ import annotations

import base64
import functools
import io
import json
import threading

import numpy as np
from PIL import Image

from richpref.domains.artifact import config_to_dict, describe_source, domain_hash
from richpref.domains.domain import Domain
from richpref.study.answers import Apartness
from richpref.study.config import StudyConfig

MAX_WIDTH = 240
"""The widest frame sent to the browser, in pixels (larger ones are downscaled)."""
CACHED_TRAJECTORIES = 64
"""How many trajectories' rendered frames a server process keeps."""


def feature_label(name: str) -> str:
    """A feature name as a participant reads it: ``"upright_time"`` -> ``"Upright time"``."""
    text = name.replace("_", " ").strip()
    return text[:1].upper() + text[1:]


def png_data_url(frame: np.ndarray, max_width: int = MAX_WIDTH) -> str:
    """One ``(h, w, 3)`` uint8 frame as a PNG data URL, at most ``max_width`` pixels wide."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    if image.width > max_width:
        height = max(1, round(image.height * max_width / image.width))
        image = image.resize((max_width, height), Image.Resampling.LANCZOS)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


class FrameContent:
    """What a study on a rendered :class:`~richpref.domains.Domain` shows.

    Args:
        domain: the built domain; its source must render frames.
        config: the study's settings; it shows only pool queries whose two trajectories are
            at least ``config.min_distance`` apart (``source.distance``, the domain's own
            units); 0 shows them all.
        report: called with the name of each start-up stage.

    Raises:
        ValueError: when the source renders no frames, or for a study with synthesis.
    """

    def __init__(self, domain: Domain, config: StudyConfig, report=lambda stage: None) -> None:
        if config.synthesis is not None:
            raise ValueError(
                "query synthesis runs on the driving domain only: serve this domain with "
                "pool queries."
            )
        self.domain, self.config = domain, config
        self.min_distance = float(config.min_distance)
        self.feature_names = tuple(domain.feature_names)
        report("checking that the domain renders its trajectories")
        self._frames = functools.lru_cache(maxsize=CACHED_TRAJECTORIES)(self._render)
        self._rendering = threading.Lock()  # a source's renderer is one environment
        situation = int(domain.train_situations[0])
        if domain.source.frames(situation, domain.train_actions[0, 0]) is None:
            raise ValueError(
                f"{domain.source.name} renders no frames: the study cannot show its trajectories."
            )
        report("choosing the queries whose trajectories are far enough apart")
        self._queries = self._far_apart()

    # ------------------------------------------------------------------ settings
    def settings(self) -> dict[str, str]:
        """The settings a study database records for this domain (a restart must match)."""
        description = describe_source(self.domain.source)
        return {
            "domain": "feature-domain:" + domain_hash(description, self.domain.config),
            "domain_source": json.dumps(
                {
                    "source": description,
                    "config": config_to_dict(self.domain.config),
                    "feature_names": list(self.domain.feature_names),
                },
                sort_keys=True,
            ),
        }

    # --------------------------------------------------------------- what is shown
    def queries(self) -> np.ndarray:
        """The pool queries whose trajectories are at least ``min_distance`` apart, ``(Q,)``."""
        return self._queries

    def too_few(self, count: int) -> str:
        """Why ``queries_per_block`` exceeds the ``count`` queries this content shows."""
        return (
            f"queries_per_block={self.config.queries_per_block} exceeds the {count} queries "
            f"of the pool ({self.domain.delta_phi.shape[0]}) whose trajectories are at least "
            f"min_distance={self.config.min_distance} apart; ask fewer queries, lower "
            "--min-distance, or build a larger domain."
        )

    def meta(self) -> dict:
        """Nothing beyond the features: the browser shows the frames as they are."""
        return {}

    def apartness(self, row) -> Apartness:
        """A pool query's two trajectories' ``source.distance`` against ``min_distance``."""
        distance = float(
            self.domain.source.distance(*self.domain.query_trajectories(row.query_index))
        )
        return Apartness(distance, None, distance >= self.min_distance)

    def situation_apartness(self, situation: int, first: int, second: int) -> Apartness:
        """Two hypotheses' optima in a test situation, by ``source.distance``."""
        domain = self.domain
        where = domain.test_situations[situation]
        a, b = (
            domain.source.rollout(where, domain.test_actions[h, situation]) for h in (first, second)
        )
        distance = float(domain.source.distance(a, b))
        return Apartness(distance, None, distance >= self.min_distance)

    def _far_apart(self) -> np.ndarray:
        domain = self.domain
        count = domain.delta_phi.shape[0]
        if self.min_distance <= 0:
            return np.arange(count)
        keep = [
            q
            for q in range(count)
            if domain.source.distance(*domain.query_trajectories(q)) >= self.min_distance
        ]
        return np.asarray(keep, dtype=np.int64)

    def features(self) -> list[dict]:
        """The features as ``meta()`` lists them: name, label and plain-language text."""
        descriptions = self.domain.source.feature_descriptions
        return [
            {"name": name, "label": feature_label(name), "text": descriptions[name]}
            for name in self.domain.feature_names
        ]

    def validation_situations(self, rng: np.random.Generator) -> list[int]:
        """The test situations in a random order."""
        return [int(s) for s in rng.permutation(self.domain.test_features.shape[1])]

    def query_payload(self, row) -> dict:
        """A pool query's frames, left and right, and its ``delta_phi`` left minus right.

        Args:
            row: the shown query (``query_index`` and ``a_on_left``, as a
                :class:`~richpref.study.models.TrainingQuery` has them).
        """
        query, a_on_left = int(row.query_index), bool(row.a_on_left)
        domain = self.domain
        env, (a, b) = int(domain.query_env[query]), domain.query_pair[query]
        left, right = (int(a), int(b)) if a_on_left else (int(b), int(a))
        sign = 1.0 if a_on_left else -1.0
        return {
            "frames": {
                "left": list(self._frames("train", env, left)),
                "right": list(self._frames("train", env, right)),
            },
            # The learner's view of the query, left minus right (for simulated participants).
            "delta_phi": np.round(sign * domain.delta_phi[query], 9).tolist(),
        }

    def validation_payload(self, situation: int, left: int, right: int) -> dict:
        """The frames of hypotheses ``left``'s and ``right``'s optima in a test situation."""
        features = self.domain.test_features
        return {
            "frames": {
                "left": list(self._frames("test", situation, left)),
                "right": list(self._frames("test", situation, right)),
            },
            # Each trajectory's features (the units of the learner), for simulated participants.
            "left_features": np.round(features[left, situation], 9).tolist(),
            "right_features": np.round(features[right, situation], 9).tolist(),
        }

    def _render(self, split: str, where: int, which: int) -> tuple[str, ...]:
        """The data URLs of one trajectory's frames.

        ``split`` ``"train"``: training situation ``where``'s plausible reward ``which``;
        ``"test"``: test situation ``where``'s hypothesis ``which``.
        """
        domain = self.domain
        if split == "train":
            situation, actions = domain.train_situations[where], domain.train_actions[where, which]
        else:
            situation, actions = domain.test_situations[where], domain.test_actions[which, where]
        with self._rendering:
            frames = domain.source.frames(int(situation), actions)
        return tuple(png_data_url(frame) for frame in frames)
