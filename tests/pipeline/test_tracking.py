"""pipeline.tracking: free space from a map, the particle filter, recovery, smoothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.grid import GridSpec
from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED, PIX_UNKNOWN
from pipeline.tracking import FreeSpace, Observation, ParticleTracker, TrackConfig


def two_rooms(cell: float = 0.1) -> FreeSpace:
    """Two 5 × 4 m rooms side by side (x 0–5 and 5–10), a wall at x = 5 with a 1 m door at
    y 1.5–2.5, walls all round, unknown outside."""
    spec = GridSpec(-0.5, -0.5, cell, round(11 / cell), round(5 / cell))
    x = spec.x0 + (np.arange(spec.nx) + 0.5) * cell
    y = spec.y0 + (np.arange(spec.ny) + 0.5) * cell
    gx, gy = np.meshgrid(x, y)
    pixels = np.full((spec.ny, spec.nx), PIX_UNKNOWN, np.uint8)
    inside = (gx > 0) & (gx < 10) & (gy > 0) & (gy < 4)
    pixels[inside] = PIX_FREE
    wall = (np.abs(gx - 5) < 0.1) & ~((gy > 1.5) & (gy < 2.5))
    border = ((np.abs(gx) < 0.1) | (np.abs(gx - 10) < 0.1) | (np.abs(gy) < 0.1) | (np.abs(gy - 4) < 0.1)) \
        & (gx > -0.1) & (gx < 10.1) & (gy > -0.1) & (gy < 4.1)
    pixels[wall | border] = PIX_OCCUPIED
    return FreeSpace.from_map(spec, pixels)


def walk(n: int = 80, speed: float = 0.3) -> np.ndarray:
    """(n, 3) poses 1 s apart: along room A at y 1, through the door, back along room B at y 3."""
    pts = [(1.0, 1.0), (4.0, 1.0), (4.0, 2.0), (6.0, 2.0), (6.0, 3.0), (9.0, 3.0), (9.0, 1.0), (6.5, 1.0)]
    seg = np.array(pts)
    lengths = np.hypot(*np.diff(seg, axis=0).T)
    s = np.minimum(np.arange(n) * speed, lengths.sum() - 1e-6)
    k = np.searchsorted(np.cumsum(lengths), s, side="right")
    start = np.concatenate([[0], np.cumsum(lengths)])[k]
    frac = ((s - start) / lengths[k])[:, None]
    xy = seg[k] + frac * (seg[k + 1] - seg[k])
    d = seg[k + 1] - seg[k]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.column_stack([xy, yaw])


def _odometry_frame(poses: np.ndarray, angle: float = 0.7,
                    shift: tuple[float, float] = (3.0, -2.0)) -> np.ndarray:
    """The same poses in an odometry frame rotated and shifted against the map."""
    c, s = math.cos(angle), math.sin(angle)
    x = c * poses[:, 0] - s * poses[:, 1] + shift[0]
    y = s * poses[:, 0] + c * poses[:, 1] + shift[1]
    return np.column_stack([x, y, poses[:, 2] + angle])


def _track(space: FreeSpace, truth: np.ndarray, single: np.ndarray, odom: np.ndarray | None,
           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    tracker = ParticleTracker(space, TrackConfig(particles=1000, sigma_m=1.0, seed=seed))
    points = [tracker.step(float(i), single[i], None if odom is None else tuple(odom[i]))
              for i in range(len(truth))]
    return np.array([p.xy for p in points]), tracker.smoothed()


def _errors(xy: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.hypot(*(xy - truth[:, :2]).T)


def test_free_space_walls_doors_and_coarsening() -> None:
    space = two_rooms(0.05)
    assert space.contains(np.array([[2.0, 2.0], [7.0, 2.0]])).all()
    assert space.in_wall(np.array([[5.0, 0.5]]))[0] and not space.contains(np.array([[5.0, 0.5]]))[0]
    assert not space.contains(np.array([[20.0, 2.0], [-3.0, 1.0]])).any()  # off the map
    a = np.array([[4.0, 0.8], [4.0, 2.0]])
    b = np.array([[6.0, 0.8], [6.0, 2.0]])
    assert space.passable(a, b).tolist() == [False, True]  # through the wall / through the door
    coarse = space.coarsened(0.1)
    assert coarse.spec.cell == pytest.approx(0.1)
    assert coarse.passable(a, b).tolist() == [False, True]  # the wall stays closed, the door open
    assert coarse.in_wall(np.array([[5.0, 0.5]]))[0]
    assert 0.9 * space.area_m2 < coarse.area_m2 <= space.area_m2  # walls thicken, free space shrinks


def test_observation_mixture_density_and_samples() -> None:
    a, b = Observation.point(np.array([0.0, 0.0]), 1.0), Observation.point(np.array([10.0, 0.0]), 0.5)
    mix = Observation.mix([(3.0, a), (1.0, b)])
    assert mix.weights.tolist() == [0.75, 0.25]
    dens = mix.density(np.array([[0.0, 0.0], [10.0, 0.0]]))
    assert dens[0] == pytest.approx(0.75 / (2 * math.pi))
    assert dens[1] == pytest.approx(0.25 / (2 * math.pi * 0.25))
    draws = mix.sample(4000, np.random.default_rng(0))
    assert np.mean(draws[:, 0] > 5) == pytest.approx(0.25, abs=0.03)


def test_tracking_beats_single_scans_with_and_without_odometry_and_never_in_a_wall() -> None:
    space, truth = two_rooms(), walk()
    rng = np.random.default_rng(3)
    single = truth[:, :2] + rng.normal(0, 0.8, (len(truth), 2))  # noisy single-scan estimates
    e_single = _errors(single, truth).mean()
    odom = _odometry_frame(truth)  # exact increments, unknown frame: the headings must find it
    filtered, smoothed = _track(space, truth, single, odom)
    assert _errors(filtered, truth)[10:].mean() < 0.5 * e_single
    assert _errors(smoothed, truth).mean() < 0.4 * e_single
    filtered_walk, smoothed_walk = _track(space, truth, single, None)
    assert _errors(filtered_walk, truth).mean() < 0.8 * e_single
    assert _errors(smoothed_walk, truth).mean() < 0.7 * e_single
    for xy in (filtered, smoothed, filtered_walk, smoothed_walk):
        assert not space.in_wall(xy).any() and space.contains(xy).all()


def test_same_seed_same_track_other_seed_another() -> None:
    space, truth = two_rooms(), walk(30)
    single = truth[:, :2] + np.random.default_rng(1).normal(0, 0.8, (30, 2))
    a, _ = _track(space, truth, single, None, seed=4)
    b, _ = _track(space, truth, single, None, seed=4)
    c, _ = _track(space, truth, single, None, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_recovers_from_a_kidnapping_within_ten_scans() -> None:
    space, truth = two_rooms(), walk(80)
    rng = np.random.default_rng(7)
    # the device is carried from room A (scan 30) to room B without the odometry seeing it
    carried = truth.copy()
    carried[30:, :2] = truth[30:, :2] + np.array([0.0, 0.0])
    carried[30:, 0] = np.clip(truth[30:, 0] + 4.5, 5.5, 9.5)
    odom = _odometry_frame(np.vstack([truth[:30], truth[30:] - truth[30] + truth[29]]))
    single = carried[:, :2] + rng.normal(0, 0.6, (80, 2))
    for with_odom in (odom, None):
        filtered, _ = _track(space, carried, single, with_odom)
        err = _errors(filtered, carried)
        recovered = next(i for i in range(30, 75) if np.all(err[i : i + 5] < 1.0))
        assert recovered - 30 <= 10


def test_no_estimates_and_bad_settings() -> None:
    space = two_rooms()
    tracker = ParticleTracker(space, TrackConfig(particles=200))
    point = tracker.step(0.0, None)  # no estimate yet: spread over the free space
    assert point.single is None and point.spread_m > 2.0 and space.contains(point.xy[None])[0]
    point = tracker.step(1.0, np.array([2.0, 2.0]))
    assert np.hypot(*(point.xy - [2.0, 2.0])) < 1.0
    for bad in ({"particles": 3}, {"sigma_m": 0.0}, {"walk_mps": float("nan")}, {"outlier": 1.0}):
        with pytest.raises(ValueError):
            ParticleTracker(space, TrackConfig(**bad))


def test_map_pixels_read_as_map_server_reads_them() -> None:
    spec = GridSpec(0.0, 0.0, 1.0, 6, 1)
    pixels = np.array([[PIX_FREE, 255, PIX_UNKNOWN, 100, 60, PIX_OCCUPIED]], np.uint8)  # y-up rows
    space = FreeSpace.from_map(spec, pixels)
    assert space.free[0].tolist() == [True, True, False, False, False, False]  # unknown is not free
    assert space.occupied[0].tolist() == [False, False, False, False, True, True]
