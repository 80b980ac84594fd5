"""SimRobot as a whole: the device bundle, global time order, real-time (wall clock) mode."""

from __future__ import annotations

from robot.config import Config, replace_section
from robot.core.clock import NS_PER_S, SimClock, WallClock
from robot.devices import GroundTruth, LaserScanData, LinkState, SpeedReport, WifiScan
from robot.sim import SimRobot, default_world


def test_devices_bundle_and_start_pose() -> None:
    world = default_world()
    sim = SimRobot(world, Config(), SimClock())
    d = sim.devices()
    assert d.base is sim.base and d.telemetry is sim.board and d.wifi is sim.wifi
    assert d.lidar is sim.lidar and d.ground_truth is sim.ground_truth
    for dev in (d.base, d.telemetry, d.wifi, d.lidar):
        assert isinstance(dev.name, str) and dev.link().state in (LinkState.OK, LinkState.CONNECTING)
    assert sim.true_pose() == world.start_pose
    assert sim.collisions == 0
    none = SimRobot(world, replace_section(Config(), "lidar", backend="none"), SimClock())
    assert none.devices().lidar is None


def test_all_callbacks_fire_in_time_order_at_their_time() -> None:
    clock = SimClock()
    sim = SimRobot(default_world(), Config(), clock)
    fired: list[tuple[int, int, str]] = []

    def stamp_of(x) -> int:
        if isinstance(x, WifiScan):
            return x.end_ns
        if isinstance(x, LaserScanData):
            return x.stamp_ns + round(x.scan_time * NS_PER_S)
        return x.stamp_ns

    for dev in (sim.board, sim.wifi, sim.lidar, sim.ground_truth):
        dev.subscribe(lambda x: fired.append((clock.now_ns(), stamp_of(x), type(x).__name__)))
    sim.wifi.start()
    sim.lidar.start()
    end = sim.t0_ns + 3 * NS_PER_S
    sim.advance_to(end)
    assert clock.now_ns() == end and sim.now_ns() == end
    assert all(now == t for now, t, _ in fired)  # each callback runs at its delivery time
    times = [t for _, t, _ in fired]
    assert times == sorted(times)
    kinds = {k for _, _, k in fired}
    assert {
        "SpeedReport",
        "ImuReport",
        "AttitudeReport",
        "EncoderReport",
        "WifiScan",
        "LaserScanData",
        "GroundTruth",
    } <= kinds


def test_real_time_mode_with_a_wall_clock() -> None:
    clock = WallClock()
    sim = SimRobot(default_world(), Config(), clock)
    got: list = []
    sim.board.subscribe(got.append)
    sim.ground_truth.subscribe(got.append)
    sim.advance_to(sim.t0_ns + NS_PER_S // 2)  # the runner passes wall times
    speed = [r for r in got if isinstance(r, SpeedReport)]
    gt = [r for r in got if isinstance(r, GroundTruth)]
    assert len(speed) == 13 and len(gt) == 50
    assert sim.now_ns() == sim.t0_ns + NS_PER_S // 2
    sim.advance_to(sim.t0_ns)  # never backwards
    assert sim.now_ns() == sim.t0_ns + NS_PER_S // 2
