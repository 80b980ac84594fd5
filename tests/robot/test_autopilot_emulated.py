"""The same autopilot code against the emulated X3 board and RPLIDAR S2 on pseudo-terminals.

One module-scoped run: the simulator in real time inside the emulated hardware
(robot/devices/emulators/harness.py), the real drivers on the ptys (X3Board, RPLidar), a SurveySession
with the live LiDAR pose (the scan matcher), the autopilot as its teleop source with an operator
armed (presence key and UI heartbeat simulated by a thread), recording a bag. After `DRIVE_S` the
presence pings stop; the presence rule must put a zero-velocity frame on the board's pty within
0.5 s of the presence deadline. The tests then read what crossed the pty (raw frame bytes,
decoded here byte by byte), the bag, and the simulator's true trajectory.
"""

from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np
import pytest

from pipeline.bagread import open_bag, read_wifi
from robot.config import Config, replace_section
from robot.core.clock import WallClock
from robot.core.pose import ScanMatchEstimator
from robot.core.session import SurveySession
from robot.devices.drivers import x3_protocol as xp
from robot.devices.emulators.harness import start_emulated_hardware
from robot.factory import build_estimator
from robot.features.autopilot import Autopilot
from robot.runner import RealtimeRunner
from robot.sim import SimRobot, default_world
from robot.sim.geometry import point_segment_distance

DRIVE_S = 7.0
PRESENCE_TIMEOUT_S = 1.0
PRESENCE_EVERY_S = 0.3
HEARTBEAT_S = 0.1
STOP_BUDGET_S = 0.5  # issue 13 item 4: every stop rule within 0.5 s


class Operator(threading.Thread):
    """The UI heartbeat and the presence key, as the TUI gives them (the presence can be let go)."""

    def __init__(self, session: SurveySession) -> None:
        super().__init__(name="simulated-operator", daemon=True)
        self.session = session
        self.present = True
        self.last_presence_mono = time.monotonic()
        self.done = threading.Event()

    def run(self) -> None:
        sup, clock = self.session.supervision, self.session.clock
        next_presence = 0.0
        while not self.done.wait(HEARTBEAT_S):
            sup.ui_heartbeat(clock.now_ns())
            now = time.monotonic()
            if self.present and now >= next_presence:
                sup.presence(clock.now_ns())
                self.last_presence_mono = now
                next_presence = now + PRESENCE_EVERY_S


def motion_frames(raw_frames: list[tuple[float, bytes]]) -> list[tuple[float, float, float, float]]:
    """(arrival, vx, vy, wz) of every 0x12 frame, decoded from its bytes here (not by the driver's
    decoder): FF FC | LEN 0A | FUNC 12 | car type | vx, vy (mm/s), wz (mrad/s) int16 LE | checksum
    (the sum of LEN … wz)."""
    out = []
    for t, raw in raw_frames:
        if raw[3] != xp.FUNC_MOTION:
            continue
        assert raw[:3] == bytes((0xFF, 0xFC, 0x0A)) and len(raw) == 12, raw.hex()
        assert raw[-1] == sum(raw[2:-1]) & 0xFF, raw.hex()
        car_type, vx, vy, wz = struct.unpack("<Bhhh", raw[4:11])
        assert car_type == xp.CAR_TYPE_X3
        out.append((t, vx / 1000.0, vy / 1000.0, wz / 1000.0))
    return out


def _milli(value: float) -> int:
    """What the protocol puts on the wire for a velocity: ×1000, truncated toward zero."""
    return math.trunc(round(value * 1000.0, 6))


def route_segments(routes: list[list[tuple[float, float]]]) -> np.ndarray:
    """Every planned route's legs as (S, 4) segments (x1, y1, x2, y2)."""
    legs = [np.hstack([a[:-1], a[1:]]) for a in (np.asarray(r, dtype=float) for r in routes) if len(a) > 1]
    return np.vstack(legs)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> dict:
    config = replace_section(Config(), "lidar", pose_estimator="lidar")
    # LiDAR dropout at 1 s, not 0.3 s: on a test machine shared by several jobs the emulator's and
    # the driver's threads can be starved for 0.3 s (measured: one run of four held the autopilot
    # that way); this module is about the autopilot driving the real stack and the presence stop.
    config = replace_section(config, "safety", presence_timeout_s=PRESENCE_TIMEOUT_S, lidar_timeout_s=1.0)
    world = default_world()
    sim = SimRobot(world, config, WallClock())
    cfg, hw = start_emulated_hardware(sim, config, wifi="sim")
    out = tmp_path_factory.mktemp("autopilot-emulated") / "bag"
    result: dict = {"bag": out, "config": cfg}
    session = runner = operator = None
    try:
        devices = hw.devices()
        session = SurveySession(devices, hw.clock, cfg, pose_estimator=build_estimator(cfg),
                                initial_pose=sim.true_pose(), survey_area=world.survey_area)
        result["estimator"] = session.estimator
        session.supervision.arm_operator(hw.clock.now_ns())
        operator = Operator(session)
        operator.start()
        session.start()
        pilot = Autopilot.for_session(session)
        session.set_teleop(pilot)
        session.start_recording(out)
        runner = RealtimeRunner(session).start()  # no sim: the harness moves the world
        truth: list[tuple[float, float, float]] = []
        end = time.monotonic() + DRIVE_S
        while time.monotonic() < end:
            p = sim.true_pose()
            truth.append((time.monotonic(), p.x, p.y))
            time.sleep(0.05)
        # let go of the presence while the robot drives (the last frame on the wire is not a stop)
        moving_by = time.monotonic() + 3.0
        while time.monotonic() < moving_by and not [m for m in hw.board.motions()[-3:] if not m[1].is_stop]:
            time.sleep(0.02)
        operator.present = False
        deadline = operator.last_presence_mono + PRESENCE_TIMEOUT_S
        time.sleep(PRESENCE_TIMEOUT_S + 1.0)
        result.update(truth=truth, routes=[list(r) for r in pilot.routes], deadline=deadline,
                      hold=session.stats().autonomy_hold, stats=session.stats(),
                      wire=[(w.t, w.raw) for w in hw.board.wire], lidar_scans=devices.lidar.scans)
    finally:
        if operator is not None:
            operator.done.set()
        if runner is not None:
            runner.stop()
        if session is not None:
            session.close()
        hw.close()
    return result


def test_the_base_got_the_autopilots_velocities_over_the_pty(run) -> None:
    frames = motion_frames([(t, raw) for t, raw in run["wire"] if t < run["deadline"]])
    moving = [f for f in frames if f[1:] != (0.0, 0.0, 0.0)]
    assert len(moving) >= 0.5 * 20 * DRIVE_S  # 20 Hz control loop, most of it driving
    caps = run["config"].teleop
    assert max(abs(f[1]) for f in moving) > 0.05  # it drove, not just turned
    speeds = np.abs(np.array([f[1:] for f in moving]))
    assert (speeds <= np.array([caps.max_vx, caps.max_vy, caps.max_wz]) + 1e-3).all()
    # every velocity recorded as /cmd_vel reached the board as its mm/s, mrad/s truncation
    with open_bag(run["bag"]) as bag:
        sent = {(_milli(m.msg.linear.x), _milli(m.msg.linear.y), _milli(m.msg.angular.z))
                for m in bag.messages(["/cmd_vel"])}
    on_wire = {(round(vx * 1000), round(vy * 1000), round(wz * 1000)) for _, vx, vy, wz in moving}
    assert on_wire <= sent | {(0, 0, 0)}
    assert len(on_wire) >= 20  # a steered path, not one repeated command


def test_the_robot_moved_along_the_autopilots_plan(run) -> None:
    truth, routes = run["truth"], run["routes"]
    assert isinstance(run["estimator"], ScanMatchEstimator)  # the live LiDAR pose
    assert routes, "the autopilot planned nothing"
    xy = np.array([(x, y) for _, x, y in truth])
    assert float(np.hypot(*(xy[-1] - xy[0]))) > 0.3  # the true robot went somewhere
    travelled = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    assert travelled > 0.5
    off = point_segment_distance(xy[:, 0], xy[:, 1], route_segments(routes)).min(axis=1)
    # the true pose follows the planned routes (the estimate it steers by is within centimetres)
    p95 = float(np.percentile(off, 95))
    assert p95 < 0.1 and float(off.max()) < 0.2, (off.max(), p95)  # measured: at most 2.0–3.3 cm


def test_scans_were_recorded(run) -> None:
    with open_bag(run["bag"]) as bag:
        scans = read_wifi(bag)
        counts = {name: t.count for name, t in bag.info.topics.items()}
    assert len(scans) >= 0.6 * DRIVE_S and len(scans.bssids) > 5
    assert counts["/scan"] >= 0.6 * 10 * DRIVE_S and run["lidar_scans"] >= counts["/scan"] * 0.9
    assert run["stats"].scans_total == len(scans)


def test_presence_lost_puts_a_stop_frame_on_the_pty_within_half_a_second(run) -> None:
    deadline = run["deadline"]
    assert run["hold"] == f"presence lost: no presence key for {PRESENCE_TIMEOUT_S:g} s"
    frames = motion_frames(run["wire"])
    before = [f for f in frames if f[0] < deadline]
    assert before and before[-1][1:] != (0.0, 0.0, 0.0), "the robot was not driving when presence was lost"
    stops = [f[0] for f in frames if f[0] >= deadline and f[1:] == (0.0, 0.0, 0.0)]
    assert stops, "no stop frame after the presence deadline"
    latency = stops[0] - deadline
    print(f"presence lost → stop frame on the pty: {latency * 1000:.0f} ms")
    assert latency <= STOP_BUDGET_S
    after = [f for f in frames if f[0] >= stops[0]]
    assert all(f[1:] == (0.0, 0.0, 0.0) for f in after)  # held: nothing moves it again
