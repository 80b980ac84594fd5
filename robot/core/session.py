"""The survey session: devices in, safe commands out, everything recorded and aggregated.

One `SurveySession` owns the control loop step (`control_tick`: teleop → safety supervisor →
base, re-sent at `safety.command_rate_hz` by the runner), the odometry, the pose estimator hook,
the bag recorder and the live aggregates. Device callbacks may come from any thread (real
drivers) or from the simulator's step; the session's state is guarded by locks and `stats()`
is a frozen snapshot. See docs/architecture.md "Session" for the contract the TUI relies on.
"""

from __future__ import annotations

import bisect
import contextlib
import errno
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import schema
from pipeline.errors import InputError
from pipeline.floors import FLOOR_KIND, floor_event_data, floor_setting
from pipeline.grid import CoverageQuality, GridSpec
from robot.config import Config
from robot.core import cdr, rosmsg
from robot.core.aggregates import FloorAggregates, FloorKey, LiveAggregates, polygon_mask
from robot.core.clock import Clock
from robot.core.odometry import OdomSample, WheelImuOdometry, wrap_angle
from robot.core.recorder import BagRecorder
from robot.core.safety import SafetyDecision, SafetySupervisor
from robot.core.teleop import caps_from_config, clamp_gear, twist_from_teleop
from robot.devices import (
    ZERO_TWIST,
    Devices,
    EncoderReport,
    GroundTruth,
    ImuReport,
    LaserScanData,
    LinkState,
    LinkStatus,
    Pose2D,
    PoseEstimator,
    SpeedReport,
    TeleopEvent,
    TeleopSource,
    TeleopState,
    Twist,
    WifiScan,
)
from robot.features.governor import GovernorState, SpeedGovernor
from robot.features.gridmode import GridCollector, GridPlan, GridProgress, event_data
from robot.features.supervision import AutonomySupervisor

NS_PER_S = 1_000_000_000
_POSE_HISTORY_S = 60.0
_BATTERY_PERIOD_NS = NS_PER_S  # /battery at 1 Hz (the board reports 25 Hz)
_DRIFT_PERIOD_NS = NS_PER_S // 10  # drift against ground truth is sampled at 10 Hz
# The sensor-rate topics' bytes straight from templates (robot/core/cdr.py: the same bytes as rosmsg)
_ODOM_CDR = cdr.odometry_encoder(schema.ODOM_FRAME, schema.BASE_FRAME)
_ODOM_TF_CDR = cdr.planar_tf_encoder(schema.ODOM_FRAME, schema.BASE_FRAME)
_MAP_TF_CDR = cdr.planar_tf_encoder(schema.MAP_FRAME, schema.ODOM_FRAME)
_POSE_CDR = cdr.pose_stamped_encoder(schema.MAP_FRAME)
_IMU_CDR = cdr.imu_encoder(schema.IMU_FRAME)
_SCAN_CDR = cdr.laser_scan_encoder(schema.LASER_FRAME)
_LINK_CHECK_NS = NS_PER_S // 2  # how often the control loop looks at the WiFi scanner's link
_DEFAULT_AREA = ((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0))


@dataclass(frozen=True)
class SessionEvent:
    """Something the operator should see. level: "info" | "warning" | "error"."""

    stamp_ns: int
    level: str
    kind: str  # "recording" | "estop" | "teleop" | "scan" | "fault" | "mark" | "grid" | "safety" | "floor"
    text: str


@dataclass(frozen=True)
class SessionStats:
    """A frozen snapshot for the TUI (cheap; take it at the UI's refresh rate)."""

    recording: bool
    bag_path: Path | None
    bag_bytes: int
    elapsed_s: float  # of the current recording, else since the session started
    scans_total: int
    scan_rate_hz: float
    rp_per_s: float
    rp_per_m2: float
    aps_seen: int
    area_covered_m2: float
    distance_m: float
    speed_mps: float
    pose: Pose2D
    pose_source: str
    battery_v: float | None
    links: dict[str, LinkStatus]
    teleop_source: str
    gear: int
    deadman: bool
    estop_latched: bool
    estop_reason: str
    last_cmd: Twist
    # Additions beyond the contract's list (all defaulted):
    coverage_fraction: float = 0.0  # covered share of the surveyable cells
    safety_reason: str = "idle"  # why the last command was what it was ("ok", "stale", ...)
    recorder_backlog: int = 0  # messages queued, not yet on disk
    messages_written: int = 0
    grid: GridProgress | None = None
    true_pose: Pose2D | None = None  # simulator only
    drift_m: float | None = None  # |estimated − true| position now (simulator only)
    max_drift_m: float | None = None
    estimator_status: str = "ok"
    floor: int | None = None  # the floor the operator set (None: never set); the counts above are its own
    building: str | None = None
    floors_surveyed: int = 0  # floors with scans in this recording (or session), the current one included
    scans_all_floors: int = 0
    governor: GovernorState | None = None  # the speed governor (robot/features/governor.py)
    autonomy_hold: str = ""  # why the autopilot was stopped ("" = not held; robot/features/supervision.py)
    presence_left_s: float | None = None  # until the presence key is due (autopilot with an operator)
    autonomous: bool = False  # an autonomous source (the autopilot) is driving
    coverage: CoverageQuality | None = None  # scans per surveyable cell against [survey] samples_per_cell
    time_to_target_s: float | None = None  # first sample → 95 % of the cells at the target


class SensingFeed:
    """The live state the session publishes for its survey features (the autopilot's `Sensing`).

    It holds no device and no session, so a feature given it cannot reach the hardware or the
    simulator behind them: the pose, the newest lidar scan, the estimator (its map) and the
    current floor's aggregates (scans per cell); and the supervisor's battery verdict and the
    autopilot's start (`supervision`: the AutonomySupervisor, which holds no device either).
    """

    def __init__(self, estimator: PoseEstimator, pose: Pose2D,
                 supervision: AutonomySupervisor | None = None) -> None:
        self.estimator = estimator
        self.pose = pose
        self.supervision = supervision
        self.scan: LaserScanData | None = None
        self.aggregates: LiveAggregates | None = None

    def counts(self) -> tuple[GridSpec, np.ndarray]:
        agg = self.aggregates
        assert agg is not None
        return agg.spec, agg.coverage().counts

    def sensing(self) -> Any:
        """A `robot.features.autopilot.Sensing` over this feed."""
        from robot.features.autopilot import Sensing

        occupancy = getattr(self.estimator, "occupancy", None)
        sup = self.supervision
        return Sensing(pose=lambda: self.pose, scan=lambda: self.scan, occupancy=occupancy,
                       counts=self.counts,
                       return_home=None if sup is None else sup.should_return_home,
                       home=None if sup is None else (lambda: sup.home))


class OdometryOnlyEstimator:
    """The default PoseEstimator: map = odom (map → odom is the identity)."""

    name = "odom"

    def __init__(self) -> None:
        self._odom = Pose2D(0.0, 0.0, 0.0)

    def update_odom(self, stamp_ns: int, odom_pose: Pose2D) -> None:
        self._odom = odom_pose

    def update_scan(self, scan: LaserScanData) -> Pose2D | None:
        return None

    def map_to_odom(self) -> Pose2D:
        return Pose2D(0.0, 0.0, 0.0)

    def status(self) -> str:
        return "ok"


def is_autonomous(source: Any) -> bool:
    """Whether a teleop source drives by itself (the autopilot: name "autopilot" or `autonomous`)."""
    return source is not None and (bool(getattr(source, "autonomous", False))
                                   or getattr(source, "name", "") == "autopilot")


def compose(a: Pose2D, b: Pose2D) -> Pose2D:
    """a ∘ b (b expressed in a's frame)."""
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, wrap_angle(a.yaw + b.yaw))


class SurveySession:
    """A survey: control loop step, recording, live aggregates, events.

    Args:
        devices: the device bundle (simulated or real).
        clock: the clock every stamp comes from (SimClock in simulation).
        config: the whole configuration.
        on_event: called with every SessionEvent (from whichever thread raised it).
        pose_estimator: a PoseEstimator (None: odometry only).
        initial_pose: the robot's pose in `map` at start (odom starts there: map→odom = identity).
        survey_area: polygon of the surveyed room in `map` (coverage grid); None: 20 m square.
        free_floor: (x, y) → bool, False under furniture (cells that cannot be covered).
    """

    def __init__(
        self,
        devices: Devices,
        clock: Clock,
        config: Config,
        on_event: Callable[[SessionEvent], None] | None = None,
        pose_estimator: PoseEstimator | None = None,
        initial_pose: Pose2D | None = None,
        survey_area: Any = None,
        free_floor: Callable[[float, float], bool] | None = None,
    ) -> None:
        self.devices = devices
        self.clock = clock
        self.config = config
        self.on_event = on_event
        self.estimator: PoseEstimator = pose_estimator or OdometryOnlyEstimator()
        self.initial_pose = initial_pose or Pose2D(0.0, 0.0, 0.0)
        area = _DEFAULT_AREA if survey_area is None else survey_area
        self.survey_area = tuple((float(x), float(y)) for x, y in np.asarray(area, dtype=float))
        self.free_floor = free_floor
        self._caps = caps_from_config(config.teleop)
        self.supervisor = SafetySupervisor(config.safety, self._caps)
        self.governor = SpeedGovernor(config.survey.cell_size_m, config.survey.smear_cells)
        self.supervision = AutonomySupervisor(config.safety, self.survey_area,
                                              has_lidar=devices.lidar is not None)
        """The stop rules of the autopilot (presence, UI, LiDAR, battery, stuck, bounds)."""
        self._presence_pad: TeleopSource | None = None
        self._autopilot_bounds: tuple[tuple[float, float], ...] | None = None
        self.odometry = WheelImuOdometry(config.robot)
        self.odometry.reset(self.initial_pose)
        self._gear = clamp_gear(config.teleop.start_gear, config.teleop.gears)
        self._lock = threading.RLock()  # session state
        self._rec_lock = threading.Lock()  # recorder swap vs writes
        self._tick_lock = threading.Lock()  # the base: ticks vs close
        self._recorder: BagRecorder | None = None
        self._rec_started_ns: int | None = None
        self._teleop: TeleopSource | None = None
        self._teleop_name = "none"
        self._last_state: TeleopState | None = None
        self._last_cmd = ZERO_TWIST
        self._last_reason = "idle"
        self._wifi_checked_ns = 0
        self._wifi_failure = ""
        self._started = False
        self._closed = False
        self._start_ns = clock.now_ns()
        self.last_tick_monotonic: float | None = None
        self._battery_v: float | None = None
        self._battery_rec_ns: int | None = None
        self._speed = 0.0
        self._last_distance = 0.0
        self._pose_t: deque[int] = deque()
        self._pose_p: deque[Pose2D] = deque()
        self._map_pose = self.initial_pose
        self._map_to_odom = self.estimator.map_to_odom()
        self._true_pose: Pose2D | None = None
        self._latest_scan: LaserScanData | None = None
        self._drift: float | None = None
        self._max_drift: float | None = None
        self._drift_ns: int | None = None
        self._grid: GridCollector | None = None
        self._recent_events: deque[SessionEvent] = deque(maxlen=200)
        self._floor, self._building = floor_setting(config.survey.floor, config.survey.building,
                                                    floor_name="config [survey] floor",
                                                    building_name="config [survey] building")
        self.feed = SensingFeed(self.estimator, self.initial_pose, self.supervision)
        self._floor_aggregates = FloorAggregates(self._new_aggregates)
        self.aggregates = self._floor_aggregates.select(self._floor_key())
        self.bag_listeners: list[Callable[[Path], None]] = []
        """Called with each bag's path once it is closed (a site registers its sessions), on a
        worker thread: a site copies the whole bag, which must not stall the UI or the shutdown's
        stop frame. One bag at a time, in order; `close` waits for them."""
        self._listeners_done: threading.Thread | None = None

    @property
    def aggregates(self) -> LiveAggregates:
        """The current floor's live aggregates (robot.core.aggregates.LiveAggregates)."""
        return self._aggregates

    @aggregates.setter
    def aggregates(self, agg: LiveAggregates) -> None:
        self._aggregates = agg
        self.feed.aggregates = agg

    def sensing(self) -> Any:
        """What the autopilot may know (`robot.features.autopilot.Sensing`): pose, lidar, map, scan counts."""
        return self.feed.sensing()

    # ------------------------------------------------------------ helpers
    def _new_aggregates(self) -> LiveAggregates:
        xs = [p[0] for p in self.survey_area]
        ys = [p[1] for p in self.survey_area]
        spec = GridSpec.from_bounds(min(xs), min(ys), max(xs), max(ys), self.config.survey.cell_size_m)
        mask = polygon_mask(spec, self.survey_area)
        if self.free_floor is not None:
            cx, cy = spec.centres()
            free = np.array([[bool(self.free_floor(float(x), float(y))) for x in cx] for y in cy])
            mask &= free
        return LiveAggregates(spec, mask, target=self.config.survey.samples_per_cell)

    def _emit(self, level: str, kind: str, text: str) -> None:
        event = SessionEvent(self.clock.now_ns(), level, kind, text)
        self._recent_events.append(event)
        if self.on_event is not None:
            with contextlib.suppress(Exception):  # a broken UI callback must not stop the robot
                self.on_event(event)

    def note(self, kind: str, text: str, level: str = "info") -> None:
        """An event from a part wired to the session (e.g. the site registering a closed bag)."""
        self._emit(level, kind, text)

    def recent_events(self) -> list[SessionEvent]:
        """The last 200 events, oldest first."""
        return list(self._recent_events)

    def _record(self, topic: str, t_ns: int, msg_factory: Callable[[], Any],
                serialized: bool = False) -> None:
        """Queue the message `msg_factory()` builds, while recording (`serialized`: it returns CDR
        bytes, robot/core/cdr.py's templates)."""
        rec = self._recorder
        if rec is None:
            return
        with self._rec_lock:
            rec = self._recorder
            if rec is not None:
                if serialized:
                    rec.write_raw(topic, t_ns, msg_factory())
                else:
                    rec.write(topic, t_ns, msg_factory())

    def _record_event(self, kind: str, label: str = "", data: str = "", pose: Pose2D | None = None) -> None:
        t = self.clock.now_ns()
        p = self._map_pose if pose is None else pose
        self._record("/survey/event", t, lambda: rosmsg.survey_event(t, kind, label, p.x, p.y, data))

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Subscribe to every device and start their streams (idempotent)."""
        if self._started:
            return
        self._started = True
        d = self.devices
        d.telemetry.subscribe(self._on_board)
        d.wifi.subscribe(self._on_scan)
        if d.lidar is not None:
            d.lidar.subscribe(self._on_lidar)
        if d.ground_truth is not None:
            d.ground_truth.subscribe(self._on_ground_truth)
        d.wifi.start()
        if d.lidar is not None:
            d.lidar.start()

    def set_teleop(self, source: TeleopSource | None) -> None:
        """Drive with this source from the next tick (None: nobody drives → zero)."""
        with self._lock:
            self._teleop = source
            name = "none" if source is None else getattr(source, "active_name", None) or source.name
            changed = name != self._teleop_name
            self._teleop_name = name
        if changed:
            self._emit("info", "teleop", f"driving with: {name}")
        if is_autonomous(source):  # started by the operator: home is here, presence now
            self.supervision.start(self.clock.now_ns(), self._map_pose)

    def set_presence_pad(self, pad: TeleopSource | None) -> None:
        """The gamepad whose deadman is the operator's presence while the autopilot drives."""
        self._presence_pad = pad

    @property
    def autopilot_bounds(self) -> tuple[tuple[float, float], ...] | None:
        """The area the operator set while the session runs (`set_autopilot_bounds`), or None."""
        return self._autopilot_bounds

    def set_autopilot_bounds(self, polygon: Any) -> None:
        """The operator's area for the autopilot (a polygon in `map`; None: back to the default):
        the next autopilot started plans in it, and the bounds stop rule holds the robot to it.
        While recording, a /survey/event kind "bounds" (label "operator" or "default", data the
        polygon's [[x, y], …]) says so."""
        poly = None if polygon is None else tuple((float(x), float(y)) for x, y in polygon)
        self._autopilot_bounds = poly
        area = self.survey_area if poly is None else poly
        self.supervision.set_bounds(area)
        label = "default" if poly is None else "operator"
        self._record_event("bounds", label, json.dumps([list(p) for p in area]))

    # ------------------------------------------------------------ control loop
    def control_tick(self) -> Twist:
        """Poll teleop → supervisor → base.send_velocity; records /cmd_vel. Returns what was sent."""
        now = self.clock.now_ns()
        self.last_tick_monotonic = time.monotonic()
        source = self._teleop
        state: TeleopState | None = None
        events: list[TeleopEvent] = []
        if source is not None:
            try:
                state, events = source.poll(now)
            except Exception as exc:  # a failing source is a lost source: stop
                state, events = None, []
                self._emit("error", "fault", f"teleop source failed: {exc!r}")
        for ev in events:
            self._handle_teleop_event(ev)
        self._update_teleop_name(source)
        fraction = 1.0 if getattr(source, "full_scale", False) else self.config.teleop.gears[self._gear]
        requested = twist_from_teleop(state, fraction, self._caps) if state is not None else ZERO_TWIST
        autonomous = is_autonomous(source)
        requested = self.governor.limit(requested, self._governed(autonomous))
        if autonomous:
            self._supervise(now)
        with self._tick_lock:
            if self._closed:
                return ZERO_TWIST
            hold = autonomous and self.supervision.held
            decision = self.supervisor.decide(state, requested, now, hold=hold)
            if decision.twist != ZERO_TWIST and self.motion_hold() is not None:
                decision = SafetyDecision(ZERO_TWIST, "hold")
            self.devices.base.send_velocity(decision.twist)
            self._record("/cmd_vel", now, lambda: cdr.twist(decision.twist), serialized=True)
        if state is not None and (state.raw_axes or state.raw_buttons):
            self._record("/joy", now, lambda: rosmsg.joy(now, state.raw_axes, state.raw_buttons))
        if decision.reason != self._last_reason:
            if decision.reason == "stale" and self._last_reason == "ok":
                self._emit("warning", "safety", "input silent past its timeout: stopped")
            elif decision.reason == "disconnected" and self._last_reason != "disconnected":
                self._emit("warning", "safety", "teleop source disconnected: stopped")
            self._last_reason = decision.reason
        self._last_state = state
        self._last_cmd = decision.twist
        self._check_recorder()
        self._check_wifi_link(now)
        return decision.twist

    def _governed(self, autonomous: bool) -> bool:
        """Whether the speed governor caps the source driving now ([survey] governor_*)."""
        survey = self.config.survey
        if autonomous:
            return survey.governor_autopilot
        mode = survey.governor_teleop
        return mode == "always" or (mode == "recording" and self.recording)

    def _supervise(self, now: int) -> None:
        """The autopilot's stop rules (robot/features/supervision.py); a broken one holds it until resumed."""
        sup = self.supervision
        pad = self._presence_pad
        if pad is not None:
            try:
                pad_state, pad_events = pad.poll(now)
                sup.pad_presence(pad_state.connected and pad_state.deadman, now)
            except Exception:  # a broken pad is no presence; the key still is
                pad_events = []
                sup.pad_presence(False, now)
            for ev in pad_events:  # its e-stop button works while the autopilot drives
                self._handle_teleop_event(ev)
        if sup.held:
            return
        why = sup.check(now, self._map_pose, self._last_cmd)
        if why is not None:
            self.hold_autonomy(why)

    def hold_autonomy(self, reason: str) -> None:
        """Stop the autopilot now and latch the hold until `resume_autonomy` (the operator)."""
        if not self.supervision.hold(reason):
            return
        self.stop_base()
        self._record_event("autonomy_stop", reason)
        self._emit("warning", "safety", f"autopilot stopped: {reason}; press y to resume")

    def resume_autonomy(self) -> bool:
        """The operator resumes the autopilot after a hold (an explicit act, not a presence ping)."""
        if not self.supervision.resume(self.clock.now_ns()):
            return False
        self._record_event("autonomy_resume")
        self._emit("info", "safety", "autopilot resumed by the operator")
        return True

    def note_exit(self, why: str) -> None:
        """The process is ending on a signal (`install_exit_stops`): stop, then record and log why."""
        self.stop_base()
        self._record_event("exit", why)
        self._emit("warning", "safety", f"stopped: {why}")

    def _record_speed_cap(self) -> None:
        gov = self.governor.state(self._governed(is_autonomous(self._teleop)))
        t = self.clock.now_ns()
        survey = self.config.survey
        data = json.dumps({"cap_mps": round(gov.cap_mps, 4), "dwell_s": round(gov.dwell_s, 4),
                           "measured": gov.measured, "smear_cells": survey.smear_cells,
                           "cell_m": survey.cell_size_m, "autopilot": survey.governor_autopilot,
                           "teleop": survey.governor_teleop}, separators=(",", ":"))
        p = self._map_pose
        self._record("/survey/speed_cap", t,
                     lambda: rosmsg.survey_event(t, "speed_cap", gov.text, p.x, p.y, data))

    def _check_wifi_link(self, now: int) -> None:
        """A failing scanner (iw not allowed, its output not understood, ...) says why in the log,
        once per reason: the status panel only shows "wifi FAILED", and no scan reaches the bag."""
        if now - self._wifi_checked_ns < _LINK_CHECK_NS:
            return
        self._wifi_checked_ns = now
        try:
            link = self.devices.wifi.link()
        except Exception:  # links() reports a broken link(); nothing to add here
            return
        failure = link.detail if link.state == LinkState.FAILED else ""
        if failure != self._wifi_failure:
            if failure:
                self._emit("error", "scan", f"WiFi scanner failed: {failure}")
            elif link.state == LinkState.OK:
                self._emit("info", "scan", "WiFi scanner working again")
            else:
                return  # connecting / stale: wait for a verdict
            self._wifi_failure = failure

    def _check_recorder(self) -> None:
        """A failed bag writer (disk full, I/O error) ends the recording with one clear event.

        Driving is unaffected: the control loop keeps supervising the base. What reached the disk
        stays there (sqlite3 WAL commits / flushed MCAP chunks); `recover` makes it a bag again.
        """
        rec = self._recorder
        if rec is None or rec.error is None:
            return
        with self._rec_lock:
            if self._recorder is not rec:
                return
            self._recorder = None
        self._rec_started_ns = None
        with contextlib.suppress(Exception):
            rec.close()  # the writer thread has ended; this only marks the recorder closed
        err = rec.error
        full = (isinstance(err, OSError) and err.errno == errno.ENOSPC) or "full" in str(err).lower()
        why = "disk full" if full else f"write error ({err})"
        self._emit(
            "error", "recording",
            f"recording stopped: {why}; what was committed is kept in {rec.path} "
            f"(free space, then run: wifi-survey recover {rec.path})",
        )

    def _update_teleop_name(self, source: TeleopSource | None) -> None:
        drain = getattr(source, "drain_notices", None)
        if drain is not None:
            for notice in drain():
                level = "warning" if "lost" in notice.text else "info"
                self._emit(level, "teleop", notice.text)
        name = "none" if source is None else getattr(source, "active_name", None) or source.name
        self._teleop_name = name

    def _handle_teleop_event(self, ev: TeleopEvent) -> None:
        if ev is TeleopEvent.ESTOP:
            self.estop("operator")
        elif ev is TeleopEvent.RELEASE_ESTOP:
            self.release_estop()
        elif ev in (TeleopEvent.GEAR_UP, TeleopEvent.GEAR_DOWN):
            step = 1 if ev is TeleopEvent.GEAR_UP else -1
            gear = clamp_gear(self._gear + step, self.config.teleop.gears)
            if gear != self._gear:
                self._gear = gear
                self._emit("info", "teleop", f"gear {gear + 1}/{len(self.config.teleop.gears)}")
        elif ev is TeleopEvent.TOGGLE_RECORD:
            try:
                if self.recording:
                    self.stop_recording()
                else:
                    self.start_recording()
            except Exception as exc:
                self._emit("error", "recording", f"cannot toggle recording: {exc}")
        elif ev is TeleopEvent.MARK:
            self.mark("")

    @property
    def gear(self) -> int:
        return self._gear

    def set_gear(self, gear: int) -> None:
        """Select a gear (index into config.teleop.gears, clamped)."""
        self._gear = clamp_gear(gear, self.config.teleop.gears)

    # ------------------------------------------------------------ e-stop
    def estop(self, reason: str = "operator") -> None:
        """Latch the e-stop and stop the base now (not only at the next tick)."""
        fresh = self.supervisor.estop(reason)
        with self._tick_lock:
            if not self._closed:
                self.devices.base.stop()
                now = self.clock.now_ns()
                self._record("/cmd_vel", now, lambda: rosmsg.twist(ZERO_TWIST))
        self._last_cmd = ZERO_TWIST
        if fresh:
            self._record_event("estop", reason)
            self._emit("warning", "estop", f"E-STOP latched ({reason}); release to drive again")

    def release_estop(self) -> None:
        """Release the latch (the operator must input again: a stale input still means zero)."""
        if self.supervisor.release_estop():
            self._record_event("estop_release")
            self._emit("info", "estop", "e-stop released")

    # ------------------------------------------------------------ recording
    @property
    def recording(self) -> bool:
        return self._recorder is not None

    def start_recording(self, path: str | Path | None = None) -> Path:
        """Start a new bag (a timestamped directory under survey.bag_dir when `path` is None).

        Raises:
            InputError: already recording, or the path exists.
        """
        if self._recorder is not None:
            raise InputError(f"already recording to {self._recorder.path}")
        if self._closed:
            raise InputError("the session is closed")
        hold = self.motion_hold()
        if hold is not None:  # a bag labelled in an unconfirmed frame would be wrong throughout
            raise InputError(f"not recording: {hold}")
        now = self.clock.now_ns()
        if path is None:
            base = Path(self.config.survey.bag_dir).expanduser()
            base.mkdir(parents=True, exist_ok=True)
            stamp = datetime.fromtimestamp(now / NS_PER_S, tz=timezone.utc).strftime("%Y%m%d-%H%M%S")
            path = base / f"survey-{stamp}"
            n = 1
            while path.exists():
                path = base / f"survey-{stamp}-{n}"
                n += 1
        path = Path(path).expanduser()
        if path.exists():
            raise InputError(f"{path} exists already; not overwriting")
        path.parent.mkdir(parents=True, exist_ok=True)
        rec = BagRecorder(path, storage=self.config.survey.storage).open()
        with self._lock:
            self.aggregates = self._floor_aggregates.reset(self._floor_key())
            self._rec_started_ns = now
        with self._rec_lock:
            self._recorder = rec
        self._record("/tf_static", now, lambda: rosmsg.static_tf(now))
        self._record_event("start", path.name, json.dumps(self._source_info(), separators=(",", ":")))
        self._record_speed_cap()
        if self._floor is not None:
            self._record_floor_event()
        self._emit("info", "recording", f"recording to {path}")
        return path

    # ------------------------------------------------------------ floors
    @property
    def floor(self) -> int | None:
        """The floor the operator set (None: never set)."""
        return self._floor

    @property
    def building(self) -> str | None:
        return self._building

    def _floor_key(self) -> FloorKey:
        return (self._floor, self._building)

    def _record_floor_event(self) -> None:
        assert self._floor is not None
        self._record_event(FLOOR_KIND, str(self._floor), floor_event_data(self._floor, self._building))

    def set_floor(self, floor: Any, building: Any = None) -> bool:
        """The robot is on `floor` (of `building`; None/"" = no building) from now on.

        While recording, a /survey/event kind "floor" records the change (export labels each
        scan with the latest floor event at or before it); the live map switches to that floor's
        aggregates. Returns False (and records nothing) when floor and building are unchanged.

        Raises:
            InputError: not a floor number, or a bad building label (`pipeline.floors`).
        """
        floor, building = floor_setting(floor, building)
        if (floor, building) == self._floor_key():
            return False
        with self._lock:
            self._floor, self._building = floor, building
            self.aggregates = self._floor_aggregates.select(self._floor_key())
        if self.recording:
            self._record_floor_event()
        where = f"{floor}" + (f", building {building}" if building else "")
        self._emit("info", "floor", f"set to {where}" + (" (recorded)" if self.recording else ""))
        return True

    def _source_info(self) -> dict[str, Any]:
        return {
            "robot": self.config.robot.backend,
            "wifi": self.config.wifi.backend,
            "pose_source": self.estimator.name,
            "storage": self.config.survey.storage,
            "seed": self.config.sim.seed if self.config.uses_simulator else None,
            "cell_size_m": self.config.survey.cell_size_m,
            "initial_pose": [self.initial_pose.x, self.initial_pose.y, self.initial_pose.yaw],
            **({"site": site} if (site := self._site_info()) is not None else {}),
        }

    def _site_info(self) -> dict[str, Any] | None:
        info = getattr(self.estimator, "site_info", None)
        return info() if info is not None else None

    def motion_hold(self) -> str | None:
        """Why the robot must stay put now (the estimator waits for the operator), or None."""
        hold = getattr(self.estimator, "motion_hold", None)
        return hold() if hold is not None else None

    def stop_recording(self) -> Path | None:
        """Close the bag cleanly (every queued message written). Returns its path, or None."""
        if self._recorder is None:
            return None
        self._record_event("stop")
        with self._rec_lock:
            rec, self._recorder = self._recorder, None
        if rec is None:
            return None
        counts = rec.close()
        self._rec_started_ns = None
        self._emit(
            "info", "recording",
            f"saved {rec.path} ({counts.total_written} messages, {rec.size_bytes() / 1e6:.1f} MB)",
        )
        if self.bag_listeners:
            self._run_bag_listeners(rec.path, list(self.bag_listeners))
        return rec.path

    def _run_bag_listeners(self, path: Path, listeners: list[Callable[[Path], None]]) -> None:
        previous = self._listeners_done

        def run() -> None:
            if previous is not None:
                previous.join()  # the bags in the order they were closed
            for listener in listeners:
                try:
                    listener(path)
                except Exception as exc:  # the bag is saved whatever a listener does
                    self._emit("error", "recording", f"after saving {path.name}: {exc}")

        self._listeners_done = threading.Thread(target=run, name=f"after {path.name}", daemon=False)
        self._listeners_done.start()

    @property
    def recorder(self) -> BagRecorder | None:
        return self._recorder

    def mark(self, label: str = "") -> None:
        """Record an operator mark (/survey/event kind "mark") at the current pose."""
        pose = self._map_pose
        self._record_event("mark", label, pose=pose)
        self._emit("info", "mark", f"mark {label!r} at ({pose.x:.2f}, {pose.y:.2f})")

    # ------------------------------------------------------------ grid mode
    def start_grid(self, spacing: float | None = None, scans_per_point: int | None = None) -> GridProgress:
        """Enter ground-truth grid mode over the survey area (spacing default: the cell size)."""
        spacing = float(spacing or self.config.survey.cell_size_m)
        plan = GridPlan(spacing, self.survey_area, self.free_floor)
        self._grid = GridCollector(plan, int(scans_per_point or self.config.survey.grid_scans))
        progress = self._grid.progress()
        self._emit("info", "grid", f"grid mode: {progress.points_total} points, {spacing:g} m apart")
        return progress

    def collect_grid_point(self) -> tuple[float, float]:
        """Collect the next N scans at the grid point nearest the current pose (stand still)."""
        if self._grid is None:
            self.start_grid()
        assert self._grid is not None
        pose = self._map_pose
        point = self._grid.begin(pose.x, pose.y)
        self._emit("info", "grid", f"collecting {self._grid.scans_per_point} scans at {point}")
        return point

    def grid_point(self, x: float, y: float, scans: list[WifiScan]) -> None:
        """Record a complete grid point given explicitly (location + its scans)."""
        if self._grid is None:
            self.start_grid()
        assert self._grid is not None
        self._grid.add_point(x, y, scans)
        self._finish_grid_point((float(x), float(y)), scans)

    def _finish_grid_point(self, point: tuple[float, float], scans: list[WifiScan]) -> None:
        assert self._grid is not None
        data = event_data(point, scans, self._grid.plan.spacing)
        self._record_event("grid_point", f"{point[0]:.3f},{point[1]:.3f}", data,
                           pose=Pose2D(point[0], point[1], 0.0))
        p = self._grid.progress()
        self._emit("info", "grid", f"grid point {point} done ({p.points_done}/{p.points_total})")

    def grid_progress(self) -> GridProgress | None:
        return None if self._grid is None else self._grid.progress()

    def write_grid_json(self, path: str | Path) -> Path:
        """Write the collected grid points in the paper's JSON shape (robot/features/gridmode.py)."""
        if self._grid is None:
            raise InputError("grid mode was not started")
        return self._grid.write_json(path)

    # ------------------------------------------------------------ device callbacks
    def _on_board(self, report: Any) -> None:
        if isinstance(report, EncoderReport):
            with self._lock:
                sample = self.odometry.update_encoders(report)
                if sample is None:
                    return
                self._on_odom(sample)
        elif isinstance(report, ImuReport):
            with self._lock:
                self.odometry.update_imu(report)
            self._record("/imu/data_raw", report.stamp_ns, lambda: _IMU_CDR(report), serialized=True)
        elif isinstance(report, SpeedReport):
            self._battery_v = report.battery_v
            t = report.stamp_ns
            self.supervision.battery(t, report.battery_v)
            if self._battery_rec_ns is None or t - self._battery_rec_ns >= _BATTERY_PERIOD_NS:
                self._battery_rec_ns = t
                self._record("/battery", t, lambda: rosmsg.battery(report))

    def _on_odom(self, sample: OdomSample) -> None:
        self.aggregates.add_distance(sample.distance_m - self._last_distance, sample.stamp_ns)
        self._last_distance = sample.distance_m
        self.supervision.odometry(sample.distance_m)
        self._speed = math.hypot(sample.twist.vx, sample.twist.vy)
        self.estimator.update_odom(sample.stamp_ns, sample.pose)
        map_pose = compose(self._map_to_odom, sample.pose)
        self._map_pose = self.feed.pose = map_pose
        self._pose_t.append(sample.stamp_ns)
        self._pose_p.append(map_pose)
        horizon = sample.stamp_ns - int(_POSE_HISTORY_S * NS_PER_S)
        while self._pose_t and self._pose_t[0] < horizon:
            self._pose_t.popleft()
            self._pose_p.popleft()
        t = sample.stamp_ns
        self._record("/odom", t, lambda: _ODOM_CDR(t, sample.pose, sample.twist), serialized=True)
        self._record("/tf", t, lambda: _ODOM_TF_CDR(t, sample.pose), serialized=True)
        self._record("/survey/pose", t, lambda: _POSE_CDR(t, map_pose), serialized=True)

    def pose_at(self, t_ns: int) -> Pose2D | None:
        """The /survey/pose nearest in time to `t_ns` (None before the first odometry)."""
        with self._lock:
            if not self._pose_t:
                return None
            i = bisect.bisect_left(self._pose_t, t_ns)
            if i == 0:
                return self._pose_p[0]
            if i >= len(self._pose_t):
                return self._pose_p[-1]
            before, after = self._pose_t[i - 1], self._pose_t[i]
            return self._pose_p[i] if after - t_ns < t_ns - before else self._pose_p[i - 1]

    def current_pose(self) -> Pose2D:
        """The best live pose in `map` (what the operator and the autopilot steer by)."""
        return self._map_pose

    def _on_scan(self, scan: WifiScan) -> None:
        self._record("/wifi/scan", scan.end_ns, lambda: rosmsg.wifi_scan(scan))
        if self.governor.observe_scan(scan):
            self._record_speed_cap()
        if self.motion_hold() is None:  # no coverage counted at a pose not confirmed yet
            self.aggregates.add_scan(scan, self.pose_at)
        if not scan.bss:
            self._emit("warning", "scan", "WiFi scan heard no access point")
        if self._grid is not None:
            done = self._grid.add_scan(scan)
            if done is not None:
                self._finish_grid_point(*done)

    def latest_scan(self) -> LaserScanData | None:
        """The newest lidar scan (None before the first)."""
        return self._latest_scan

    def _on_lidar(self, scan: LaserScanData) -> None:
        self._latest_scan = self.feed.scan = scan
        self.supervision.lidar_scan(scan.stamp_ns)
        self._record("/scan", scan.stamp_ns, lambda: _SCAN_CDR(scan), serialized=True)
        try:
            correction = self.estimator.update_scan(scan)
        except Exception as exc:
            correction = None
            self._emit("error", "fault", f"pose estimator failed: {exc!r}")
        with self._lock:
            if correction is not None:
                self._map_to_odom = correction
            m2o = self._map_to_odom
        matched = getattr(self.estimator, "last_pose", lambda: None)() if correction is not None else None
        if matched is not None:  # the scan matcher's pose: the stuck rule's LiDAR test
            self.supervision.lidar_pose(scan.stamp_ns, matched.x, matched.y)
        t = scan.stamp_ns
        self._record("/tf", t, lambda: _MAP_TF_CDR(t, m2o), serialized=True)

    def _on_ground_truth(self, gt: GroundTruth) -> None:
        self._record("/sim/ground_truth", gt.stamp_ns, lambda: cdr.ground_truth(gt), serialized=True)
        self._true_pose = gt.pose
        if self._drift_ns is not None and gt.stamp_ns - self._drift_ns < _DRIFT_PERIOD_NS:
            return
        self._drift_ns = gt.stamp_ns
        est = self.pose_at(gt.stamp_ns)
        if est is not None:
            d = math.hypot(est.x - gt.pose.x, est.y - gt.pose.y)
            self._drift = d
            self._max_drift = d if self._max_drift is None else max(self._max_drift, d)

    # ------------------------------------------------------------ snapshot
    def links(self) -> dict[str, LinkStatus]:
        """Link status of every device (name → LinkStatus)."""
        out: dict[str, LinkStatus] = {}
        d = self.devices
        for name, dev in (("base", d.base), ("board", d.telemetry), ("wifi", d.wifi), ("lidar", d.lidar),
                          ("teleop", self._teleop)):
            if dev is None:
                continue
            try:
                out[name] = dev.link()
            except Exception as exc:
                out[name] = LinkStatus(LinkState.FAILED, None, f"link() failed: {exc!r}")
        if self._recorder is not None:
            out["recorder"] = LinkStatus(LinkState.OK, None, str(self._recorder.path))
        return out

    def stats(self) -> SessionStats:
        """A frozen snapshot for the UI (thread-safe, cheap)."""
        now = self.clock.now_ns()
        rec = self._recorder
        agg = self.aggregates
        cov = agg.coverage()
        counts = rec.counts() if rec is not None else None
        started = self._rec_started_ns if self._rec_started_ns is not None else self._start_ns
        state = self._last_state
        by_floor = self._floor_aggregates.scans_by_floor()
        return SessionStats(
            recording=rec is not None,
            bag_path=rec.path if rec is not None else None,
            bag_bytes=rec.size_bytes() if rec is not None else 0,
            elapsed_s=max(0.0, (now - started) / NS_PER_S),
            scans_total=agg.scans_total,
            scan_rate_hz=agg.scan_rate_hz(),
            rp_per_s=agg.rp_per_s(),
            rp_per_m2=agg.scans_total / cov.area_covered_m2 if cov.area_covered_m2 else 0.0,
            aps_seen=agg.aps_seen,
            area_covered_m2=cov.area_covered_m2,
            distance_m=agg.distance_m,
            speed_mps=self._speed,
            pose=self._map_pose,
            pose_source=self.estimator.name,
            battery_v=self._battery_v,
            links=self.links(),
            teleop_source=self._teleop_name,
            gear=self._gear,
            deadman=bool(state.deadman) if state is not None else False,
            estop_latched=self.supervisor.estop_latched,
            estop_reason=self.supervisor.estop_reason,
            last_cmd=self._last_cmd,
            coverage_fraction=cov.fraction,
            safety_reason=self._last_reason,
            recorder_backlog=(counts.total_enqueued - counts.total_written) if counts else 0,
            messages_written=counts.total_written if counts else 0,
            grid=self.grid_progress(),
            true_pose=self._true_pose,
            drift_m=self._drift,
            max_drift_m=self._max_drift,
            estimator_status=self.estimator.status(),
            floor=self._floor,
            building=self._building,
            floors_surveyed=len(set(by_floor) | {self._floor_key()}),
            scans_all_floors=sum(by_floor.values()),
            governor=self.governor.state(self._governed(is_autonomous(self._teleop))),
            autonomy_hold=self.supervision.hold_reason,
            presence_left_s=self.supervision.presence_left_s(now) if is_autonomous(self._teleop) else None,
            autonomous=is_autonomous(self._teleop),
            coverage=agg.quality(),
            time_to_target_s=agg.time_to_target_s(),
        )

    # ------------------------------------------------------------ shutdown
    def stop_base(self) -> None:
        """Send a stop now (the watchdog's path; does not latch anything)."""
        with self._tick_lock:
            if not self._closed:
                self.devices.base.stop()
        self._last_cmd = ZERO_TWIST

    def close(self) -> None:
        """Stop the robot, close the bag, and make a stop the last frame sent (idempotent)."""
        with self._tick_lock:
            if self._closed:
                return
            with contextlib.suppress(Exception):
                self.devices.base.send_velocity(ZERO_TWIST)
            now = self.clock.now_ns()
            self._record("/cmd_vel", now, lambda: rosmsg.twist(ZERO_TWIST))
            self._closed = True
        try:
            self.stop_recording()
        finally:
            with self._tick_lock:
                self.devices.base.stop()  # the last frame, after everything else
            self._last_cmd = ZERO_TWIST
            if self._listeners_done is not None:
                self._listeners_done.join()  # the robot is stopped; the site gets every bag

    @property
    def closed(self) -> bool:
        return self._closed


__all__ = ["OdometryOnlyEstimator", "SensingFeed", "SessionEvent", "SessionStats", "SurveySession", "compose",
           "is_autonomous"]
