"""SimRobot: the simulated X3 in a World, stepped at a fixed dt, firing its devices in time order.

`advance_to(t_ns)` runs physics (fixed `dt`) up to `t_ns` and fires every sensor sample whose
delivery time is <= t_ns, in time order (board reports and ground truth at their stamps, a lidar
revolution when it completes, a WiFi scan when its window ends), moving a SimClock along so that
callbacks see `clock.now_ns()` = their sample time. Under a WallClock (real-time mode) the runner
passes wall times and the clock is left alone.

People and doors (robot/sim/dynamics.py) move on the simulation clock, t = 0 at construction:
the lidar sees them at each revolution's mid-time, the collision model at each physics step.

Randomness: independent generators per subsystem from SeedSequence(config.sim.seed), so the same
seed gives the same run; the building's static radio fields come from the world's own seed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np

from robot.config import Config
from robot.core.clock import Clock
from robot.devices import Devices, GroundTruth, LinkState, LinkStatus, Pose2D, Twist
from robot.sim.board import BoardParams, SimBoard, board_params
from robot.sim.dynamics import Dynamics
from robot.sim.geometry import wrap_angle
from robot.sim.lidar import LidarParams, SimLidar
from robot.sim.motion import MotionModel, MotionParams, SimBase
from robot.sim.radio import RadioModel
from robot.sim.wifi import ScanTiming, SimWifiScanner
from robot.sim.world import World

HISTORY_STEPS = 4096  # 20 s of poses at 5 ms: covers any scan window


class SimGroundTruth:
    """`robot.devices.GroundTruthSource`: the true pose and body twist at 100 Hz."""

    name = "sim-ground-truth"

    def __init__(self, t0_ns: int, rate_hz: float, sampler) -> None:
        self._subs: list[Callable[[GroundTruth], None]] = []
        self._sample = sampler
        self.period_ns = round(1e9 / rate_hz)
        self.next_ns: int | None = t0_ns + self.period_ns
        self._last: int | None = None

    def subscribe(self, callback: Callable[[GroundTruth], None]) -> None:
        self._subs.append(callback)

    def link(self) -> LinkStatus:
        return LinkStatus(LinkState.OK, self._last, "simulator ground truth")

    def close(self) -> None:
        self.next_ns = None

    def fire(self, t_ns: int) -> None:
        x, y, yaw, _, vx, vy, wz, *_ = self._sample(t_ns)
        gt = GroundTruth(t_ns, Pose2D(x, y, wrap_angle(yaw)), Twist(vx, vy, wz))
        self.next_ns = t_ns + self.period_ns
        self._last = t_ns
        for cb in list(self._subs):
            cb(gt)


class SimRobot:
    """The simulated robot and building. See the module docstring and docs/architecture.md."""

    def __init__(
        self,
        world: World,
        config: Config,
        clock: Clock,
        *,
        motion: MotionParams | None = None,
        board: BoardParams | None = None,
        lidar: LidarParams | None = None,
        scan_timing: ScanTiming | None = None,
        ground_truth_hz: float = 100.0,
    ) -> None:
        self.world = world
        self.config = config
        self.clock = clock
        self._advance_clock = getattr(clock, "advance_to", None)
        seeds = np.random.SeedSequence(config.sim.seed).spawn(5)
        rng_motion, rng_board, rng_wifi, rng_lidar, _spare = (np.random.default_rng(s) for s in seeds)
        mp = motion or MotionParams()
        self.t0_ns = clock.now_ns()
        self._now = self.t0_ns
        self._dt_ns = round(mp.dt_s * 1e9)
        self._dt = self._dt_ns / 1e9
        self._k = 0  # physics steps taken
        self._t_phys = self.t0_ns
        self._lock = threading.RLock()

        s = world.start_pose
        self.dynamics = Dynamics(world.people if config.sim.people else (), world.doors)
        self._static_blocker = world._index.blocker_at
        self.motion = MotionModel(mp, (s.x, s.y, s.yaw), rng_motion, self._blocker)
        rc = config.robot
        limits = (min(rc.max_vx, mp.max_vx), min(rc.max_vy, mp.max_vy), min(rc.max_wz, mp.max_wz))
        self.base = SimBase(self.motion, clock, *limits)
        self._hist: list[tuple] = [()] * HISTORY_STEPS
        self._hist[0] = self._row()
        self.board = SimBoard(board or board_params(config), rng_board, self.t0_ns, self._sample)
        self.radio = RadioModel(world)
        self.wifi = SimWifiScanner(
            world,
            self.radio,
            config.wifi.frequencies_mhz,
            config.wifi.period_s,
            rng_wifi,
            self.t0_ns,
            self.now_ns,
            self.poses_at,
            scan_timing,
        )
        one_sided = np.array(
            [False] * sum(not w.lidar_transparent for w in world.walls)
            + [True] * sum(len(o.polygon) for o in world.obstacles)
        )
        self.lidar: SimLidar | None = None
        if config.lidar.backend != "none":
            self.lidar = SimLidar(
                world.lidar_segments,
                one_sided,
                lidar or LidarParams(),
                rng_lidar,
                self.now_ns,
                self.poses_at,
                extra_segments=self._dynamic_lidar_segments if self.dynamics else None,
            )
        self.ground_truth = SimGroundTruth(self.t0_ns, ground_truth_hz, self._sample)
        self._sources = [self.board, self.ground_truth, self.wifi] + ([self.lidar] if self.lidar else [])

    # ------------------------------------------------------------ public API
    def devices(self) -> Devices:
        """The simulated devices, for a SurveySession."""
        return Devices(self.base, self.board, self.wifi, self.lidar, self.ground_truth)

    def now_ns(self) -> int:
        """Simulated time reached by `advance_to`."""
        return self._now

    @property
    def collisions(self) -> int:
        """How many times the robot ran into a wall, furniture, a door or a person."""
        return self.motion.collisions

    @property
    def collisions_by_kind(self) -> dict[str, int]:
        """`collisions` split by what was hit: "wall", "furniture", "door", "person"."""
        return dict(self.motion.collisions_by_kind)

    def sim_time_s(self, t_ns: int) -> float:
        """Seconds since the simulation started (the clock of people, doors and hotspots)."""
        return (t_ns - self.t0_ns) / 1e9

    def true_pose(self) -> Pose2D:
        """The robot's true pose (base_link in map) now."""
        with self._lock:
            x, y, yaw = self._sample(self._now)[:3]
        return Pose2D(x, y, wrap_angle(yaw))

    def true_twist(self) -> Twist:
        """The robot's true body velocity now."""
        m = self.motion
        return Twist(m.vx, m.vy, m.wz)

    def advance_to(self, t_ns: int) -> None:
        """Step physics to `t_ns` and fire every sample due by then, in time order."""
        with self._lock:
            sources = self._sources
            while True:
                best = None
                best_t = t_ns + 1
                for src in sources:
                    nt = src.next_ns
                    if nt is not None and nt < best_t:
                        best, best_t = src, nt
                if best is None:
                    break
                self._step_until(best_t)
                if best_t > self._now:
                    self._now = best_t
                    if self._advance_clock is not None:
                        self._advance_clock(best_t)
                best.fire(best_t)
            self._step_until(t_ns)
            if t_ns > self._now:
                self._now = t_ns
                if self._advance_clock is not None:
                    self._advance_clock(t_ns)

    # ------------------------------------------------------------ moving things
    def _blocker(self, x0: float, y0: float, x1: float, y1: float, r: float) -> str | None:
        """What the step being taken (from the physics time reached to one dt later) runs into."""
        hit = self._static_blocker(x1, y1, r)
        if hit is None and self.dynamics:
            hit = self.dynamics.blocker(x0, y0, x1, y1, r, self.sim_time_s(self._t_phys + self._dt_ns))
        return hit

    def _dynamic_lidar_segments(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        return self.dynamics.lidar_segments(self.sim_time_s(t_ns))

    # ------------------------------------------------------------ state and history
    def _step_until(self, t_ns: int) -> None:
        m = self.motion
        board = self.board
        dt_ns, dt = self._dt_ns, self._dt
        hist = self._hist
        while self._t_phys + dt_ns <= t_ns:
            m.step()
            board.on_step(dt, m.wz)
            self._k += 1
            self._t_phys += dt_ns
            hist[self._k % HISTORY_STEPS] = self._row()

    def _row(self) -> tuple:
        m = self.motion
        t = m.travel
        w = m.wheels
        return (m.x, m.y, m.yaw, t[0], t[1], t[2], t[3], m.vx, m.vy, m.wz, m.ax, m.ay, w[0], w[1], w[2], w[3])

    def _sample(self, t_ns: int) -> tuple:
        """True state at `t_ns`: (x, y, yaw, travel[4], vx, vy, wz, ax, ay, wheels[4]).

        Interpolated in the step history, extrapolated (constant rates) past the last step.
        """
        kf = (t_ns - self.t0_ns) / self._dt_ns
        k0 = math.floor(kf)
        if k0 >= self._k:
            r = self._hist[self._k % HISTORY_STEPS]
            tau = (t_ns - self._t_phys) / 1e9
            x, y, yaw, vx, vy, wz = r[0], r[1], r[2], r[7], r[8], r[9]
            c, s = math.cos(yaw), math.sin(yaw)
            w = r[12:16]
            travel = [r[3 + i] + w[i] * tau for i in range(4)]
            return (
                x + (vx * c - vy * s) * tau,
                y + (vx * s + vy * c) * tau,
                yaw + wz * tau,
                travel,
                vx,
                vy,
                wz,
                r[10],
                r[11],
                list(w),
            )
        k0 = max(k0, self._k - HISTORY_STEPS + 1, 0)
        f = min(max(kf - k0, 0.0), 1.0)
        a = self._hist[k0 % HISTORY_STEPS]
        b = self._hist[(k0 + 1) % HISTORY_STEPS] if k0 < self._k else a
        v = [ai + (bi - ai) * f for ai, bi in zip(a, b, strict=False)]
        return (v[0], v[1], v[2], v[3:7], v[7], v[8], v[9], v[10], v[11], v[12:16])

    def poses_at(self, times_ns: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True (x, y, yaw) arrays at the given times (yaw unwrapped)."""
        rows = [self._sample(t)[:3] for t in times_ns]
        arr = np.array(rows, dtype=float).reshape(-1, 3)
        return arr[:, 0], arr[:, 1], arr[:, 2]
