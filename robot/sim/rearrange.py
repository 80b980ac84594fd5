"""Furniture placed differently from the world file: the same building on a later day.

`rearrange(world, Rearrangement(shift_m, seed=…))` returns a new World in which each movable
obstacle (not `fixed`) is, in file order, removed with probability `remove_fraction`, or moved up to
`shift_m` and turned up to ±`turn_deg` about its centroid; then `add` boxes are placed at random
in the survey area. A placement is kept only if it crosses no wall and no other piece, stays inside
the building's bounds and leaves the robot's start disc free (plus a margin); a piece that finds no
such place in `TRIES` draws stays where the file put it, an added box that finds none is skipped.
Deterministic: the same world, parameters and seed give the same room; another seed another room.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from robot.sim import geometry as geo
from robot.sim.motion import ROBOT_RADIUS_M
from robot.sim.world import Obstacle, World

TRIES = 20
START_MARGIN_M = 0.10  # room kept around the robot's start disc
ADDED_SIZE_M = (0.3, 0.6)  # side of an added box (a carton, a bag, a stool)


@dataclass(frozen=True)
class Rearrangement:
    shift_m: float = 0.3
    turn_deg: float = 15.0
    remove_fraction: float = 0.1
    add: int = 2
    seed: int = 1


def rearrange(world: World, r: Rearrangement) -> World:
    """`world` with its furniture moved, turned, removed and added as described above."""
    rng = np.random.default_rng([r.seed, 0x5EA7])  # its own stream: the run's sim.seed is unrelated
    walls = np.array([(w.x1, w.y1, w.x2, w.y2) for w in world.walls], dtype=float).reshape(-1, 4)
    start = world.start_pose
    bounds = world.bounds()
    originals = [np.array(o.polygon, dtype=float) for o in world.obstacles]
    placed: list[Obstacle] = []
    placed_polys: list[np.ndarray] = []

    def fits(poly: np.ndarray, others: list[np.ndarray]) -> bool:
        return _fits(poly, walls, others, bounds, (start.x, start.y))

    for i, o in enumerate(world.obstacles):
        if o.fixed:
            placed.append(o)
            placed_polys.append(originals[i])
            continue
        if rng.random() < r.remove_fraction:
            continue
        others = placed_polys + originals[i + 1 :]  # not yet moved pieces keep their place
        poly = originals[i]
        for _ in range(TRIES):
            cand = _moved(originals[i], rng, r.shift_m, math.radians(r.turn_deg))
            if fits(cand, others):
                poly = cand
                break
        placed.append(dataclasses.replace(o, polygon=tuple(map(tuple, poly.tolist()))))
        placed_polys.append(poly)

    area = np.array(world.survey_area, dtype=float)
    lo, hi = area.min(axis=0), area.max(axis=0)
    for _ in range(r.add):
        for _ in range(TRIES):
            side = rng.uniform(*ADDED_SIZE_M)
            cx, cy = rng.uniform(lo, hi)
            cand = geo.rectangle(cx, cy, side, side, rng.uniform(0, math.pi / 2))
            inside = geo.points_in_polygon(cand[:, 0], cand[:, 1], area).all()
            if inside and fits(cand, placed_polys):
                placed.append(Obstacle("box", tuple(map(tuple, cand.tolist()))))
                placed_polys.append(cand)
                break
    return dataclasses.replace(world, obstacles=tuple(placed))


def _moved(poly: np.ndarray, rng: np.random.Generator, shift: float, turn: float) -> np.ndarray:
    """`poly` turned by up to ±turn about its centroid and moved up to `shift` (uniform in a disc)."""
    a = rng.uniform(-turn, turn)
    d = shift * math.sqrt(rng.random())
    b = rng.uniform(0, 2 * math.pi)
    c = poly.mean(axis=0)
    rot = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    return (poly - c) @ rot + c + d * np.array([math.cos(b), math.sin(b)])


def _fits(
    poly: np.ndarray,
    walls: np.ndarray,
    others: list[np.ndarray],
    bounds: tuple[float, float, float, float],
    start: tuple[float, float],
) -> bool:
    """Whether `poly` lies in bounds, crosses no wall, overlaps no other polygon, clears the start."""
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    if lo[0] < bounds[0] or lo[1] < bounds[1] or hi[0] > bounds[2] or hi[1] > bounds[3]:
        return False
    edges = geo.polygon_edges(poly)
    near = [q for q in others if (q.min(axis=0) <= hi).all() and (q.max(axis=0) >= lo).all()]
    segs = np.vstack([walls, *(geo.polygon_edges(q) for q in near)])
    if geo.crossings(edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3], segs).any():
        return False
    for q in near:  # one inside the other without crossing edges
        if geo.points_in_polygon(q[:, 0], q[:, 1], poly).any():
            return False
        if geo.points_in_polygon(poly[:, 0], poly[:, 1], q).any():
            return False
    sx, sy = start
    if geo.points_in_polygon(np.array([sx]), np.array([sy]), poly)[0]:
        return False
    return bool(geo.point_segment_distance(sx, sy, edges).min() >= ROBOT_RADIUS_M + START_MARGIN_M)
