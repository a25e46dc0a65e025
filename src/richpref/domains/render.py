"""Pictures of a built domain's queries from the domain's own frames (PNG strip, GIF).

A query's two trajectories are drawn side by side, A on the left and B on the right, with the
frames the domain renders (a Gymnasium environment's ``rgb_array``): a GIF animates them step
by step; a PNG shows a few evenly spaced time steps, A's above B's.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from richpref.domains.domain import Domain

GAP = 8
"""Pixels between the two trajectories' frames."""


def query_frames(domain: Domain, query: int) -> tuple[np.ndarray, np.ndarray]:
    """The frames of trajectories A and B of a query, each ``(T + 1, height, width, 3)`` uint8.

    Raises:
        ValueError: when the domain cannot draw (its source's ``frames`` returns None).
    """
    situation = int(domain.train_situations[domain.query_env[query]])
    frames = [domain.source.frames(situation, actions) for actions in domain.query_actions(query)]
    if any(f is None for f in frames):
        raise ValueError(f"{domain.source.name} does not render frames.")
    return frames[0], frames[1]


def _labelled(frame: np.ndarray, label: str) -> Image.Image:
    image = Image.fromarray(np.asarray(frame, np.uint8))
    ImageDraw.Draw(image).text((8, 8), label, fill=(200, 30, 30))
    return image


def _side_by_side(a: Image.Image, b: Image.Image) -> Image.Image:
    out = Image.new("RGB", (a.width + GAP + b.width, max(a.height, b.height)), "white")
    out.paste(a, (0, 0))
    out.paste(b, (a.width + GAP, 0))
    return out


def render_gif(domain: Domain, query: int, path: str | os.PathLike, *, fps: int = 10) -> Path:
    """Animates a query's two trajectories side by side (A left, B right) as a GIF."""
    a, b = query_frames(domain, query)
    images = [
        _side_by_side(_labelled(fa, f"A  t={t}"), _labelled(fb, f"B  t={t}"))
        for t, (fa, fb) in enumerate(zip(a, b, strict=True))
    ]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return Path(path)


def render_png(domain: Domain, query: int, path: str | os.PathLike, *, steps: int = 4) -> Path:
    """A query as a PNG: ``steps`` evenly spaced time steps, A's frames above B's."""
    a, b = query_frames(domain, query)
    times = np.unique(np.linspace(0, a.shape[0] - 1, steps).round().astype(int))
    rows = []
    for name, frames in (("A", a), ("B", b)):
        tiles = [_labelled(frames[t], f"{name}  t={t}") for t in times]
        row = tiles[0]
        for tile in tiles[1:]:
            row = _side_by_side(row, tile)
        rows.append(row)
    out = Image.new("RGB", (rows[0].width, rows[0].height + GAP + rows[1].height), "white")
    out.paste(rows[0], (0, 0))
    out.paste(rows[1], (0, rows[0].height + GAP))
    out.save(path)
    return Path(path)
