"""Incremental 2-D SLAM front end: match each scan to the map built so far, then grow the map.

The odometry is the prior: the predicted pose is map→odom ∘ odom→base_link. The scan is matched
(correlative search + Gauss-Newton, `pipeline.slam.matcher`) against the likelihood field of the
occupancy grid, and the result replaces the prediction unless the match is untrustworthy:

* too few valid returns ("lidar dropout") or too few points on known map ("poor match": people
  around the robot, a door opened onto an unmapped room): the odometry prediction is used;
* the translation is unconstrained along one direction ("featureless", e.g. a long corridor):
  the matched pose is used across that direction, the odometry along it.

The scan is inserted into the map at keyframes (the robot moved or turned enough since the last
one) — fewer insertions keep the map sharp and the front end fast, as slam_toolbox's
minimum_travel_distance does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.slam.matcher import LikelihoodField, Match, correlative_search, refine
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import subsample, voxel_filter
from pipeline.slam.se2 import compose, inverse, relative, transform_points, wrap

STATUS_OK = "ok"


@dataclass(frozen=True)
class SlamParams:
    """Tuning of the front end (defaults: live, one Jetson-class core at 10 Hz)."""

    resolution: float = 0.05  # map cell (m)
    sigma: float = 0.05  # likelihood field width (m)
    voxel: float = 0.05  # matcher point voxel filter (m)
    max_points: int = 350  # matcher points per scan after the voxel filter
    map_voxel: float = 0.02  # points inserted into the map
    free_ray_stride: int = 3  # every n-th inserted point also clears its ray ...
    free_tail: float = 0.0  # ... and (> 0) every point the last this many metres of it
    free_margin_cells: float = 2.0  # rays clear space up to this many cells before their hit
    l_free: float = -0.4  # log-odds per crossing ray (hits add +0.9)
    max_range: float = 12.0  # ignore returns beyond (m)
    linear_window: float = 0.1  # correlative search half-width (m)
    angular_window: float = math.radians(3.0)
    angular_step: float = math.radians(1.0)
    coarse: int = 1  # >1: two-level search (offline, loop closure)
    iterations: int = 12  # Gauss-Newton
    keyframe_distance: float = 0.1  # insert into the map after this travel (m) ...
    keyframe_angle: float = math.radians(5.0)  # ... or this rotation
    min_points: int = 40  # fewer valid returns = dropout
    min_known_fraction: float = 0.3  # of points that land on the known map
    min_score: float = 0.35  # mean likelihood of the points on the known map
    degenerate_ratio: float = 0.1  # of the score curvature's eigenvalues (see matcher)
    # Tracking: refine from the prediction and search only when that leaves the search's central
    # cell (see `process`); off: always search first (offline, where the prior can be worse).
    search_only_when_lost: bool = True
    max_correction: float = 0.3  # a match further than this from the prediction is rejected (m)
    # Pull of the odometry prediction in the refinement, per point and axis (x, y, yaw): the
    # gyro's yaw over one scan is better than a scan match's, its position after slip is not.
    prior_weights: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # After a keyframe, update the likelihood field around the cells it changed (bit-identical);
    # off: rebuild it over the whole map (the old path, kept for benchmarks/slam_speed.py).
    incremental_field: bool = True

    def new_grid(self) -> OccupancyGrid:
        """An empty occupancy grid with these settings."""
        return OccupancyGrid(
            resolution=self.resolution,
            l_free=self.l_free,
            free_margin=self.free_margin_cells * self.resolution,
        )

    def insert_scan(self, grid: OccupancyGrid, origin: np.ndarray, world: np.ndarray) -> None:
        """Insert a keyframe's map points (world frame) seen from `origin` with these settings."""
        grid.insert(origin, world, world[:: max(1, self.free_ray_stride)], tail=self.free_tail)

    @classmethod
    def offline(cls) -> SlamParams:
        """Full quality for `wifi-survey slam`: finer cells, 3-4× the points, finer and wider search."""
        # Tuned on a 60 s simulated office survey (ATE RMSE, mm): 2.5 cm cells 8.5, 5 cm 5.2,
        # 4 cm 3.5; keyframes every 5 cm instead of 10 cm 6.4 vs 3.3 (more insertions, more
        # chances for a small error to enter the map).
        return cls(
            resolution=0.04,
            sigma=0.05,
            voxel=0.03,
            max_points=1200,
            map_voxel=0.01,
            # Every point clears its whole ray and every scan is searched: the faster settings
            # (every 8th ray + 0.3 m tails, search only when lost: 2× less CPU, docs/slam-speed.md)
            # cost the whole-floor survey 3.62 → 5.53 cm ATE (the search alone → 5.08 cm) for the
            # same corridor result (1.78 vs 1.77 cm) — docs/slam.md, "The merged tree".
            free_ray_stride=1,
            free_tail=0.0,
            linear_window=0.15,
            angular_window=math.radians(4.0),
            angular_step=math.radians(0.5),
            coarse=2,
            iterations=20,
            search_only_when_lost=False,
        )


@dataclass(frozen=True)
class ScanResult:
    """What the front end made of one scan.

    Attributes:
        pose: (3,) map → base_link at the scan's reference time.
        map_to_odom: (3,) the correction after this scan.
        status: "ok" or "degraded: <why>" (one line, for the operator).
        score: mean likelihood of the matched points on the known map (NaN if not matched).
        matched: the lidar match was used (fully or across a degenerate direction).
        keyframe: the scan was inserted into the map.
        hessian: (3, 3) Gauss-Newton information of the match (zeros if none).
        points: (n, 2) matcher points in the robot frame.
        map_points: (m, 2) float32 points inserted into the map (robot frame; keyframes only),
            so a pose graph can rebuild the map after optimisation.
    """

    pose: np.ndarray
    map_to_odom: np.ndarray
    status: str
    score: float
    matched: bool
    keyframe: bool
    hessian: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    map_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))


class ScanMatchingSlam:
    """Scan-to-map matching with an odometry prior and a growing occupancy grid.

    Args:
        params: tuning (`SlamParams()` live, `SlamParams.offline()` full quality).
        initial_map_to_odom: (3,) initial correction (default identity: map = odom at start).
    """

    def __init__(
        self, params: SlamParams | None = None, initial_map_to_odom: np.ndarray | None = None
    ) -> None:
        self.params = params or SlamParams()
        self.grid = self.params.new_grid()
        self.map_to_odom = (
            np.zeros(3) if initial_map_to_odom is None else np.asarray(initial_map_to_odom, dtype=float)
        )
        self._field: LikelihoodField | None = None
        self._field_rev = -1
        self._field_grid: OccupancyGrid | None = None  # the grid the field was built on
        self._last_key: np.ndarray | None = None
        self.scans = 0
        self.keyframes = 0
        self._poor_streak = 0  # consecutive scans with a low score: widen the search

    # ------------------------------------------------------------------ public
    def field(self) -> LikelihoodField | None:
        """The likelihood field of the current map (rebuilt lazily after map changes)."""
        if self.grid.log.size == 0:
            return None
        if self._field is None or self._field_rev != self.grid.revision:
            if self._can_update_field():
                assert self._field is not None and self.grid.last_change is not None
                self._field.update(self.grid.occupied(), self.grid.hit_offsets_at, self.grid.last_change[2])
                self._field_rev = self.grid.revision
                return self._field
            self._field = LikelihoodField(
                self.grid.occupied(),
                self.grid.x0,
                self.grid.y0,
                self.grid.resolution,
                self.params.sigma,
                self.grid.hit_offsets(),
            )
            self._field_grid = self.grid
            self._field_rev = self.grid.revision
        return self._field

    def process(self, points: np.ndarray, odom_pose: np.ndarray, laser_origin: np.ndarray) -> ScanResult:
        """Match one de-skewed scan and update the map.

        Args:
            points: (n, 2) valid returns in the robot frame at the scan's reference time.
            odom_pose: (3,) odom → base_link at that time.
            laser_origin: (2,) the laser's position in the robot frame (ray origin).
        """
        p = self.params
        self.scans += 1
        odom_pose = np.asarray(odom_pose, dtype=float)
        predicted = compose(self.map_to_odom, odom_pose)
        pts = points[np.hypot(points[:, 0], points[:, 1]) <= p.max_range] if len(points) else points
        match_pts = subsample(voxel_filter(pts, p.voxel), p.max_points)
        fld = self.field()
        if fld is None:  # first scan: it defines the map
            inserted = self._insert(predicted, pts, laser_origin)
            return ScanResult(
                predicted,
                self.map_to_odom.copy(),
                "initialising",
                math.nan,
                False,
                True,
                points=match_pts,
                map_points=inserted,
            )
        if len(match_pts) < p.min_points:
            return self._fallback(predicted, f"degraded: lidar dropout ({len(pts)} returns)", match_pts)

        lin, ang, coarse = p.linear_window, p.angular_window, p.coarse
        match = None
        if self._poor_streak:
            # Lost after poor matches (a fast turn the prior missed, a kidnap): search wider
            # until a good match is found again.
            lin, ang, coarse = min(4 * lin, 0.6), min(4 * ang, math.radians(45.0)), max(coarse, 4)
        elif p.search_only_when_lost:
            # Tracking: refine from the prediction first. When that converges inside the
            # search's central cell and angle step with a good score, the correlative search
            # would have returned the prediction itself (it did on all 599 matched scans of a
            # 60 s office survey) and is skipped; otherwise search and refine as usual.
            match = refine(fld, match_pts, predicted, p.iterations, p.degenerate_ratio, predicted,
                           p.prior_weights)
            if not self._near_prediction(match, predicted):
                match = None
        if match is None:
            start, _ = correlative_search(fld, match_pts, predicted, lin, ang, p.angular_step, coarse)
            match = refine(fld, match_pts, start, p.iterations, p.degenerate_ratio, predicted,
                           p.prior_weights)
        known_frac, score = self._quality(match, match_pts)
        self._poor_streak = self._poor_streak + 1 if score < p.min_score else 0
        if known_frac < p.min_known_fraction or score < p.min_score:
            # Too little of the scan is explained by the map: trust odometry, but keep mapping
            # when the robot is entering unexplored space (most points off the known map).
            result = self._fallback(predicted, f"degraded: poor match (score {score:.2f})", match_pts, score)
            if known_frac < p.min_known_fraction and self._is_keyframe(predicted):
                result = replace(result, keyframe=True, map_points=self._insert(predicted, pts, laser_origin))
            return result
        pose = match.pose
        status = STATUS_OK
        if match.degenerate_axis is not None:
            # Keep the matched pose across the unconstrained axis and odometry along it.
            axis = match.degenerate_axis
            along = float(np.dot(pose[:2] - predicted[:2], axis))
            pose = pose.copy()
            pose[:2] -= along * axis
            status = "degraded: featureless (odometry along the corridor)"
        if np.hypot(*(pose[:2] - predicted[:2])) > max(p.max_correction, lin):
            self._poor_streak += 1  # a good score far from the prior: confirm it with a wider search
            return self._fallback(predicted, "degraded: match jumped (rejected)", match_pts, score)
        self.map_to_odom = compose(pose, inverse(odom_pose))
        keyframe = self._is_keyframe(pose)
        inserted = self._insert(pose, pts, laser_origin) if keyframe else np.zeros((0, 2), np.float32)
        return ScanResult(
            pose, self.map_to_odom.copy(), status, score, True, keyframe, match.hessian, match_pts, inserted
        )

    # ------------------------------------------------------------------ internals
    def _can_update_field(self) -> bool:
        """The field was built on this grid, just before its last insert, which did not grow it."""
        fld, grid, change = self._field, self.grid, self.grid.last_change
        return bool(
            self.params.incremental_field and fld is not None and change is not None
            and self._field_grid is grid and change[0] == self._field_rev and change[1] == grid.revision
            and (fld.ny, fld.nx) == grid.log.shape and (fld.x0, fld.y0) == (grid.x0, grid.y0)
        )

    def _near_prediction(self, match: Match, predicted: np.ndarray) -> bool:
        """The refinement from the prediction stayed in the search grid's central pose (less
        than half a cell and half an angle step away) and explains the scan (score ≥ min_score)."""
        p = self.params
        d = match.pose - predicted
        half = 0.5 * self.grid.resolution
        return bool(abs(d[0]) < half and abs(d[1]) < half and abs(wrap(d[2])) < 0.5 * p.angular_step
                    and match.score >= p.min_score)

    def _quality(self, match: Match, pts: np.ndarray) -> tuple[float, float]:
        world = transform_points(match.pose, pts)
        spec = self.grid.spec()
        ix, iy, inside = spec.index(world[:, 0], world[:, 1])
        known = np.zeros(len(pts), dtype=bool)
        known[inside] = self.grid.log[iy[inside], ix[inside]] != 0.0  # grid.known() at these cells
        if not known.any():
            return 0.0, 0.0
        fld = self.field()
        assert fld is not None
        return float(known.mean()), float(np.minimum(fld.lookup(world[known]), 1.0).mean())

    def _fallback(
        self, predicted: np.ndarray, status: str, pts: np.ndarray, score: float = math.nan
    ) -> ScanResult:
        return ScanResult(predicted, self.map_to_odom.copy(), status, score, False, False, points=pts)

    def _is_keyframe(self, pose: np.ndarray) -> bool:
        if self._last_key is None:
            return True
        d = relative(self._last_key, pose)
        return bool(
            np.hypot(d[0], d[1]) >= self.params.keyframe_distance
            or abs(wrap(d[2])) >= self.params.keyframe_angle
        )

    def _insert(self, pose: np.ndarray, pts: np.ndarray, laser_origin: np.ndarray) -> np.ndarray:
        if len(pts) == 0:
            return np.zeros((0, 2), np.float32)
        p = self.params
        map_pts = voxel_filter(pts, p.map_voxel)
        world = transform_points(pose, map_pts)
        origin = transform_points(pose, np.asarray(laser_origin, dtype=float).reshape(1, 2))[0]
        p.insert_scan(self.grid, origin, world)
        self._last_key = pose.copy()
        self.keyframes += 1
        return map_pts.astype(np.float32)
