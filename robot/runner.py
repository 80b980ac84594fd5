"""Who calls `control_tick`: a deterministic fast loop (headless) or a real-time thread (TUI).

`run_fast` advances the simulator in control-period steps on simulated time, as fast as the CPU
allows, so a seed gives the same bag bytes. `RealtimeRunner` is a daemon thread that ticks at
`safety.command_rate_hz` (and at once when woken by a key press), with the simulator (if any)
advanced to wall time in a thread of its own. It is not the UI thread: a frozen UI only stops
feeding input, which goes stale and becomes zero. A watchdog thread stops the base directly if
the ticking thread itself stalls past `safety.input_timeout_s`.
"""

from __future__ import annotations

import contextlib
import gc
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from robot.config import Config
from robot.core.clock import SIM_EPOCH_NS, SimClock
from robot.core.recorder import bag_size
from robot.core.safety import install_exit_stops
from robot.core.session import SurveySession
from robot.factory import build_session, load_sim_world, reachable_cell_mask

NS_PER_S = 1_000_000_000
MIN_WAKE_GAP_S = 0.01  # a woken tick comes at least this long after the previous tick (≤ 100 Hz)


def control_period_ns(session: SurveySession) -> int:
    """The control period of the session's safety config (ns)."""
    return round(NS_PER_S / session.config.safety.command_rate_hz)


def run_fast(
    sim: Any,
    session: SurveySession,
    duration_s: float,
    on_step: Callable[[int], None] | None = None,
) -> int:
    """Advance `sim` by `duration_s` of simulated time in control periods, ticking each period.

    Args:
        sim: a SimRobot (anything with `advance_to(t_ns)`) whose clock is the session's clock.
        session: the started session.
        duration_s: simulated seconds to run.
        on_step: called with the simulated time after every tick (progress display).

    Returns:
        The number of control ticks run.
    """
    period = control_period_ns(session)
    t = session.clock.now_ns()
    end = t + int(duration_s * NS_PER_S)
    ticks = 0
    while t < end:
        t = min(end, t + period)
        sim.advance_to(t)
        session.control_tick()
        ticks += 1
        if on_step is not None:
            on_step(t)
    return ticks


def settle_heap() -> int:
    """Collect, then move every object alive now out of the cyclic garbage collector's way.

    A full (generation 2) collection holds the GIL while it walks every tracked object: with the
    TUI, pandas and the simulator loaded that is ~100 000 objects and 90-120 ms on the 2-core
    development box, so each one delayed a control tick by that much (benchmarks/tui_bench.py,
    docs/tui.md). After `gc.freeze()` a full collection walks only what was allocated since
    (10-30 ms). Call it once, when start-up is done (modules imported, the UI built): objects
    frozen here are never collected as cycles, which is what start-up objects are — they live
    as long as the process. Returns the number of objects frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


class RealtimeRunner:
    """Daemon threads that keep the session's control loop going in real time.

    * control loop: `session.control_tick()` every period (`safety.command_rate_hz`), and at once
      when `wake()` is called (a key press that changes the command: the keyboard teleop's
      `on_input`), so a key does not wait up to a whole period; a woken tick restarts the period,
      so commands are never further apart than one period, and comes at least
      `MIN_WAKE_GAP_S` after the previous tick, so no caller can flood the base with frames;
    * simulator (when there is one): advanced to wall time every `sim_step_s` in its own thread,
      as real devices deliver from their own threads, so the simulated sensors' cost (lidar
      scans, scan matching in the pose estimator) never delays a control tick;
    * watchdog: stops the base directly if ticks stop arriving for `safety.input_timeout_s`.

    Args:
        session: the session to tick.
        sim: a SimRobot to advance to wall time (None for a real robot).
        watchdog: also run the stall watchdog (stops the base if ticks stop arriving).
        sim_step_s: how often the simulator is advanced (s).
    """

    def __init__(self, session: SurveySession, sim: Any = None, watchdog: bool = True,
                 sim_step_s: float = 0.01) -> None:
        self.session = session
        self.sim = sim
        self.watchdog = watchdog
        self.sim_step_s = sim_step_s
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._halt = threading.Event()  # the simulator crashed: end the control loop too
        self._thread: threading.Thread | None = None
        self._sim_thread: threading.Thread | None = None
        self._dog: threading.Thread | None = None
        self.error: BaseException | None = None
        self.ticks = 0
        self.woken_ticks = 0  # ticks run at once by wake() instead of at the period
        self.late_ticks = 0  # ticks that started more than one period late
        self.watchdog_stops = 0

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> RealtimeRunner:
        """Start ticking (idempotent)."""
        if self.running:
            return self
        self._stop.clear()
        self._wake.clear()
        self._halt.clear()
        if self.sim is not None:
            self._wall0, self._sim0 = time.monotonic(), self.session.clock.now_ns()
            self._sim_thread = threading.Thread(target=self._run_sim, name="simulator", daemon=True)
            self._sim_thread.start()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()
        if self.watchdog:
            self._dog = threading.Thread(target=self._watch, name="control-watchdog", daemon=True)
            self._dog.start()
        return self

    def wake(self) -> None:
        """Tick now instead of at the next period (thread-safe; e.g. a key press changed the command)."""
        self._wake.set()

    def _run(self) -> None:
        period_s = 1.0 / self.session.config.safety.command_rate_hz
        next_tick = time.monotonic()
        try:
            while not (self._stop.is_set() or self._halt.is_set()):
                now = time.monotonic()
                if now - next_tick > period_s:
                    self.late_ticks += 1
                    next_tick = now
                started = now
                self.session.control_tick()
                self.ticks += 1
                next_tick += period_s
                if self._wake.wait(max(0.0, next_tick - time.monotonic())):
                    # at most one woken tick per MIN_WAKE_GAP_S, whoever calls wake() how often
                    self._stop.wait(max(0.0, started + MIN_WAKE_GAP_S - time.monotonic()))
                    self._wake.clear()  # before the tick: a press during it wakes the next one
                    if not (self._stop.is_set() or self._halt.is_set()):
                        self.woken_ticks += 1
                    next_tick = time.monotonic()
        except BaseException as exc:  # the robot must not keep driving on a crashed loop
            self.error = exc
            with contextlib.suppress(Exception):
                self.session.stop_base()
            self.session._emit("error", "fault", f"control loop crashed: {exc!r}; robot stopped")

    def _run_sim(self) -> None:
        """Advance the simulator to wall time every `sim_step_s` (its sensors fire on the way)."""
        try:
            while not self._stop.wait(self.sim_step_s):
                self.sim.advance_to(self._sim0 + int((time.monotonic() - self._wall0) * NS_PER_S))
        except BaseException as exc:  # a dead simulator: stop driving it
            self.error = exc
            self._halt.set()
            self._wake.set()
            control = self._thread
            if control is not None and control is not threading.current_thread():
                control.join(timeout=5.0)  # its last tick first, then the stop frame
            with contextlib.suppress(Exception):
                self.session.stop_base()
            self.session._emit("error", "fault", f"simulator crashed: {exc!r}; robot stopped")

    def _watch(self) -> None:
        timeout = self.session.config.safety.input_timeout_s
        poll = min(0.1, timeout / 5)
        stopped = False
        while not self._stop.wait(poll):
            last = self.session.last_tick_monotonic
            stale = last is None or time.monotonic() - last > timeout
            if stale and not stopped and last is not None:
                with contextlib.suppress(Exception):
                    self.session.stop_base()
                self.watchdog_stops += 1
                self.session._emit("error", "safety", "control loop stalled: base stopped by the watchdog")
            stopped = stale

    def stop(self) -> None:
        """Stop ticking, join the threads, and leave the base stopped."""
        self._stop.set()
        self._wake.set()
        for t in (self._thread, self._sim_thread, self._dog):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=5.0)
        self._thread = self._sim_thread = self._dog = None
        with contextlib.suppress(Exception):
            self.session.stop_base()


# ---------------------------------------------------------------- the headless survey
@dataclass(frozen=True)
class SurveyResult:
    """What `headless_survey` measured (the `simulate` verb prints it)."""

    bag: Path
    storage: str
    seed: int
    duration_s: float
    scans: int
    distinct_bssids: int
    distance_m: float
    coverage_pct: float  # cells with a WiFi sample / reachable survey cells
    path_coverage_pct: float  # cells the true path crossed / reachable survey cells
    reachable_cells: int
    area_covered_m2: float
    bag_bytes: int
    messages: dict[str, int]
    drift_final_m: float | None
    drift_max_m: float | None
    wall_s: float
    speedup: float  # simulated / wall seconds
    cpu_s: float  # process CPU time (all threads) spent on the survey
    estop: bool = False
    collisions: int = 0  # times the simulated robot touched a wall, furniture, a door or a person
    collisions_by_kind: dict[str, int] = field(default_factory=dict)  # robot/sim/motion.COLLISION_KINDS
    events: tuple[str, ...] = field(default_factory=tuple)
    floor: int | None = None  # the floor label the survey recorded ([survey] floor), None = not set
    building: str | None = None
    start_ns: int = SIM_EPOCH_NS  # the simulated clock's start (the bag's first stamps)
    quality: dict[str, Any] = field(default_factory=dict)  # pipeline.grid.CoverageQuality.as_dict()
    time_to_target_s: float | None = None  # first sample → 95 % of the reachable cells at the target

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["bag"] = str(self.bag)
        d["events"] = list(self.events)
        return d


def headless_survey(
    config: Config,
    duration_s: float,
    out: str | Path,
    world: Any = None,
    on_progress: Callable[[float], None] | None = None,
    start_ns: int = SIM_EPOCH_NS,
    bounds: Sequence[Sequence[float]] | None = None,
    explore_all: bool = False,
) -> SurveyResult:
    """Drive the simulator's autopilot survey for `duration_s` simulated seconds into bag `out`.

    Deterministic for `config.sim.seed` and `start_ns` (the simulated clock's start, ns since the
    Unix epoch): same seed and start, same bag bytes; another start shifts every stamp by as much
    and changes nothing else. The autopilot's area is `bounds` (a polygon or two rectangle corners
    in metres), else the world's survey area (the room an operator would mark), or everything
    reachable with `explore_all`.
    """
    from robot.features.autopilot import ROBOT_RADIUS_M, Autopilot

    out = Path(out).expanduser()
    if out.exists():
        raise InputError(f"{out} exists already; not overwriting")
    world = load_sim_world(config) if world is None else world
    events: list[str] = []
    parts = build_session(config, SimClock(start_ns),
                          lambda e: events.append(f"{e.level}:{e.kind}:{e.text}"), world)
    session, sim, clock = parts.session, parts.sim, parts.clock
    poly = np.asarray(world.survey_area, dtype=float)
    spec = GridSpec.from_bounds(*poly.min(axis=0), *poly.max(axis=0), cell=config.survey.cell_size_m)
    reachable = reachable_cell_mask(world, spec, ROBOT_RADIUS_M)
    visited = np.zeros(spec.shape, dtype=bool)
    t0_ns = clock.now_ns()

    def step(t_ns: int) -> None:
        p = sim.true_pose()
        ix = math.floor((p.x - spec.x0) / spec.cell)  # spec.index of one point, without arrays
        iy = math.floor((p.y - spec.y0) / spec.cell)
        if 0 <= ix < spec.nx and 0 <= iy < spec.ny:
            visited[iy, ix] = True
        if on_progress is not None and (t_ns - t0_ns) % NS_PER_S < control_period_ns(session):
            on_progress((t_ns - t0_ns) / NS_PER_S)

    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    uninstall = install_exit_stops(session)  # SIGTERM/SIGHUP: the bag is closed, the robot stopped
    try:
        session.start()
        session.set_teleop(Autopilot.for_session(session, bounds, explore_all=explore_all))
        session.start_recording(out)
        run_fast(sim, session, duration_s, on_step=step)
        stats = session.stats()
        recorder = session.recorder
    finally:
        parts.close()
        uninstall()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    messages = _message_counts(out, recorder)
    n_reach = int(reachable.sum())
    cov = session.aggregates.coverage()
    return SurveyResult(
        bag=out,
        storage=config.survey.storage,
        seed=config.sim.seed,
        duration_s=duration_s,
        scans=stats.scans_total,
        distinct_bssids=stats.aps_seen,
        distance_m=stats.distance_m,
        coverage_pct=100.0 * cov.fraction,
        path_coverage_pct=100.0 * int((visited & reachable).sum()) / n_reach if n_reach else 0.0,
        reachable_cells=n_reach,
        area_covered_m2=cov.area_covered_m2,
        bag_bytes=bag_size(out),
        messages=messages,
        drift_final_m=stats.drift_m,
        drift_max_m=stats.max_drift_m,
        wall_s=wall,
        speedup=duration_s / wall if wall > 0 else math.inf,
        cpu_s=cpu,
        estop=stats.estop_latched,
        collisions=int(getattr(sim, "collisions", 0)),
        collisions_by_kind=dict(getattr(sim, "collisions_by_kind", {})),
        events=tuple(events),
        floor=stats.floor,
        building=stats.building,
        start_ns=start_ns,
        quality=session.aggregates.quality().as_dict(),
        time_to_target_s=session.aggregates.time_to_target_s(),
    )


def _message_counts(bag: Path, recorder: Any) -> dict[str, int]:
    """Messages per topic of the closed bag: the recorder's written counts when it wrote the
    whole bag (what rosbags' Reader would list, without parsing metadata.yaml's QoS profiles:
    ≈ 1 s of YAML), else read from the bag."""
    if recorder is not None and recorder.path == bag and recorder.error is None:
        return recorder.counts().written
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {c.topic: c.msgcount for c in reader.connections}
