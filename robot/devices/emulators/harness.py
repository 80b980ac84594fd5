"""Emulated hardware around the simulator: the real driver stack runs unchanged against it.

    cfg, hw = start_emulated_robot(config)           # or start_emulated_hardware(sim, config)
    devices = hw.devices()                           # = build_real_devices(cfg, hw.clock, wifi=…)
    session = SurveySession(devices, hw.clock, cfg, ...)
    RealtimeRunner(session, sim=None).start()        # NOT sim=sim: the harness moves the world
    ...
    hw.close()                                       # after session.close()

What runs: an X3 board emulator on one pty (host frames → `sim.base`, the simulator's board
telemetry → auto-report frames at the firmware's rates), an S2 emulator on another (dense
capsules from the simulator's lidar scans), and a physics thread that advances the simulator to
real time every 5 ms (the world goes on whether or not anyone drives it). The returned Config
names the ptys ([robot] backend "x3", [lidar] backend "rplidar").

Time: `hw.clock` is the simulator's clock. With a WallClock sim it is the wall time; with a
SimClock the physics thread moves it at wall rate. Pass it to the real drivers and the session so
every stamp (board, lidar, the simulator's WiFi scans and ground truth) is on one time line.

WiFi (`wifi=`): "iw" (default) starts D2's iw stand-in (robot/devices/emulators/iw_standin.py: an `iw`
executable answering from the simulator's radio), so the real IwScanner runs `iw dev wlan0 scan`
as a subprocess and parses real iw text; "sim" hands the simulator's own scanner to the stack
instead (no subprocesses; backend "sim" in the bag).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from robot.config import Config, replace_section
from robot.core.clock import Clock
from robot.devices import Devices, Twist
from robot.devices.drivers import x3_protocol as xp
from robot.devices.emulators.s2_emulator import S2Emulator
from robot.devices.emulators.x3_emulator import X3Emulator

log = logging.getLogger(__name__)

PHYSICS_PERIOD_S = 0.005


@dataclass
class EmulatedHardware:
    """Handle of the running emulators (see the module docstring)."""

    sim: Any
    config: Config
    clock: Clock
    board: X3Emulator
    lidar: S2Emulator | None
    physics_steps: int = 0
    error: BaseException | None = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _built: list[Devices] = field(default_factory=list)
    iw_standin: Any = None  # robot.devices.emulators.iw_standin.IwStandin when wifi="iw"

    def devices(self, *, ground_truth: bool = True) -> Devices:
        """The REAL driver stack on the emulated ports (opens them; see build_real_devices).

        Args:
            ground_truth: also hand over the simulator's ground truth (no real robot has it; it
                makes /sim/ground_truth part of the bag so estimates can be scored).
        """
        from robot.devices.drivers.build import build_real_devices

        wifi = self.sim.devices().wifi if self.config.wifi.backend == "sim" else None
        devices = build_real_devices(self.config, self.clock, wifi=wifi)
        if ground_truth:
            devices.ground_truth = self.sim.devices().ground_truth
        self._built.append(devices)
        return devices

    def close(self) -> None:
        """Close the drivers `devices()` built (the board's stop frame goes out first), stop the
        physics thread and unplug both emulators (idempotent)."""
        sim_wifi = self.sim.devices().wifi
        for devices in self._built:
            for device in (devices.base, devices.lidar, devices.wifi):
                if device is not None and device is not sim_wifi:
                    with contextlib.suppress(Exception):
                        device.close()
        self._built.clear()
        if self.iw_standin is not None:
            self.iw_standin.close()
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.board.close()
        if self.lidar is not None:
            self.lidar.close()

    def __enter__(self) -> EmulatedHardware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ internals
    def _on_motion(self, cmd: xp.MotionCommand) -> None:
        with self._lock:
            self.sim.base.send_velocity(Twist(cmd.vx, cmd.vy, cmd.wz))

    def _physics(self) -> None:
        sim_start = self.sim.now_ns()
        wall_start = time.monotonic_ns()
        try:
            while not self._stop.wait(PHYSICS_PERIOD_S):
                target = sim_start + (time.monotonic_ns() - wall_start)
                with self._lock:
                    self.sim.advance_to(target)
                self.physics_steps += 1
        except BaseException as exc:  # keep the error for the caller; the board emulator goes on
            self.error = exc
            log.exception("emulated hardware: physics thread failed")


def start_emulated_hardware(
    sim: Any,
    config: Config,
    *,
    firmware: tuple[int, int] = (3, 5),
    imu_variant: str = "icm20948",
    imu_func: int = xp.FUNC_REPORT_IMU_RAW,
    advance: bool = True,
    wifi: str = "iw",
) -> tuple[Config, EmulatedHardware]:
    """Start the X3 and S2 emulators on ptys around `sim` (a robot.sim.SimRobot).

    Args:
        sim: the simulator; its base is driven by the emulated board, its telemetry and lidar
            feed the emulated board's reports and the emulated lidar's capsules.
        config: the configuration to adapt (ports and backends are replaced).
        firmware: version the emulated board reports.
        imu_variant, imu_func: how the emulated board encodes its IMU frames (0x0B/0x0E; ×1000 or
            MPU LSBs), to exercise the driver's IMU detection.
        advance: run the physics thread (False: the caller advances `sim` itself).
        wifi: "iw" (the iw stand-in + the real IwScanner) or "sim" (the simulator's scanner).

    Returns:
        (config with [robot] backend "x3" + port, [lidar] backend "rplidar" + port (or "none"),
        [wifi] backend "iw" + iw_path (or "sim"); the handle).

    Raises:
        InputError: `wifi` is neither "iw" nor "sim".
    """
    if wifi not in ("iw", "sim"):
        raise InputError(f"emulated WiFi: expected iw or sim, got {wifi!r}")
    board = X3Emulator(
        car_type=config.robot.car_type, version=firmware, imu_variant=imu_variant, imu_func=imu_func
    )
    hw_lidar: S2Emulator | None = None
    new = replace_section(config, "robot", backend="x3", port=board.path)
    sim_devices = sim.devices()
    if config.lidar.backend != "none" and sim_devices.lidar is not None:
        hw_lidar = S2Emulator()
        new = replace_section(new, "lidar", backend="rplidar", port=hw_lidar.path)
    else:
        new = replace_section(new, "lidar", backend="none")
    standin = None
    if wifi == "iw":
        from robot.devices.emulators.iw_standin import start_iw_standin

        new, standin = start_iw_standin(sim, new)
    else:
        new = replace_section(new, "wifi", backend="sim")
    hw = EmulatedHardware(sim, new, sim.clock, board, hw_lidar, iw_standin=standin)
    board.on_motion = hw._on_motion
    sim_devices.telemetry.subscribe(board.update)
    if hw_lidar is not None:
        sim_devices.lidar.subscribe(hw_lidar.update)
        sim_devices.lidar.start()
    try:
        board.start()
        if hw_lidar is not None:
            hw_lidar.start()
        if advance:
            hw._thread = threading.Thread(target=hw._physics, name="emulated-physics", daemon=True)
            hw._thread.start()
    except BaseException:
        with contextlib.suppress(Exception):
            hw.close()
        raise
    return new, hw


def start_emulated_robot(
    config: Config, world: Any = None, *, wifi: str = "iw", **options: Any
) -> tuple[Config, EmulatedHardware]:
    """One call for `--robot-emulated`: a real-time simulator ([sim] world and seed, WallClock) in
    emulated hardware. `hw.sim` is the SimRobot (true pose, world); `hw.devices()` the drivers.

    Args:
        config: the configuration ([sim] world/seed are used; ports and backends are replaced).
        world: a loaded world (default: [sim] world, or the packaged office).
        wifi, options: passed to `start_emulated_hardware`.
    """
    from robot.core.clock import WallClock
    from robot.factory import load_sim_world
    from robot.sim import SimRobot

    world = load_sim_world(config) if world is None else world
    sim = SimRobot(world, config, WallClock())
    return start_emulated_hardware(sim, config, wifi=wifi, **options)


@dataclass(frozen=True)
class EmulatedSurveyResult:
    """What `emulated_survey` measured."""

    bag: Path
    duration_s: float
    scans: int
    distance_m: float
    messages: dict[str, int]
    links: dict[str, str]  # device → "state: detail" at the end of the drive
    board: dict[str, Any]  # X3 driver counters (frames sent/received, checksum errors, zero sends)
    lidar_scans: int
    drift_final_m: float | None
    last_frame_is_stop: bool


def emulated_survey(
    config: Config,
    duration_s: float,
    out: str | Path,
    *,
    world: Any = None,
    wifi: str = "iw",
    on_progress: Callable[[float], None] | None = None,
) -> EmulatedSurveyResult:
    """`simulate --robot-emulated`: the autopilot survey through the REAL drivers, in real time.

    Same as `robot.runner.headless_survey` but the devices are `build_real_devices` on emulated
    hardware (X3 board and S2 on ptys, WiFi via the iw stand-in), and time is wall time, so it
    takes `duration_s` seconds.

    Raises:
        InputError: `out` exists already.
    """
    from robot.core.session import SurveySession
    from robot.factory import build_estimator, load_sim_world
    from robot.features.autopilot import Autopilot
    from robot.runner import RealtimeRunner

    out = Path(out).expanduser()
    if out.exists():
        raise InputError(f"{out} exists already; not overwriting")
    world = load_sim_world(config) if world is None else world
    cfg, hw = start_emulated_robot(config, world, wifi=wifi)
    sim = hw.sim
    runner = None
    session = None
    try:
        devices = hw.devices()
        session = SurveySession(
            devices, hw.clock, cfg, pose_estimator=build_estimator(cfg), initial_pose=sim.true_pose(),
            survey_area=world.survey_area,
        )  # fmt: skip
        session.start()
        session.set_teleop(Autopilot.for_session(session))
        session.start_recording(out)
        runner = RealtimeRunner(session).start()  # no sim: the harness moves the world
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(1.0, left))
            if on_progress is not None:
                on_progress(duration_s - max(0.0, end - time.monotonic()))
        stats = session.stats()
        links = {name: f"{s.state.value}: {s.detail}" for name, s in session.links().items()}
        board_stats = devices.base.stats() if hasattr(devices.base, "stats") else {}
        lidar_scans = int(getattr(devices.lidar, "scans", 0))
    finally:
        if runner is not None:
            runner.stop()
        if session is not None:
            session.close()
        hw.close()
    from rosbags.rosbag2 import Reader

    with Reader(out) as reader:
        messages = {c.topic: c.msgcount for c in reader.connections}
    return EmulatedSurveyResult(
        bag=out,
        duration_s=duration_s,
        scans=stats.scans_total,
        distance_m=stats.distance_m,
        messages=messages,
        links=links,
        board=board_stats,
        lidar_scans=lidar_scans,
        drift_final_m=stats.drift_m,
        last_frame_is_stop=hw.board.last_frame() == xp.encode_stop(),
    )


def config_overrides_toml(config: Config) -> str:
    """The [robot]/[lidar]/[wifi] lines that point another process at these emulators."""
    lines = ["[robot]", f'backend = "{config.robot.backend}"', f'port = "{config.robot.port}"', ""]
    lines += ["[lidar]", f'backend = "{config.lidar.backend}"']
    if config.lidar.backend != "none":
        lines.append(f'port = "{config.lidar.port}"')
    lines += ["", "[wifi]", f'backend = "{config.wifi.backend}"']
    if config.wifi.backend == "iw":
        lines += [f'iface = "{config.wifi.iface}"', f'iw_path = "{config.wifi.iw_path}"']
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """`python -m robot.devices.emulators.harness [--write CONFIG.toml] [--seconds S]`: run the emulated
    robot (simulator + X3 board + S2 on ptys + iw stand-in) for another process to drive, e.g.
    `wifi-survey drive --config CONFIG.toml`. Prints the config lines; Ctrl-C (or SIGTERM) ends it.
    """
    import argparse
    import signal

    from robot.config import load_config

    parser = argparse.ArgumentParser(prog="python -m robot.devices.emulators.harness",
                                     description=main.__doc__)
    parser.add_argument("--config", help="config file to start from ([sim] world and seed)")
    parser.add_argument("--write", help="write the [robot]/[lidar]/[wifi] lines to this TOML file")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: until Ctrl-C)")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    cfg, hw = start_emulated_robot(config)
    text = config_overrides_toml(cfg)
    if args.write:  # atomically: a reader polling for the file never sees half of it
        target = Path(args.write).expanduser()
        partial = target.with_name(target.name + ".partial")
        partial.write_text(text, encoding="utf-8")
        partial.replace(target)
    print(text, end="", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.seconds if args.seconds > 0 else None)
    except KeyboardInterrupt:
        pass
    finally:
        hw.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
