"""Supervised autonomy: the autopilot drives only while an operator is present and nothing is wrong.

`AutonomySupervisor` is consulted on every control tick while an autonomous source (the
autopilot) drives (`robot.core.session.SurveySession.control_tick`). The first rule broken names the
stop, in this order:

* presence (armed by a UI with an operator, `arm_operator`): the pad's presence button held, or
  the presence key pressed at least every `safety.presence_timeout_s`; a pad button that was held
  and is released is lost presence at once;
* UI freeze (armed with the operator): the UI's heartbeat older than `safety.ui_timeout_s` while
  the control loop runs;
* LiDAR dropout (when the robot has one): no scan for `safety.lidar_timeout_s`;
* low battery: the mean of the last `BATTERY_MEAN_S` of reports below `safety.battery_stop_v`
  (the mean, because the pack sags for a moment under a load step);
* stuck: linear motion commanded for `safety.stuck_s` while the odometry moved less than a
  quarter of it, or the scan-matched pose did (`lidar_pose`: the LiDAR sees the robot stand
  while its wheels slip against an obstacle). Raw range changes are no test: driving along a
  corridor keeps every beam to its parallel walls at its range (the office's hallway stopped the
  autopilot after 33 s that way); where the matcher cannot tell (a featureless corridor) it
  follows the odometry and the rule stays quiet;
* bounds: the pose more than `safety.bounds_margin_m` outside the operator's bounds polygon.

A stop is a *hold*: it latches until `resume` (an explicit operator key, never the next presence
ping). SSH drops and closed terminals end the process; `robot.core.safety.install_exit_stops` stops
the robot on that path. `should_return_home` is the battery-aware hook the autopilot calls.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot.config import SafetyConfig
from robot.devices import Pose2D, Twist
from robot.features.gridmode import point_in_polygon

NS_PER_S = 1_000_000_000
BATTERY_MEAN_S = 0.2  # low-battery rule: mean over this long (5 reports at 25 Hz)
BATTERY_TREND_S = 300.0  # discharge rate: a straight line through this long of per-second means
BATTERY_TREND_MIN_S = 30.0  # ... needing at least this much history
RETURN_TIME_FACTOR = 1.5  # the way home is assumed to take 1.5 × path length / speed
STUCK_MIN_CMD_MPS = 0.03  # slower commands are not "commanded motion"
STUCK_MOVE_FRACTION = 0.25  # odometry must show at least this share of the commanded distance
# the scan-matched path is summed over poses this far apart: the matcher's mm jitter per scan
# would add up to centimetres per second over every scan
MATCHED_STEP_NS = NS_PER_S // 2


def distance_outside(x: float, y: float, poly: Sequence[tuple[float, float]]) -> float:
    """0 inside the polygon, else the distance to its boundary (m)."""
    if point_in_polygon(x, y, poly):
        return 0.0
    a = np.asarray(poly, dtype=float)
    d = np.roll(a, -1, axis=0) - a
    along = (x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]
    t = np.clip(along / np.maximum((d * d).sum(axis=1), 1e-18), 0, 1)
    return float(np.hypot(a[:, 0] + t * d[:, 0] - x, a[:, 1] + t * d[:, 1] - y).min())


@dataclass(frozen=True)
class ReturnHome:
    """`should_return_home`'s answer: go now? and the estimate behind it."""

    go: bool
    reason: str
    volts_now: float | None
    volts_at_home: float | None  # predicted on arrival (None: no discharge rate measured yet)
    time_home_s: float


class AutonomySupervisor:
    """The stop rules of supervised autonomy (thread-safe; every time is the session clock's ns).

    Args:
        config: the [safety] section (timeouts, battery, stuck, bounds margin).
        bounds: the polygon the autopilot must stay in (map frame), or None (no bounds rule).
        has_lidar: the robot has a LiDAR (the dropout rule applies).
    """

    def __init__(self, config: SafetyConfig, bounds: Sequence[tuple[float, float]] | None = None,
                 has_lidar: bool = False) -> None:
        self.config = config
        self.has_lidar = has_lidar
        self._lock = threading.Lock()
        self._bounds = None if bounds is None else tuple((float(x), float(y)) for x, y in bounds)
        self._operator = False
        self._presence_ns: int | None = None
        self._pad_held = False
        self._pad_released = False
        self._heartbeat_ns: int | None = None
        self._lidar_ns: int | None = None
        # (stamp, x, y, path length so far) of the scan-matched poses
        self._matched: deque[tuple[int, float, float, float]] = deque()
        self._volts: deque[tuple[int, float]] = deque()
        self._volt_means: deque[tuple[float, float]] = deque()  # (t s, mean V) per second
        self._volt_bucket: list[float] = []
        self._volt_bucket_s: int | None = None
        self._motion: deque[tuple[int, float, float]] = deque()  # (t, odom distance, commanded distance)
        self._commanded_m = 0.0
        self._commanding_since: int | None = None
        self._odom_m = 0.0
        self._last_tick_ns: int | None = None
        self._hold: str | None = None
        self.home: Pose2D | None = None

    # ------------------------------------------------------------ operator
    def arm_operator(self, now_ns: int) -> None:
        """A UI with an operator runs this session: the presence and UI-freeze rules apply."""
        with self._lock:
            self._operator = True
            self._presence_ns = now_ns
            self._heartbeat_ns = now_ns

    @property
    def operator_armed(self) -> bool:
        return self._operator

    def presence(self, now_ns: int) -> None:
        """The operator's presence key."""
        with self._lock:
            self._presence_ns = now_ns
            self._pad_held = self._pad_released = False

    def pad_presence(self, held: bool, now_ns: int) -> None:
        """The pad's presence button, every tick (held → present; released after holding → lost)."""
        with self._lock:
            if held:
                self._presence_ns, self._pad_held, self._pad_released = now_ns, True, False
            elif self._pad_held:
                self._pad_held, self._pad_released = False, True

    def ui_heartbeat(self, now_ns: int) -> None:
        """The UI's event loop is alive (called from a UI timer)."""
        self._heartbeat_ns = now_ns

    def presence_left_s(self, now_ns: int) -> float | None:
        """Seconds until the presence key is due (None: not armed, or the pad is held)."""
        if not self._operator or self._pad_held or self._presence_ns is None:
            return None
        return self.config.presence_timeout_s - (now_ns - self._presence_ns) / NS_PER_S

    # ------------------------------------------------------------ sensors
    def lidar_scan(self, stamp_ns: int) -> None:
        with self._lock:
            self._lidar_ns = stamp_ns

    def lidar_pose(self, stamp_ns: int, x: float, y: float) -> None:
        """The pose the scan matcher found for the scan at `stamp_ns` (the stuck rule's LiDAR test)."""
        with self._lock:
            run = 0.0
            if self._matched:
                t0, x0, y0, run = self._matched[-1]
                if stamp_ns - t0 < MATCHED_STEP_NS:  # a path of steps, not of every scan's jitter
                    return
                run += math.hypot(x - x0, y - y0)
            self._matched.append((stamp_ns, float(x), float(y), run))
            keep = stamp_ns - int((self.config.stuck_s + 0.5) * NS_PER_S)
            while len(self._matched) > 1 and self._matched[1][0] <= keep:
                self._matched.popleft()

    def battery(self, stamp_ns: int, volts: float) -> None:
        with self._lock:
            self._volts.append((stamp_ns, float(volts)))
            while self._volts and self._volts[0][0] < stamp_ns - int(BATTERY_MEAN_S * NS_PER_S):
                self._volts.popleft()
            second = stamp_ns // NS_PER_S
            if self._volt_bucket_s is not None and second != self._volt_bucket_s and self._volt_bucket:
                self._volt_means.append((float(self._volt_bucket_s), float(np.mean(self._volt_bucket))))
                self._volt_bucket = []
                while self._volt_means and self._volt_means[0][0] < second - BATTERY_TREND_S:
                    self._volt_means.popleft()
            self._volt_bucket_s = second
            self._volt_bucket.append(float(volts))

    def odometry(self, distance_m: float) -> None:
        """The odometry's cumulative distance (m)."""
        self._odom_m = float(distance_m)

    def battery_volts(self) -> float | None:
        """Mean of the last BATTERY_MEAN_S of reports (None: none yet)."""
        with self._lock:
            return float(np.mean([v for _, v in self._volts])) if self._volts else None

    # ------------------------------------------------------------ bounds and home
    def set_bounds(self, polygon: Sequence[tuple[float, float]] | None) -> None:
        """The operator's bounds (map frame; None: none)."""
        with self._lock:
            self._bounds = None if polygon is None else tuple((float(x), float(y)) for x, y in polygon)

    @property
    def bounds(self) -> tuple[tuple[float, float], ...] | None:
        return self._bounds

    def start(self, now_ns: int, home: Pose2D) -> None:
        """The autopilot takes over at `home` (an operator's act: counts as presence)."""
        with self._lock:
            self.home = home
            self._presence_ns = now_ns
            self._pad_released = False
            self._heartbeat_ns = now_ns if self._operator else self._heartbeat_ns
            self._motion.clear()
            self._commanding_since = None
            self._last_tick_ns = None

    # ------------------------------------------------------------ the hold
    @property
    def held(self) -> bool:
        return self._hold is not None

    @property
    def hold_reason(self) -> str:
        return self._hold or ""

    def hold(self, reason: str) -> bool:
        """Latch a stop (True if it was not latched)."""
        with self._lock:
            fresh = self._hold is None
            if fresh:
                self._hold = reason
            return fresh

    def resume(self, now_ns: int) -> bool:
        """The operator's explicit resume: release the hold, presence and stuck windows restart."""
        with self._lock:
            was = self._hold is not None
            self._hold = None
            self._presence_ns = now_ns
            self._pad_held = self._pad_released = False
            if self._operator:
                self._heartbeat_ns = now_ns
            self._motion.clear()
            self._commanding_since = None
            return was

    # ------------------------------------------------------------ the rules
    def check(self, now_ns: int, pose: Pose2D, sent: Twist) -> str | None:
        """The first rule broken now (a one-line reason), else None. `sent`: the last command sent."""
        with self._lock:
            self._track_motion(now_ns, sent)
            cfg = self.config
            if self._operator:
                if self._pad_released:
                    return "presence lost: pad button released"
                presence_ns, beat_ns = self._presence_ns, self._heartbeat_ns
                if presence_ns is not None and now_ns - presence_ns > cfg.presence_timeout_s * NS_PER_S:
                    return f"presence lost: no presence key for {cfg.presence_timeout_s:g} s"
                if beat_ns is not None and now_ns - beat_ns > cfg.ui_timeout_s * NS_PER_S:
                    age = (now_ns - beat_ns) / NS_PER_S
                    return f"UI frozen: no heartbeat for {age:.2f} s"
            if self.has_lidar:
                last = self._lidar_ns
                if last is None:
                    last = self._lidar_ns = now_ns  # the dropout clock starts with the autopilot
                if now_ns - last > cfg.lidar_timeout_s * NS_PER_S:
                    return f"LiDAR dropout: no scan for {(now_ns - last) / NS_PER_S:.2f} s"
            if self._volts:
                volts = sum(v for _, v in self._volts) / len(self._volts)
                if volts < cfg.battery_stop_v:
                    return f"low battery: {volts:.2f} V < {cfg.battery_stop_v:g} V"
            stuck = self._stuck(now_ns)
            if stuck:
                return stuck
            if self._bounds is not None:
                out = distance_outside(pose.x, pose.y, self._bounds)
                if out > cfg.bounds_margin_m:
                    return f"left the bounds: ({pose.x:.2f}, {pose.y:.2f}) is {out:.2f} m outside"
        return None

    def _track_motion(self, now_ns: int, sent: Twist) -> None:
        speed = math.hypot(sent.vx, sent.vy)
        if self._last_tick_ns is not None:
            self._commanded_m += speed * (now_ns - self._last_tick_ns) / NS_PER_S
        self._last_tick_ns = now_ns
        if speed < STUCK_MIN_CMD_MPS:
            self._commanding_since = None
            self._motion.clear()
            return
        if self._commanding_since is None:
            self._commanding_since = now_ns
        self._motion.append((now_ns, self._odom_m, self._commanded_m))
        keep = now_ns - int((self.config.stuck_s + 0.5) * NS_PER_S)
        while len(self._motion) > 1 and self._motion[1][0] <= keep:
            self._motion.popleft()

    def _stuck(self, now_ns: int) -> str | None:
        window = int(self.config.stuck_s * NS_PER_S)
        if self._commanding_since is None or now_ns - self._commanding_since < window:
            return None
        then = next((m for m in reversed(self._motion) if m[0] <= now_ns - window), None)
        if then is None:
            return None
        commanded = self._commanded_m - then[2]
        moved = self._odom_m - then[1]
        if moved < STUCK_MOVE_FRACTION * commanded:
            return (f"stuck: {commanded:.2f} m commanded in {self.config.stuck_s:g} s, "
                    f"odometry moved {moved:.2f} m")
        if self._lidar_moved(window) < STUCK_MOVE_FRACTION * commanded:
                    return (f"stuck: {commanded:.2f} m commanded in {self.config.stuck_s:g} s, "
                            f"the LiDAR saw no motion (wheels slipping?)")
        return None

    def _lidar_moved(self, window: int) -> float:
        """The scan-matched pose's path length over the last `window` ns — a path, as the commanded
        distance is: forward and back again is motion (inf: no matched poses spanning the window,
        e.g. an odometry-only estimator; the test does not apply)."""
        if len(self._matched) < 2:
            return math.inf
        t_now, _, _, run = self._matched[-1]
        then = next((m for m in reversed(self._matched) if m[0] <= t_now - window), None)
        return math.inf if then is None else run - then[3]

    # ------------------------------------------------------------ battery-aware return
    def discharge_v_per_s(self) -> float | None:
        """The measured discharge rate (V/s, ≥ 0) over the last BATTERY_TREND_S, None before
        BATTERY_TREND_MIN_S of reports."""
        with self._lock:
            pts = list(self._volt_means)
        if len(pts) < 2 or pts[-1][0] - pts[0][0] < BATTERY_TREND_MIN_S:
            return None
        t = np.array([p[0] for p in pts])
        v = np.array([p[1] for p in pts])
        slope = float(np.polyfit(t - t[0], v, 1)[0])
        return max(0.0, -slope)

    def should_return_home(self, path_home_m: float, speed_mps: float) -> ReturnHome:
        """Whether the autopilot should drive back to its start now.

        Args:
            path_home_m: length of the planned path from here to `home` (the autopilot's planner).
            speed_mps: the speed it will drive home at.

        The time home is RETURN_TIME_FACTOR × path / speed; the battery on arrival is predicted
        from the measured discharge rate and must stay `safety.battery_home_reserve_v` above
        `safety.battery_stop_v`. Without a measured rate yet the answer is "not yet" unless the
        battery is already within the reserve.
        """
        volts = self.battery_volts()
        time_home = RETURN_TIME_FACTOR * max(0.0, path_home_m) / max(speed_mps, 1e-3)
        floor = self.config.battery_stop_v + self.config.battery_home_reserve_v
        if volts is None:
            return ReturnHome(False, "no battery reading", None, None, time_home)
        rate = self.discharge_v_per_s()
        if rate is None:
            go = volts <= floor
            why = (f"battery {volts:.2f} V within the reserve ({floor:.2f} V)" if go
                   else "discharge rate not measured yet")
            return ReturnHome(go, why, volts, None, time_home)
        at_home = volts - rate * time_home
        go = at_home <= floor
        why = (f"battery {volts:.2f} V, {at_home:.2f} V predicted at home after {time_home:.0f} s "
               f"({'≤' if go else '>'} {floor:.2f} V)")
        return ReturnHome(go, why, volts, at_home, time_home)


__all__ = ["AutonomySupervisor", "ReturnHome", "distance_outside"]
