"""Pictures of queries: the road, the other car and both trajectories, as PNG or animated GIF.

The road runs up the page (+y); x grows to the right, so the right lane is on the right.
Trajectory A is blue, B orange; dots mark each time step, numbered, and the other car's path
is grey. The GIF animates the three cars step by step.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from richpref.driving.pool import DrivingDomain
from richpref.driving.world import World

COLORS = {"A": "#1f77b4", "B": "#ff7f0e", "other": "#7f7f7f"}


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


CAR_LENGTH, CAR_WIDTH = 0.09, 0.045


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


def _canvas(domain: DrivingDomain, query: int):
    """The figure with the road drawn, and the three paths (start included), each ``(T+1, 4)``."""
    env = domain.query_env[query]
    states_a, states_b = domain.query_states(query)
    start = domain.train.starts[env]
    paths = {
        "A": np.vstack([start, states_a]),
        "B": np.vstack([start, states_b]),
        "other": np.vstack([domain.train.other_start[env], domain.train.other_states[env]]),
    }
    ys = np.concatenate([p[:, 1] for p in paths.values()])
    fig = Figure(figsize=(3.2, 6))
    ax = fig.subplots()
    _road(ax, domain.config.world, (ys.min() - 0.15, ys.max() + 0.15))
    return fig, ax, paths


def query_figure(domain: DrivingDomain, query: int):
    """A matplotlib figure of one query (no pyplot: nothing global to close)."""
    world = domain.config.world
    fig, ax, paths = _canvas(domain, query)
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
    ax.set_title(f"query {query} ({domain.train.kinds[domain.query_env[query]]})", fontsize=9)
    fig.tight_layout()
    return fig


def render_png(domain: DrivingDomain, query: int, path: str | os.PathLike) -> Path:
    """Draws a query as a PNG at ``path``."""
    query_figure(domain, query).savefig(path, dpi=120)
    return Path(path)


def render_gif(
    domain: DrivingDomain, query: int, path: str | os.PathLike, *, fps: int = 4, pause: int = 3
) -> Path:
    """Animates a query as a GIF at ``path``: the three cars move step by step."""
    world = domain.config.world
    fig, ax, paths = _canvas(domain, query)
    for name, p in paths.items():
        ax.plot(p[:, 0], p[:, 1], ":", color=COLORS[name], lw=1, zorder=2)
    cars = {name: _car(ax, paths[name][0], COLORS[name], world) for name in paths}
    title = ax.set_title("", fontsize=9)
    horizon = world.horizon

    def frame(t):
        t = min(t, horizon)
        for name, patch in cars.items():
            state = paths[name][t]
            patch.set_xy((state[0] - patch.get_width() / 2, state[1] - patch.get_height() / 2))
            patch.set_angle(np.degrees(state[2]) - 90.0)
        title.set_text(f"query {query}: A blue, B orange — t = {t * world.dt:.1f} s")
        return [*cars.values(), title]

    anim = animation.FuncAnimation(fig, frame, frames=horizon + 1 + pause, blit=False)
    anim.save(path, writer=animation.PillowWriter(fps=fps))
    return Path(path)
