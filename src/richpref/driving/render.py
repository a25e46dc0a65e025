"""Pictures of queries: the road, the other car and both trajectories, as PNG or animated GIF.

The road runs up the page (+y); x grows to the right, so the right lane is on the right.
Trajectory A is blue, B orange; dots mark each time step, numbered, and the other car's path
is grey. The GIF animates the three cars step by step.

A query is a pool query (its index) or a :class:`~richpref.driving.synthesis.SynthesizedQuery`;
either becomes three explicit paths (:func:`query_paths`), which :func:`paths_figure` and
:func:`paths_gif` draw.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from richpref.domains.domain import Domain
from richpref.driving.extension import driving_parts, query_states
from richpref.driving.synthesis import SynthesizedQuery
from richpref.driving.world import CAR_LENGTH, CAR_WIDTH, World

COLORS = {"A": "#1f77b4", "B": "#ff7f0e", "other": "#7f7f7f"}

Query = int | SynthesizedQuery
"""A pool query's index, or a synthesised query."""


def _road(ax, world: World, y_range: tuple[float, float]) -> None:
    lo, hi = y_range
    half = world.road_half_width
    ax.add_patch(Rectangle((-half, lo), 2 * half, hi - lo, color="#d9d9d9", zorder=0))
    for k in range(len(world.lane_centers) + 1):
        x = -half + k * world.lane_width
        style = "-" if k in (0, len(world.lane_centers)) else "--"
        ax.plot([x, x], [lo, hi], style, color="white", lw=1.5, zorder=1)
    for fence in world.fences:
        ax.plot([fence, fence], [lo, hi], color="#8c564b", lw=3, zorder=1)
    ax.set_xlim(world.fences[0] - 0.05, world.fences[1] + 0.05)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _car(ax, state: np.ndarray, color: str, world: World, label: str | None = None):
    length, width = CAR_LENGTH, CAR_WIDTH
    angle = np.degrees(state[2]) - 90.0
    patch = Rectangle(
        (state[0] - width / 2, state[1] - length / 2),
        width,
        length,
        angle=angle,
        rotation_point="center",
        color=color,
        alpha=0.55,
        zorder=2,
        label=label,
    )
    ax.add_patch(patch)
    return patch


def _check_paths(paths: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The paths as float arrays, all ``(T + 1, 4)`` of one ``T``.

    Raises:
        ValueError: for a path of another shape.
    """
    paths = {name: np.asarray(p, np.float64) for name, p in paths.items()}
    shapes = {p.shape for p in paths.values()}
    if len(shapes) != 1 or any(len(s) != 2 or s[1] != 4 or s[0] < 1 for s in shapes):
        found = ", ".join(f"{name} {p.shape}" for name, p in paths.items())
        raise ValueError(f"the three paths must all be (T + 1, 4), got {found}.")
    return paths


def _canvas(world: World, paths: dict[str, np.ndarray]):
    """The figure with the road drawn to hold ``paths`` (each ``(T + 1, 4)``), and its axes."""
    ys = np.concatenate([p[:, 1] for p in paths.values()])
    fig = Figure(figsize=(3.2, 6))
    ax = fig.subplots()
    _road(ax, world, (ys.min() - 0.15, ys.max() + 0.15))
    return fig, ax


def query_paths(domain: Domain, query: Query) -> tuple[dict[str, np.ndarray], str]:
    """The three paths of a query, start first, and its name.

    Args:
        domain: the domain the query belongs to.
        query: a pool query's index, or a synthesised query (its other car is its training
            environment's, at ``query.env``).

    Returns:
        ``({"A": (T + 1, 4), "B": (T + 1, 4), "other": (T + 1, 4)}, name)``, e.g.
        ``"query 12 (ahead)"``, ``"synthesised query (env 3, ahead)"``, or
        ``"pool query 12 (ahead)"`` for a synthesised query that is a pool query.

    Raises:
        IndexError: for a pool index or environment outside the domain.
    """
    train = driving_parts(domain).train
    if isinstance(query, SynthesizedQuery):
        env = int(query.env)
        if not 0 <= env < len(train):
            raise IndexError(f"environment {env} is not one of the {len(train)} training ones.")
        states_a, states_b = query.states(domain.config.world)
        if query.synthesised:
            name = f"synthesised query (env {env}, {train.kinds[env]})"
        else:
            name = f"pool query {query.pool_query} ({train.kinds[env]})"
    else:
        query = int(query)
        env = int(domain.query_env[query])
        start = train.starts[env]
        states_a, states_b = (np.vstack([start, s]) for s in query_states(domain, query))
        name = f"query {query} ({train.kinds[env]})"
    other = np.vstack([train.other_start[env], train.other_states[env]])
    return {"A": states_a, "B": states_b, "other": other}, name


def paths_figure(
    world: World, states_a: np.ndarray, states_b: np.ndarray, other: np.ndarray, title: str
) -> Figure:
    """A matplotlib figure of two drives and the other car (no pyplot: nothing to close).

    Args:
        world: the road and dynamics.
        states_a: trajectory A's states, start first, ``(T + 1, 4)``.
        states_b: trajectory B's, ``(T + 1, 4)``.
        other: the other car's, ``(T + 1, 4)``.
        title: the figure's title.

    Returns:
        The figure.

    Raises:
        ValueError: for paths of other shapes.
    """
    paths = _check_paths({"A": states_a, "B": states_b, "other": other})
    fig, ax = _canvas(world, paths)
    for name, path in paths.items():
        ax.plot(path[:, 0], path[:, 1], "-o", color=COLORS[name], ms=3, lw=1.8, zorder=5)
        for t, (x, y) in enumerate(path[1:, :2], start=1):
            ax.annotate(str(t), (x, y), xytext=(3, 0), textcoords="offset points", fontsize=6)
    _car(ax, paths["other"][0], COLORS["other"], world, "other car")
    _car(ax, paths["A"][0], "black", world, "start")
    for name in ("A", "B"):
        ax.annotate(
            name,
            paths[name][-1, :2],
            xytext=(6, 6),
            textcoords="offset points",
            color=COLORS[name],
            fontsize=14,
            weight="bold",
        )
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def paths_gif(
    world: World,
    states_a: np.ndarray,
    states_b: np.ndarray,
    other: np.ndarray,
    path: str | os.PathLike,
    title: str,
    *,
    fps: int = 4,
    pause: int = 3,
) -> Path:
    """Animates two drives and the other car as a GIF at ``path``, step by step.

    Args:
        world: the road and dynamics (its ``dt`` times the frames).
        states_a: trajectory A's states, start first, ``(T + 1, 4)``.
        states_b: trajectory B's, ``(T + 1, 4)``.
        other: the other car's, ``(T + 1, 4)``.
        path: where to write the GIF.
        title: the start of each frame's title (the time follows).
        fps: frames per second.
        pause: extra frames holding the last step.

    Returns:
        ``path``.

    Raises:
        ValueError: for paths of other shapes.
    """
    paths = _check_paths({"A": states_a, "B": states_b, "other": other})
    fig, ax = _canvas(world, paths)
    for name, p in paths.items():
        ax.plot(p[:, 0], p[:, 1], ":", color=COLORS[name], lw=1, zorder=2)
    cars = {name: _car(ax, paths[name][0], COLORS[name], world) for name in paths}
    heading = ax.set_title("", fontsize=9)
    horizon = paths["A"].shape[0] - 1

    def frame(t):
        t = min(t, horizon)
        for name, patch in cars.items():
            state = paths[name][t]
            patch.set_xy((state[0] - patch.get_width() / 2, state[1] - patch.get_height() / 2))
            patch.set_angle(np.degrees(state[2]) - 90.0)
        heading.set_text(f"{title}: A blue, B orange — t = {t * world.dt:.1f} s")
        return [*cars.values(), heading]

    anim = animation.FuncAnimation(fig, frame, frames=horizon + 1 + pause, blit=False)
    anim.save(path, writer=animation.PillowWriter(fps=fps))
    return Path(path)


def query_figure(domain: Domain, query: Query) -> Figure:
    """A matplotlib figure of one query, a pool index or a synthesised query (no pyplot)."""
    paths, name = query_paths(domain, query)
    return paths_figure(domain.config.world, paths["A"], paths["B"], paths["other"], name)


def render_png(domain: Domain, query: Query, path: str | os.PathLike) -> Path:
    """Draws a query, a pool index or a synthesised query, as a PNG at ``path``."""
    query_figure(domain, query).savefig(path, dpi=120)
    return Path(path)


def render_gif(
    domain: Domain, query: Query, path: str | os.PathLike, *, fps: int = 4, pause: int = 3
) -> Path:
    """Animates a query (a pool index or a synthesised query) as a GIF at ``path``."""
    paths, name = query_paths(domain, query)
    label = name.partition(" (")[0]  # "query 12", "synthesised query", "pool query 12"
    world = domain.config.world
    return paths_gif(
        world, paths["A"], paths["B"], paths["other"], path, label, fps=fps, pause=pause
    )
