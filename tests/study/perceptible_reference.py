"""Brute-force perceptibility: plain-Python Euler rollouts and distances (no JAX, no numpy math).

Independent of :mod:`richpref.driving.perceptibility` and :mod:`richpref.driving.dynamics`:
the kinematics are rewritten here from the paper's equations.
"""

import math


def rollout(start, controls, dt, friction):
    """[x, y] at every step, start included, by explicit Euler."""
    x, y, h, v = (float(s) for s in start)
    points = [(x, y)]
    for steer, accel in controls:
        x, y, h, v = (
            x + dt * v * math.cos(h),
            y + dt * v * math.sin(h),
            h + dt * v * float(steer),
            v + dt * (float(accel) - friction * v),
        )
        points.append((x, y))
    return points


def query_measures(domain, query):
    """(separation, travel of A, travel of B) of one pool query; travel is start to end."""
    world = domain.config.world
    env = int(domain.query_env[query])
    start = domain.extension.train.starts[env].tolist()
    a, b = (
        rollout(start, domain.train_actions[env, k].tolist(), world.dt, world.friction)
        for k in domain.query_pair[query].tolist()
    )
    separation = max(math.dist(p, q) for p, q in zip(a, b, strict=True))

    def travel(points):  # displacement: how far the car ends from where it started
        return math.dist(points[0], points[-1])

    return separation, travel(a), travel(b)


def perceptible(domain, min_separation, min_travel, margin=0.0):
    """The pool queries passing the criterion, as a set; ``margin`` excludes borderline ones.

    Returns:
        ``(passing, borderline)``: queries that pass by more than ``margin`` and those within
        ``margin`` of a threshold (float32 vs float64 rounding may decide those either way).
    """
    passing, borderline = set(), set()
    for q in range(domain.delta_phi.shape[0]):
        sep, ta, tb = query_measures(domain, q)
        gaps = [sep - min_separation, ta - min_travel, tb - min_travel]
        if min(abs(g) for g in gaps) <= margin:
            borderline.add(q)
        elif min(gaps) > 0:
            passing.add(q)
    return passing, borderline


def _measures(a, b):
    separation = max(math.dist(p, q) for p, q in zip(a, b, strict=True))

    def travel(points):  # displacement: how far the car ends from where it started
        return math.dist(points[0], points[-1])

    return separation, min(travel(a), travel(b))


def situation_measures(domain, situation, first, second):
    """(separation, shorter travel) of hypotheses ``first``'s and ``second``'s optimal drives
    in a test situation, from independent rollouts."""
    world = domain.config.world
    start = domain.extension.test.starts[situation].tolist()
    a, b = (
        rollout(start, domain.test_actions[h, situation].tolist(), world.dt, world.friction)
        for h in (first, second)
    )
    return _measures(a, b)


def training_measures(domain, query):
    """(separation, shorter travel) of one pool query, from independent rollouts."""
    separation, travel_a, travel_b = query_measures(domain, query)
    return separation, min(travel_a, travel_b)
