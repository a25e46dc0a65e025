"""Seeded generation of driving environments: the user car's start and the other car's path.

An environment is the user car's start state and the other car's states over the horizon.
Three kinds of situation, in equal shares:

* ``ahead``: the other car drives in the user's lane, ahead and slower;
* ``beside``: it drives in an adjacent lane, level with the user;
* ``merging``: it starts in an adjacent lane, slightly ahead, and steers into the user's lane.

The user car starts within the authors' ranges (x in [-0.15, 0.15], y in [-0.1, 0.2], heading
in [0.4 pi, 0.6 pi], speed in [0, 1]). Test sets pair each test environment with several user
start states ("10 environments x 4 start states").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from richpref.driving.dynamics import rollout
from richpref.driving.world import World

KINDS = ("ahead", "beside", "merging")


@dataclass(frozen=True)
class Environments:
    """A batch of environments.

    Attributes:
        starts: the user car's start states, ``(num_envs, 4)``.
        other_start: the other car's start states, ``(num_envs, 4)``.
        other_controls: the other car's controls, ``(num_envs, horizon, 2)``.
        other_states: the other car's states after each control, ``(num_envs, horizon, 4)``.
        kinds: the situation of each, ``(num_envs,)`` of strings in :data:`KINDS`.
    """

    starts: np.ndarray
    other_start: np.ndarray
    other_controls: np.ndarray
    other_states: np.ndarray
    kinds: np.ndarray

    def __len__(self) -> int:
        return self.starts.shape[0]

    def take(self, index: np.ndarray) -> Environments:
        """The environments at ``index``."""
        return Environments(
            self.starts[index],
            self.other_start[index],
            self.other_controls[index],
            self.other_states[index],
            self.kinds[index],
        )

    def concatenate(self, other: Environments) -> Environments:
        """These environments, then ``other``'s."""
        return Environments(
            *(
                np.concatenate([getattr(self, name), getattr(other, name)])
                for name in ("starts", "other_start", "other_controls", "other_states", "kinds")
            )
        )


def sample_starts(num: int, world: World, rng: np.random.Generator) -> np.ndarray:
    """User start states drawn uniformly from the world's ranges, ``(num, 4)``."""
    ranges = (world.start_x, world.start_y, world.start_heading, world.start_speed)
    return np.stack([rng.uniform(lo, hi, num) for lo, hi in ranges], axis=1)


def _nearest_lane(x: float, world: World) -> int:
    return int(np.argmin(np.abs(np.asarray(world.lane_centers) - x)))


def _other_car(kind: str, start: np.ndarray, world: World, rng: np.random.Generator):
    lanes = np.asarray(world.lane_centers)
    own = _nearest_lane(start[0], world)
    neighbours = [i for i in (own - 1, own + 1) if 0 <= i < lanes.size]
    speed = rng.uniform(0.3, 0.9)
    controls = np.zeros((world.horizon, 2))
    controls[:, 1] = world.friction * speed  # hold the speed: dv/dt = u2 - alpha v = 0
    if kind == "ahead":
        x, y = lanes[own], start[1] + rng.uniform(0.15, 0.35)
        speed = min(speed, max(0.2, start[3]))
        controls[:, 1] = world.friction * speed
    elif kind == "beside":
        x, y = lanes[rng.choice(neighbours)], start[1] + rng.uniform(-0.05, 0.1)
    else:  # merging: steer towards the user's lane, then straighten
        lane = rng.choice(neighbours)
        x, y = lanes[lane], start[1] + rng.uniform(0.05, 0.25)
        towards = math.copysign(1.0, lanes[own] - lanes[lane])
        # Positive steer turns left (towards -x) when heading along +y.
        steer = -towards * rng.uniform(0.3, 0.8) / max(speed, 0.3)
        half = world.horizon // 2 + 1
        controls[:half, 0] = steer
        controls[half:, 0] = -steer * 0.5
    heading = math.pi / 2
    return np.array([x, y, heading, speed]), controls


def generate_environments(
    num_envs: int, world: World | None = None, *, seed: int = 0
) -> Environments:
    """``num_envs`` environments cycling through the three situations, from ``seed``.

    Args:
        num_envs: how many.
        world: the constants (default :class:`World`).
        seed: the seed of every random choice.

    Returns:
        The environments.
    """
    world = world or World()
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}.")
    rng = np.random.default_rng(seed)
    starts = sample_starts(num_envs, world, rng)
    kinds = np.array([KINDS[i % len(KINDS)] for i in range(num_envs)])
    other = [_other_car(kind, start, world, rng) for kind, start in zip(kinds, starts, strict=True)]
    other_start = np.array([o[0] for o in other])
    other_controls = np.array([o[1] for o in other])
    return Environments(
        starts, other_start, other_controls, _roll(other_start, other_controls, world), kinds
    )


def with_start_states(
    envs: Environments, starts_per_env: int, world: World | None = None, *, seed: int = 0
) -> Environments:
    """Each environment's other car, with ``starts_per_env`` user start states each.

    The first start of each environment is its own; the others are drawn anew. Environment
    ``e``'s variants are at indices ``e * starts_per_env + k``.
    """
    world = world or World()
    rng = np.random.default_rng(seed)
    index = np.repeat(np.arange(len(envs)), starts_per_env)
    out = envs.take(index)
    fresh = sample_starts(len(out), world, rng)
    keep = np.arange(len(out)) % starts_per_env == 0
    starts = np.where(keep[:, None], out.starts, fresh)
    return Environments(starts, out.other_start, out.other_controls, out.other_states, out.kinds)


def _roll(starts: np.ndarray, controls: np.ndarray, world: World) -> np.ndarray:
    # Not jitted like pool.rollout_batch: jit changes float32 results in the last bit, and
    # every built domain's numbers depend on these paths.
    fn = jax.vmap(rollout, in_axes=(0, 0, None))
    return np.asarray(
        fn(jnp.asarray(starts, jnp.float32), jnp.asarray(controls, jnp.float32), world),
        dtype=np.float64,
    )
