"""The REAL driver stack (X3 board + RPLIDAR drivers) against emulated hardware around the simulator.

One module-scoped run records a ~10 s bag through build_real_devices → SurveySession → BagRecorder
(X3 driver ↔ emulated board, RPLIDAR driver ↔ emulated S2, IwScanner ↔ the iw stand-in);
the tests check the bag with the pipeline's reader and against a simulator bag, the odometry
against the simulator's truth, and the stop latencies on the wire.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from pipeline.bagread import open_bag, read_ground_truth, read_trajectory, read_wifi
from pipeline.errors import InputError
from pipeline.export import export_bag
from robot.config import Config, replace_section
from robot.core.clock import SimClock, WallClock
from robot.core.session import SurveySession
from robot.devices import LinkState, LinkStatus, TeleopState, Twist
from robot.devices.drivers import x3_protocol as xp
from robot.devices.drivers.x3_board import X3Board
from robot.devices.emulators.harness import start_emulated_hardware
from robot.runner import RealtimeRunner, headless_survey
from robot.sim import SimRobot, default_world

RECORD_S = 10.0


class ScriptedDrive:
    """A TeleopSource: drive a gentle arc with the deadman held, until told otherwise."""

    name = "scripted"

    def __init__(self, clock) -> None:
        self.clock = clock
        self.deadman = True
        self.frozen_input_ns: int | None = None  # set: input goes silent (SSH dropped, pad frozen)

    def poll(self, now_ns: int) -> tuple[TeleopState, list]:
        last = self.frozen_input_ns if self.frozen_input_ns is not None else self.clock.now_ns()
        return TeleopState(x=0.6, y=0.0, yaw=0.3, deadman=self.deadman, last_input_ns=last), []

    def link(self) -> LinkStatus:
        return LinkStatus(LinkState.OK)

    def close(self) -> None:
        pass


def first_stop_after(emulator, t0: float, timeout: float = 2.0) -> float | None:
    """Seconds from monotonic `t0` to the first all-zero motion frame the emulated board received."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        stops = [t for t, m in emulator.motions() if t >= t0 and m.is_stop]
        if stops:
            return min(stops) - t0
        time.sleep(0.005)
    return None


@pytest.fixture(scope="module")
def emulated_run(tmp_path_factory):
    base = Config()
    world = default_world()
    clock = WallClock()
    sim = SimRobot(world, base, clock)
    config, hw = start_emulated_hardware(sim, base)
    out = tmp_path_factory.mktemp("emulated") / "bag"
    result: dict = {"config": config, "hw": hw, "sim": sim, "bag": out}
    devices = hw.devices()
    session = SurveySession(
        devices, hw.clock, config, initial_pose=sim.true_pose(), survey_area=world.survey_area
    )
    drive = ScriptedDrive(hw.clock)
    runner = RealtimeRunner(session)  # no sim: the harness advances the world
    try:
        session.start()
        session.set_teleop(drive)
        runner.start()
        session.start_recording(out)
        time.sleep(RECORD_S)
        stats = session.stats()
        result["stats"] = stats
        result["true_pose"] = sim.true_pose()
        result["links"] = session.links()

        # 1. Deadman released: zero on the very next control tick.
        t0 = time.monotonic()
        drive.deadman = False
        result["deadman_latency_s"] = first_stop_after(hw.board, t0)
        drive.deadman = True
        time.sleep(0.3)
        # 2. Input silent (last_input_ns frozen while the deadman still reads held): the supervisor's
        #    input timeout, then zero.
        t0 = time.monotonic()
        drive.frozen_input_ns = hw.clock.now_ns()
        result["silent_input_latency_s"] = first_stop_after(hw.board, t0)
        drive.frozen_input_ns = None
        time.sleep(0.3)
        # 3. The control loop itself stops calling the base (a hung UI/loop): the driver's own
        #    watchdog re-sends zero; the runner's stall watchdog is off for this measurement.
        runner.stop()  # stop() ends with a stop frame: restart the motion first
        session.control_tick()
        t0 = time.monotonic()
        result["stalled_loop_latency_s"] = first_stop_after(hw.board, t0)
        result["board_stats"] = devices.base.stats()
        result["lidar_counts"] = (hw.lidar.capsules_sent, devices.lidar.scans, devices.lidar.checksum_errors)
    finally:
        runner.stop()
        session.close()
        result["last_frame"] = hw.board.last_frame()
        hw.close()
    return result


def test_bag_is_read_by_the_pipeline(emulated_run, tmp_path: Path) -> None:
    bag_path = emulated_run["bag"]
    with open_bag(bag_path) as bag:
        info = bag.info
        scans = read_wifi(bag)
        traj = read_trajectory(bag)
        truth = read_ground_truth(bag)
    assert RECORD_S * 0.7 < info.duration_s < RECORD_S * 1.5
    counts = {name: t.count for name, t in info.topics.items()}
    # Rates through the real drivers: lidar ≈ 10 Hz, odometry ≈ 25 Hz, WiFi ≈ 1 Hz.
    assert counts["/scan"] >= 0.7 * 10 * RECORD_S
    assert counts["/odom"] >= 0.7 * 25 * RECORD_S
    assert counts["/imu/data_raw"] >= 0.7 * 25 * RECORD_S
    assert counts["/wifi/scan"] >= 0.6 * RECORD_S
    assert len(scans) == counts["/wifi/scan"] and len(scans.bssids) > 5
    assert scans.backends == ("iw",)  # the real IwScanner parsed the iw stand-in's text
    assert truth is not None and len(traj) >= counts["/odom"] * 0.9
    export_bag(bag_path, tmp_path / "fp.csv")
    header = (tmp_path / "fp.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["Timestamp", "X_Pos", "Y_Pos"] and len(header) > 8


def test_same_topics_and_types_as_a_simulator_bag(emulated_run, tmp_path: Path) -> None:
    sim_bag = tmp_path / "simbag"
    headless_survey(Config(), 3.0, sim_bag)
    with open_bag(sim_bag) as bag:
        sim_types = {n: t.msgtype for n, t in bag.info.topics.items()}
    with open_bag(emulated_run["bag"]) as bag:
        emu_types = {n: t.msgtype for n, t in bag.info.topics.items()}
    assert emu_types == sim_types


def test_real_stack_odometry_tracks_the_truth(emulated_run) -> None:
    stats, true_pose = emulated_run["stats"], emulated_run["true_pose"]
    assert stats.distance_m > 0.5  # it really drove (gear 1 of 3: 0.6 × 0.125 m/s)
    err = ((stats.pose.x - true_pose.x) ** 2 + (stats.pose.y - true_pose.y) ** 2) ** 0.5
    assert err < 0.05 * stats.distance_m + 0.05
    assert stats.battery_v is not None and 5.0 < stats.battery_v < 30.0
    links = emulated_run["links"]
    for name in ("base", "board", "lidar"):
        assert links[name].state is LinkState.OK, (name, links[name])
    assert "IMU icm20948" in links["board"].detail


def test_driver_and_emulators_were_clean(emulated_run) -> None:
    board = emulated_run["board_stats"]
    # Clean links; a loaded test machine may starve a reader long enough for the pty to overrun
    # (as a UART would), so allow a trace of errors, never a broken stream.
    frames = sum(board["frames_received"].values())
    assert board["write_errors"] == 0 and board["checksum_errors"] <= 0.01 * frames
    # Each report type at ≈ 25 Hz for the whole run.
    reports = (xp.FUNC_REPORT_SPEED, xp.FUNC_REPORT_IMU_RAW, xp.FUNC_REPORT_ATTITUDE, xp.FUNC_REPORT_ENCODER)
    for func in reports:
        assert board["frames_received"][func] >= 0.6 * 25 * RECORD_S
    capsules, scans, errors = emulated_run["lidar_counts"]
    assert scans >= 0.6 * 10 * RECORD_S and capsules >= 80 * scans and errors <= 0.01 * capsules


def test_stop_latencies_on_the_wire(emulated_run) -> None:
    deadman = emulated_run["deadman_latency_s"]
    silent = emulated_run["silent_input_latency_s"]
    stalled = emulated_run["stalled_loop_latency_s"]
    print(f"stop latency: deadman {deadman:.3f} s, silent input {silent:.3f} s, stalled loop {stalled:.3f} s")
    assert deadman is not None and deadman <= 0.2
    # input_timeout_s (0.5 s) counts from the last input: zero is on the wire ≤ one tick after it.
    assert silent is not None and silent <= 0.5 + 0.15
    # The driver's own watchdog: ≤ 0.5 s after the last command even with no control loop at all.
    assert stalled is not None and stalled <= 0.5


def test_last_frame_is_a_stop(emulated_run) -> None:
    assert emulated_run["last_frame"] == xp.encode_stop()


def test_harness_with_a_simclock_sim_runs_in_real_time() -> None:
    base = Config()
    sim = SimRobot(default_world(), base, SimClock())
    config, hw = start_emulated_hardware(sim, replace_section(base, "lidar", backend="none"))
    try:
        assert config.lidar.backend == "none" and hw.lidar is None
        assert config.robot.backend == "x3" and config.robot.port == hw.board.path
        t_sim0 = hw.clock.now_ns()
        board = X3Board(config, hw.clock).open()
        got = []
        board.subscribe(got.append)
        time.sleep(0.5)
        elapsed = (hw.clock.now_ns() - t_sim0) / 1e9
        assert 0.4 < elapsed < 1.0  # the SimClock moves at wall rate
        assert got and all(abs(r.stamp_ns - hw.clock.now_ns()) < 1e9 for r in got)
        board.close()
    finally:
        hw.close()


def test_start_emulated_robot_in_one_call() -> None:
    from robot.devices.emulators.harness import start_emulated_robot

    config, hw = start_emulated_robot(Config(), wifi="sim")
    try:
        assert config.wifi.backend == "sim" and hw.iw_standin is None
        devices = hw.devices()
        assert isinstance(devices.base, X3Board) and devices.ground_truth is not None
        for _ in range(8):  # keep commanding, as a control loop does (silence → the watchdog's zero)
            devices.base.send_velocity(Twist(0.2, 0.0, 0.0))
            time.sleep(0.05)
        assert hw.sim.base.last_command.vx == pytest.approx(0.2)
        assert devices.base.link().state is LinkState.OK
    finally:
        hw.close()
    assert hw.board.last_frame() == xp.encode_stop()


def test_emulated_survey_one_call(tmp_path: Path) -> None:
    from robot.devices.emulators.harness import emulated_survey

    result = emulated_survey(Config(), 4.0, tmp_path / "bag")
    assert result.last_frame_is_stop
    assert result.scans >= 2 and result.lidar_scans >= 25 and result.distance_m > 0.1
    assert result.messages["/wifi/scan"] == result.scans and result.messages["/scan"] >= 25
    assert result.links["base"].startswith("ok:") and "firmware 3.5" in result.links["base"]
    assert result.board["checksum_errors"] <= 0.01 * sum(result.board["frames_received"].values())
    with open_bag(result.bag) as bag:
        assert read_wifi(bag).backends == ("iw",)
    with pytest.raises(InputError, match="exists already"):
        emulated_survey(Config(), 1.0, result.bag)


def test_standalone_emulated_robot_for_another_process(tmp_path: Path) -> None:
    import subprocess
    import sys

    from robot.config import load_config
    from robot.devices.drivers.build import build_real_devices

    cfg_path = tmp_path / "emu.toml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robot.devices.emulators.harness", "--write", str(cfg_path),
         "--seconds", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 15
        while not cfg_path.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        config = load_config(cfg_path)
        backends = (config.robot.backend, config.lidar.backend, config.wifi.backend)
        assert backends == ("x3", "rplidar", "iw")
        devices = build_real_devices(config, WallClock())
        try:
            assert devices.base.version is not None and devices.base.version.text == "3.5"
            scan = devices.wifi.scan_once()  # the iw stand-in answers across processes
            assert scan.backend == "iw" and len(scan.bss) > 3
        finally:
            devices.base.close()
            devices.lidar.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr.read().decode()[-500:]
