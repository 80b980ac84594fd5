"""A site floor map of the simulated office, made as SLAM makes one (scans inserted at known poses)."""

from __future__ import annotations

import numpy as np

from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import scan_points
from pipeline.slam.se2 import transform_points
from robot.sim.lidar import LASER_MOUNT, LidarParams, SimLidar

MOUNT = np.array([LASER_MOUNT[0], LASER_MOUNT[1], 0.0])


def one_sided(world) -> np.ndarray:
    return np.array([False] * sum(not w.lidar_transparent for w in world.walls)
                    + [True] * sum(len(o.polygon) for o in world.obstacles))


def scan_points_at(world, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One simulated S2 revolution at rest at `pose` → valid points in base_link (n, 2)."""

    def poses_fn(times: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(times)
        return np.full(k, pose[0]), np.full(k, pose[1]), np.full(k, pose[2])

    lidar = SimLidar(world.lidar_segments, one_sided(world), LidarParams(), rng, lambda: 0, poses_fn)
    scan = lidar.scan_at(0)
    sp = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max)
    return transform_points(MOUNT, sp.points)


def mapping_poses(world, spacing: float = 1.0) -> np.ndarray:
    """A lattice of free poses over the survey area (the robot's radius clear of furniture)."""
    from robot.features.autopilot import ROBOT_RADIUS_M

    poly = np.asarray(world.survey_area, dtype=float)
    lo, hi = poly.min(axis=0) + 0.4, poly.max(axis=0) - 0.4
    out = []
    for x in np.arange(lo[0], hi[0] + 1e-9, spacing):
        for y in np.arange(lo[1], hi[1] + 1e-9, spacing):
            if world.in_survey_area(x, y) and world.is_free(x, y, ROBOT_RADIUS_M + 0.05):
                out.append((x, y, 0.0))
    return np.array(out)


def office_map(world, seed: int = 5, resolution: float = 0.05) -> OccupancyGrid:
    """The site's floor map of `world` in its own frame (scans at `mapping_poses`)."""
    rng = np.random.default_rng(seed)
    grid = OccupancyGrid(resolution)
    for pose in mapping_poses(world):
        origin = transform_points(pose, MOUNT[None, :2])[0]
        grid.insert(origin, transform_points(pose, scan_points_at(world, pose, rng)))
    return grid


def site_session(world, prior: OccupancyGrid, start, seed: int = 2, **options):
    """A simulated robot standing at `start` (a Pose2D in the world = site frame) whose odometry
    starts at (0, 0, 0) like a real one's, in a started session with the `SitePoseEstimator` on
    `prior` (search inline), driven by a `ManualTeleop` in the middle gear
    → (sim, session, estimator, teleop)."""
    import dataclasses

    from robot.config import Config, replace_section
    from robot.core.clock import SimClock
    from robot.core.session import SurveySession
    from robot.devices import Pose2D
    from robot.features.sitelocalize import SitePoseEstimator
    from robot.sim import SimRobot
    from tests.robot._session_fakes import ManualTeleop

    config = replace_section(replace_section(Config(), "sim", seed=seed), "lidar", pose_estimator="lidar")
    clock = SimClock()
    sim = SimRobot(dataclasses.replace(world, start_pose=start), config, clock)
    est = SitePoseEstimator(prior, laser_mount=Pose2D(LASER_MOUNT[0], LASER_MOUNT[1], 0.0),
                            background=False, **options)
    session = SurveySession(sim.devices(), clock, config, pose_estimator=est,
                            initial_pose=Pose2D(0.0, 0.0, 0.0), survey_area=world.survey_area)
    teleop = ManualTeleop()
    session.set_teleop(teleop)
    session.set_gear(1)
    session.start()
    return sim, session, est, teleop
