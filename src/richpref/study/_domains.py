"""The study on any built domain but driving: what it shows, as the domain's own frames.

The driving study draws the cars' states on canvases; any other domain is shown by its own
rendered frames (:meth:`~richpref.domains.protocol.TrajectorySource.frames`), downscaled to at
most :data:`MAX_WIDTH` pixels wide, each with a trail of the trajectory's moving parts
(:func:`with_trail`, so that a difference in motion shows in a still), and tiled into one
PNG per trajectory (:func:`sprite_sheet`). The browser fetches it from a cacheable URL
(:meth:`FrameContent.sprite_url`, served by :meth:`FrameContent.sprite`) and animates the
two side by side. :class:`FrameContent` gives the :class:`~richpref.study.service.Study` of such a
domain the queries it may show (those whose two trajectories are at least
``StudyConfig.min_distance`` apart by the domain's own ``distance``; by default the median
of the pool's distances, :func:`default_min_distance`), the validation situations, the
payloads and the features' labels; the rest of the study is the same for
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
import math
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
SPRITE_VERSION = 1
"""Part of every sprite's URL: raise it when what a sprite holds changes (cached copies)."""
MOVING = 24
"""A pixel moves at a frame when a channel differs from the drive's background by more."""
TRAIL_FRAMES = 8
"""How many frames, spread over the trajectory, leave a faint copy in the trail."""
DEFAULT_DISTANCE_QUANTILE = 0.5
"""The quantile of the pool's distances that a study shows by default (see below)."""


def default_min_distance(distances: np.ndarray) -> float:
    """A domain's default separation threshold: the median of its pool queries' distances.

    A domain's ``distance`` is in its own units (for a Gymnasium source, the largest
    Euclidean distance between the two observations at one time step), so no one number
    fits every domain; the pool's own distribution sets the scale. The more different half
    of the pool by that distance is shown, and half the pool leaves the learner enough to
    choose from. How well it follows what a person sees is the distance's: on the examples'
    Pendulum-v1 pool the shown half's frames differ in 1.3 times as many pixels as the other
    half's, on MountainCarContinuous-v0 in as many (``BENCHMARKS.md``, Perceptible
    queries), which is why each frame carries a trail (:func:`with_trail`). Set
    ``StudyConfig.min_distance`` (``--min-distance``) to a value in the domain's units to
    choose otherwise: look at the quantiles ``richpref study serve`` prints at start-up, and
    at a few pairs near it.

    Args:
        distances: ``(Q,)``: each pool query's ``source.distance``.

    Returns:
        The :data:`DEFAULT_DISTANCE_QUANTILE` quantile of ``distances``.
    """
    return float(np.quantile(np.asarray(distances, np.float64), DEFAULT_DISTANCE_QUANTILE))


def feature_label(name: str) -> str:
    """A feature name as a participant reads it: ``"upright_time"`` -> ``"Upright time"``."""
    text = name.replace("_", " ").strip()
    return text[:1].upper() + text[1:]


def png_data_url(frame: np.ndarray, max_width: int = MAX_WIDTH) -> str:
    """One ``(h, w, 3)`` uint8 frame as a PNG data URL, at most ``max_width`` pixels wide."""
    buffer = io.BytesIO()
    Image.fromarray(downscaled(frame, max_width)).save(buffer, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def with_trail(frames: np.ndarray) -> np.ndarray:
    """Each frame over a trail of the trajectory's moving parts, the way a drive shows its path.

    The background is each pixel's median over the frames (what stays put); a pixel moves at
    a frame where it differs from it by more than :data:`MOVING`. :data:`TRAIL_FRAMES`
    frames spread over the trajectory leave faint copies of their moving pixels (later
    ones stronger, so that the direction of time shows); each frame is drawn over that
    trail where it moves. Every still then shows the whole motion, as the driving study's
    path and outlines do, and the current position on top.

    Args:
        frames: ``(N, h, w, 3)`` uint8.

    Returns:
        ``(N, h, w, 3)`` uint8.
    """
    frames = np.asarray(frames, np.float32)
    background = np.median(frames, axis=0)
    moving = np.abs(frames - background).max(axis=-1) > MOVING  # (N, h, w)
    last = max(len(frames) - 1, 1)
    trail = background.copy()
    for s in np.unique(np.linspace(0, len(frames) - 1, TRAIL_FRAMES).round().astype(int)):
        alpha = 0.15 + 0.25 * s / last
        mask = moving[s]
        trail[mask] = (1 - alpha) * trail[mask] + alpha * frames[s][mask]
    return np.where(moving[..., None], frames, trail[None]).round().astype(np.uint8)


def downscaled(frame: np.ndarray, max_width: int = MAX_WIDTH) -> np.ndarray:
    """One ``(h, w, 3)`` uint8 frame at most ``max_width`` pixels wide (Lanczos)."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    if image.width > max_width:
        height = max(1, round(image.height * max_width / image.width))
        image = image.resize((max_width, height), Image.Resampling.LANCZOS)
    return np.asarray(image)


def sprite_sheet(frames: np.ndarray) -> tuple[bytes, dict]:
    """Frames tiled row by row into one PNG, and where each one is.

    Args:
        frames: ``(N, h, w, 3)`` uint8.

    Returns:
        The PNG's bytes, and ``{"count": N, "columns": c, "width": w, "height": h}``: frame
        ``k`` is at ``x = (k % c) * w``, ``y = (k // c) * h``.
    """
    count, height, width, _ = frames.shape
    columns = math.ceil(math.sqrt(count))
    rows = math.ceil(count / columns)
    sheet = np.full((rows * height, columns * width, 3), 255, np.uint8)  # spare tiles white
    for k, frame in enumerate(frames):
        y, x = (k // columns) * height, (k % columns) * width
        sheet[y : y + height, x : x + width] = frame
    buffer = io.BytesIO()
    Image.fromarray(sheet).save(buffer, format="PNG", optimize=True)
    layout = {"count": count, "columns": columns, "width": width, "height": height}
    return buffer.getvalue(), layout


class FrameContent:
    """What a study on a rendered :class:`~richpref.domains.Domain` shows.

    Args:
        domain: the built domain; its source must render frames.
        config: the study's settings; it shows only pool queries whose two trajectories are
            at least ``config.min_distance`` apart (``source.distance``, the domain's own
            units; ``None``: :func:`default_min_distance`); 0 shows them all.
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
        self.feature_names = tuple(domain.feature_names)
        report("checking that the domain renders its trajectories")
        self._sprites = functools.lru_cache(maxsize=CACHED_TRAJECTORIES)(self._render)
        self._rendering = threading.Lock()  # a source's renderer is one environment
        situation = int(domain.train_situations[0])
        if domain.source.frames(situation, domain.train_actions[0, 0]) is None:
            raise ValueError(
                f"{domain.source.name} renders no frames: the study cannot show its trajectories."
            )
        report("measuring how far apart each pool query's trajectories are")
        self.distances = self._pool_distances()
        """``(Q,)``: each pool query's ``source.distance``."""
        if config.min_distance is None:
            self.min_distance = default_min_distance(self.distances)
        else:
            self.min_distance = float(config.min_distance)
        self._queries = np.flatnonzero(self.distances >= self.min_distance).astype(np.int64)

    # ------------------------------------------------------------------ settings
    @functools.cached_property
    def sprite_key(self) -> str:
        """The part of every sprite URL that changes with the domain or :data:`SPRITE_VERSION`."""
        digest = self.settings()["domain"].rsplit(":", 1)[-1]
        return f"{digest[:16]}-{SPRITE_VERSION}"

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
            f"min_distance={self.min_distance:.4g} apart; ask fewer queries, lower "
            "--min-distance, or build a larger domain."
        )

    def meta(self) -> dict:
        """Nothing beyond the features: the browser shows the frames as they are."""
        return {}

    def apartness(self, row) -> Apartness:
        """A pool query's two trajectories' ``source.distance`` against ``min_distance``."""
        distance = float(self.distances[int(row.query_index)])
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

    def _pool_distances(self) -> np.ndarray:
        """``(Q,)``: each pool query's distance, rolling out each trajectory once."""
        domain = self.domain
        rollouts: dict[tuple[int, int], object] = {}

        def trajectory(env: int, which: int):
            if (env, which) not in rollouts:
                situation = int(domain.train_situations[env])
                actions = domain.train_actions[env, which]
                rollouts[env, which] = domain.source.rollout(situation, actions)
            return rollouts[env, which]

        distances = [
            domain.source.distance(trajectory(int(env), int(a)), trajectory(int(env), int(b)))
            for env, (a, b) in zip(domain.query_env, domain.query_pair, strict=True)
        ]
        return np.asarray(distances, dtype=np.float64)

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
                "left": self._sprite_of("train", env, left),
                "right": self._sprite_of("train", env, right),
            },
            # The learner's view of the query, left minus right (for simulated participants).
            "delta_phi": np.round(sign * domain.delta_phi[query], 9).tolist(),
        }

    def validation_payload(self, situation: int, left: int, right: int) -> dict:
        """The frames of hypotheses ``left``'s and ``right``'s optima in a test situation."""
        features = self.domain.test_features
        return {
            "frames": {
                "left": self._sprite_of("test", situation, left),
                "right": self._sprite_of("test", situation, right),
            },
            # Each trajectory's features (the units of the learner), for simulated participants.
            "left_features": np.round(features[left, situation], 9).tolist(),
            "right_features": np.round(features[right, situation], 9).tolist(),
        }

    # ------------------------------------------------------------------- sprites
    def sprite_url(self, split: str, where: int, which: int) -> str:
        """Where the browser fetches one trajectory's sprite (see :meth:`sprite`)."""
        return f"/media/frames/{self.sprite_key}/{split}/{where}/{which}.png"

    def sprite(self, key: str, split: str, where: int, which: int) -> bytes | None:
        """One trajectory's frames with their trail, as one PNG (:func:`sprite_sheet`).

        ``split`` ``"train"``: training situation ``where``'s plausible reward ``which``;
        ``"test"``: test situation ``where``'s hypothesis ``which``. The same arguments
        always give the same bytes, so they may be cached for good.

        Returns:
            The PNG, or ``None`` for a key of another domain or version, or indices out of
            range.
        """
        train, test = self.domain.train_actions.shape, self.domain.test_actions.shape
        sizes = {"train": (train[0], train[1]), "test": (test[1], test[0])}
        if key != self.sprite_key or split not in sizes:
            return None
        if not (0 <= where < sizes[split][0] and 0 <= which < sizes[split][1]):
            return None
        return self._sprites(split, int(where), int(which))[0]

    def _sprite_of(self, split: str, where: int, which: int) -> dict:
        """A payload's view of one trajectory: its sprite's URL and layout."""
        return {"url": self.sprite_url(split, where, which)} | self._sprites(split, where, which)[1]

    def _render(self, split: str, where: int, which: int) -> tuple[bytes, dict]:
        """One trajectory's sprite and layout (cached: :data:`CACHED_TRAJECTORIES`)."""
        domain = self.domain
        if split == "train":
            situation, actions = domain.train_situations[where], domain.train_actions[where, which]
        else:
            situation, actions = domain.test_situations[where], domain.test_actions[which, where]
        with self._rendering:
            frames = domain.source.frames(int(situation), actions)
        return sprite_sheet(with_trail(np.stack([downscaled(frame) for frame in frames])))
