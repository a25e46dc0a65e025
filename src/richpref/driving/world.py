"""The driving world's constants: road geometry, dynamics, control bounds (paper Section 5.2).

Frame: the road runs along +y; x points to the driver's right when driving forward (heading
h = pi/2). Three lanes of width 0.13 are centred at x = -0.13, 0, +0.13; the fences (road
edges) stand two lane widths from the centre, at x = ±0.26. The "right lane" is the lane on
the driver's right when driving forward: x = +0.13. (The authors' code used x = -0.13 because
of how it defined its lane normal; see DESIGN.md.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

ReverseFeature = Literal["backward-speed", "authors"]
"""The form of the ``reverse`` feature (see :mod:`richpref.driving.features`)."""

FEATURE_NAMES = (
    "lanes",
    "fences",
    "road",
    "cars",
    "speed",
    "right_lane",
    "reverse",
)
"""The seven features of the paper, in order."""

FEATURE_DESCRIPTIONS = {
    "lanes": "staying near the centre of a lane",
    "fences": "being close to the edge of the road",
    "road": "heading along the road",
    "cars": "being close to the other car",
    "speed": "driving at the target speed",
    "right_lane": "being in the right lane",
    "reverse": "moving backwards",
}

CAR_LENGTH = 0.09
"""How long a car is drawn (world units): the size people judge drives by. Not part of
:class:`World` (it changes no dynamics or feature, so no artifact's hash)."""
CAR_WIDTH = 0.045
"""How wide a car is drawn (world units)."""


@dataclass(frozen=True)
class World:
    """Constants of the simulator; the defaults are the authors'.

    Attributes:
        dt: Euler step in seconds.
        horizon: number of control steps per trajectory.
        friction: alpha in dv/dt = u2 - alpha v.
        steer_bound: |u1| <= steer_bound.
        accel_bound: |u2| <= accel_bound.
        lane_width: width of one lane.
        lane_centers: x of each lane centre, left to right.
        fences: x of the two road edges.
        right_lane: x of the driver's right lane (driving along +y).
        road_half_width: the road spans |x| <= this (three lanes: 1.5 lane widths).
        lane_sigma: width of the lane and fence Gaussians (a quarter lane width).
        car_length_scale: scale of the other-car Gaussian along its heading.
        car_width_scale: scale of the other-car Gaussian across its heading.
        target_speed: speed at which the speed feature peaks.
        speed_scale: width of the speed Gaussian.
        start_x, start_y, start_heading, start_speed: ranges of the user car's start state.
        reverse_feature: ``"backward-speed"`` (ours, the default) or ``"authors"`` (the
            authors' code's ``exp(-min(dy, 0)^2)``, for their reading of the paper).
    """

    dt: float = 0.2
    horizon: int = 5
    friction: float = 1.0
    steer_bound: float = 2.0
    accel_bound: float = 1.0
    lane_width: float = 0.13
    lane_centers: tuple[float, ...] = (-0.13, 0.0, 0.13)
    fences: tuple[float, float] = (-0.26, 0.26)
    right_lane: float = 0.13
    road_half_width: float = 0.195
    lane_sigma: float = 0.0325
    car_length_scale: float = 0.07
    car_width_scale: float = 0.03
    target_speed: float = 1.0
    speed_scale: float = 0.1
    start_x: tuple[float, float] = (-0.15, 0.15)
    start_y: tuple[float, float] = (-0.1, 0.2)
    start_heading: tuple[float, float] = (0.4 * math.pi, 0.6 * math.pi)
    start_speed: tuple[float, float] = (0.0, 1.0)
    reverse_feature: ReverseFeature = "backward-speed"

    def __post_init__(self) -> None:
        if self.reverse_feature not in get_args(ReverseFeature):
            raise ValueError(
                "World.reverse_feature must be 'backward-speed' or 'authors', got "
                f"{self.reverse_feature!r}."
            )
        for name in ("dt", "steer_bound", "accel_bound", "lane_width", "lane_sigma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"World.{name} must be positive, got {getattr(self, name)}.")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"World.horizon must be a positive integer, got {self.horizon}.")
        if self.friction < 0:
            raise ValueError(f"World.friction must be >= 0, got {self.friction}.")

    @property
    def num_controls(self) -> int:
        """Number of scalar decision variables of a trajectory (``horizon * 2``)."""
        return 2 * self.horizon
