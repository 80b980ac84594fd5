"""Build the devices a session drives: the simulator by default, real drivers when configured.

`build(config, clock)` never touches hardware for the simulator; for a real robot it lazily
imports `robot.devices.drivers.build.build_real_devices` (so a machine without serial/evdev support still
runs everything else). `build_session` wires a SurveySession to what `build` returned (survey
area, reachable floor and start pose from the simulator's world; the configured pose estimator).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import InputError
from robot.config import Config
from robot.core.clock import Clock, SimClock
from robot.devices import Devices, Pose2D, PoseEstimator


def load_sim_world(config: Config) -> Any:
    """The world of [sim] world (a TOML path), or the packaged office when empty; its furniture
    rearranged (robot/sim/rearrange.py) when [sim] furniture_shift_m > 0."""
    from robot.sim import default_world, load_world
    from robot.sim.rearrange import Rearrangement, rearrange

    world = load_world(config.sim.world) if config.sim.world else default_world()
    if config.sim.furniture_shift_m > 0:
        world = rearrange(world, Rearrangement(config.sim.furniture_shift_m, seed=config.sim.furniture_seed))
    return world


def build(config: Config, clock: Clock | None = None, world: Any = None) -> tuple[Devices, Any]:
    """Devices for `config` → (devices, SimRobot or None).

    Args:
        config: the configuration; `robot.backend == "sim"` selects the simulator.
        clock: the clock (simulator: a SimClock, created when None; real: WallClock by default).
        world: a loaded world for the simulator (default: from [sim] world).
    """
    if config.uses_simulator:
        from robot.sim import SimRobot

        if clock is None:
            clock = SimClock()
        world = load_sim_world(config) if world is None else world
        sim = SimRobot(world, config, clock)
        return sim.devices(), sim
    from robot.core.clock import WallClock

    try:
        from robot.devices.drivers.build import build_real_devices
    except ImportError as exc:
        raise InputError(f"real robot drivers are not available ({exc})") from None
    return build_real_devices(config, clock or WallClock()), None


def laser_mount() -> Pose2D:
    """base_link → laser in the plane (the mount the recorder's /tf_static states)."""
    from robot.core.rosmsg import STATIC_TRANSFORMS

    (lx, ly, _lz), (_r, _p, lyaw) = STATIC_TRANSFORMS["laser"]
    return Pose2D(lx, ly, lyaw)


def build_estimator(config: Config) -> PoseEstimator | None:
    """The pose estimator [lidar] pose_estimator selects (None = odometry only)."""
    if config.lidar.pose_estimator == "odom":
        return None
    from robot.core.pose import make_pose_estimator

    return make_pose_estimator(config, laser_mount=laser_mount())


@dataclass
class SessionParts:
    """A wired session and what it drives (close() shuts everything down, stop frame last)."""

    session: Any  # robot.core.session.SurveySession
    devices: Devices
    sim: Any  # SimRobot | None
    world: Any  # World | None
    clock: Clock

    def close(self) -> None:
        """Close the session (stops recording, stop frame), then the devices (idempotent)."""
        self.session.close()
        for dev in (self.devices.base, self.devices.lidar, self.devices.wifi):
            close = getattr(dev, "close", None)
            if close is not None:
                with contextlib.suppress(Exception):
                    close()


def reachable_cell_mask(world: Any, spec: Any, radius: float, sub: int = 5) -> np.ndarray:
    """(ny, nx) cells of `spec` holding at least one point the robot's centre can reach."""
    from robot.core.aggregates import polygon_mask

    offs = (np.arange(sub) + 0.5) / sub
    xs = spec.x0 + (np.arange(spec.nx)[:, None] + offs[None, :]).ravel() * spec.cell
    ys = spec.y0 + (np.arange(spec.ny)[:, None] + offs[None, :]).ravel() * spec.cell
    gx, gy = np.meshgrid(xs, ys)
    free = world.free_mask(gx, gy, radius)
    free = free.reshape(spec.ny, sub, spec.nx, sub).any(axis=(1, 3))
    return free & polygon_mask(spec, world.survey_area)


def surveyable_cells(world: Any, cell: float) -> Callable[[float, float], bool]:
    """(x, y) → whether that coverage cell holds floor the robot's centre can reach."""
    from pipeline.grid import GridSpec
    from robot.sim import ROBOT_RADIUS_M

    poly = np.asarray(world.survey_area, dtype=float)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=cell)
    mask = reachable_cell_mask(world, spec, ROBOT_RADIUS_M)

    def surveyable(x: float, y: float) -> bool:
        ix, iy, inside = spec.index(np.array([x]), np.array([y]))
        return bool(inside[0] and mask[iy[0], ix[0]])

    return surveyable


def sim_odom_origin(config: Config, sim: Any) -> Pose2D | None:
    """Where the session's odometry starts: the simulator's true start pose ([sim] odom_origin =
    "world"), or None = (0, 0, 0) as on a real robot ("start", and every real robot)."""
    if sim is None or config.sim.odom_origin == "start":
        return None
    return sim.true_pose()


def build_session(
    config: Config,
    clock: Clock | None = None,
    on_event: Callable[[Any], None] | None = None,
    world: Any = None,
    pose_estimator: PoseEstimator | None = None,
) -> SessionParts:
    """Devices + a SurveySession wired for them: the simulator's world gives the survey area, the
    reachable floor and the start pose; [lidar] pose_estimator selects the estimator.
    The session is not started (call `parts.session.start()`). `pose_estimator` replaces the
    configured one (a site's, `robot.features.sitesession`)."""
    from robot.core.session import SurveySession

    if config.uses_simulator:
        clock = clock or SimClock()
        world = load_sim_world(config) if world is None else world
    devices, sim = build(config, clock, world)
    if sim is None:
        from robot.core.clock import WallClock

        clock = clock or WallClock()
        world = None
    assert clock is not None
    session = SurveySession(
        devices, clock, config, on_event=on_event, pose_estimator=pose_estimator or build_estimator(config),
        initial_pose=sim_odom_origin(config, sim),
        survey_area=world.survey_area if world is not None else None,
        free_floor=surveyable_cells(world, config.survey.cell_size_m) if world is not None else None,
    )
    return SessionParts(session, devices, sim, world, clock)
