"""Supervised autonomy: time from each stop rule's trigger to the zero-velocity frame on the X3 wire.

The robot is the emulated X3 board (robot/devices/emulators: the real `X3Board` driver over a pty, the
simulator behind it; the S2 LiDAR on a second pty for the dropout rule); a session and its
`RealtimeRunner` drive it with an autonomous source (`Cruise`: named "autopilot", so the session
applies the governor and the stop rules exactly as to the autopilot; the rules sit at the
session's command path, not in the planner). An operator thread presses the presence key every
0.5 s and a UI thread beats the heartbeat at 10 Hz, as the TUI does. The latency is from the
trigger to the first stop frame `FF FC 0A 12 01 00 00 00 00 00 00 1D` after it; the robot must be
driving before and stay stopped after (the hold).

Rules, their trigger, and when the trigger counts as having happened:

* `presence_key`: the operator stops pressing p; from the moment the key became overdue
  (last press + `safety.presence_timeout_s`).
* `presence_pad`: the pad's presence button (LB, evdev through a FIFO) is released; from the release.
* `ui_freeze`: the UI heartbeat stops; from the freeze (so the latency includes `ui_timeout_s`).
* `lidar_dropout`: the S2 is unplugged (no more scans); from the unplug (includes `lidar_timeout_s`).
* `low_battery`: the pack drops to ≈ 9.4 V (the simulator's battery parameters); from the drop
  (includes the 0.2 s mean).
* `stuck`: the wheels stop turning (the board's motion commands no longer reach the simulator's
  base); from the moment the rule's window had passed (block + `safety.stuck_s`).
* `bounds`: the robot drives out of a bounds square; from the moment its true pose (the
  simulator's) was more than `safety.bounds_margin_m` outside (the rule sees the estimate: when
  that is ahead of the truth the stop comes first, counted as 0).
* `ssh_drop`: `wifi-survey drive` in tmux, `tmux kill-session` (the pane's process gets SIGHUP);
  `benchmarks.reliability.stop_latency.fault_process`: the exit path is the same for every source.

    .venv/bin/python -m benchmarks.reliability.autonomy_stops [--trials 5] [--rules a,b,...] [--json F]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import threading
import time
from pathlib import Path

from benchmarks.reliability.stop_latency import (
    BOUND_S,
    EV_KEY,
    FifoPad,
    Measurement,
    driving,
    fault_process,
    first_stop_after,
    moved_after,
    run_trials,
    summary,
    wait_until,
)
from robot.config import Config, replace_section
from robot.devices import LinkState, LinkStatus, TeleopEvent, TeleopState, Twist
from robot.devices.emulators.harness import start_emulated_robot
from robot.features.supervision import distance_outside

BTN_TL = 0x136  # xinput profile: LB, the deadman = the presence button


class Cruise:
    """An autonomous source driving a slow circle (stays in place; commands a steady motion)."""

    name = "autopilot"
    full_scale = True

    def __init__(self, config: Config, vx: float = 0.15, wz: float = 0.3) -> None:
        caps = config.teleop
        self._axes = (vx / caps.max_vx, wz / caps.max_wz)

    def poll(self, now_ns: int) -> tuple[TeleopState, list[TeleopEvent]]:
        x, yaw = self._axes
        return TeleopState(x=x, yaw=yaw, deadman=True, last_input_ns=now_ns), []

    def link(self) -> LinkStatus:
        return LinkStatus(LinkState.OK, None, "cruise")

    def close(self) -> None:
        pass


class Operator:
    """The presence key every 0.5 s and the UI heartbeat at 10 Hz (threads; each can be stopped)."""

    def __init__(self, session, clock) -> None:
        self.session, self.clock = session, clock
        self.keys = threading.Event()
        self.beats = threading.Event()
        self.last_key = self.last_beat = time.monotonic()
        self._threads = [threading.Thread(target=self._run, args=(self.keys, 0.5, "key"), daemon=True),
                         threading.Thread(target=self._run, args=(self.beats, 0.1, "beat"), daemon=True)]
        for t in self._threads:
            t.start()

    def _run(self, stop: threading.Event, period: float, what: str) -> None:
        sup = self.session.supervision
        while not stop.is_set():
            if what == "key":
                sup.presence(self.clock.now_ns())
                self.last_key = time.monotonic()
            else:
                sup.ui_heartbeat(self.clock.now_ns())
                self.last_beat = time.monotonic()
            stop.wait(period)

    def close(self) -> None:
        self.keys.set()
        self.beats.set()
        for t in self._threads:
            t.join()


def measure(rule: str, tmp: Path) -> Measurement:
    """One trial of one rule (see the module docstring)."""
    if rule == "ssh_drop":
        m = fault_process("ssh_drop", tmp)
        return dataclasses.replace(m, fault=rule)
    from robot.core.session import SurveySession
    from robot.runner import RealtimeRunner

    config = Config()
    if rule != "lidar_dropout":
        config = replace_section(config, "lidar", backend="none")
    cfg, hw = start_emulated_robot(config, wifi="sim")
    pad = pad_dev = None
    runner = session = operator = None
    try:
        session = SurveySession(hw.devices(), hw.clock, cfg, initial_pose=hw.sim.true_pose())
        session.start()
        if rule == "presence_pad":
            pad_dir = tmp / f"pad-{time.monotonic_ns()}"
            pad_dir.mkdir()
            pad_dev = FifoPad(pad_dir)
            pad = pad_dev.gamepad(cfg, hw.clock, rescan_s=0.05)
            session.set_presence_pad(pad)
        session.supervision.arm_operator(hw.clock.now_ns())
        operator = Operator(session, hw.clock)
        if pad_dev is not None:
            operator.keys.set()  # this operator holds the pad's button instead of pressing p
        if rule == "bounds":
            p = hw.sim.true_pose()
            r = 0.1  # a 0.2 m square around the start: out by the 0.3 m margin after ≈ 0.4 m
            square = ((p.x - r, p.y - r), (p.x + r, p.y - r), (p.x + r, p.y + r), (p.x - r, p.y + r))
            session.supervision.set_bounds(square)
            source = Cruise(cfg, vx=0.2, wz=0.0)
        else:
            session.supervision.set_bounds(None)
            source = Cruise(cfg)
        session.set_teleop(source)
        runner = RealtimeRunner(session).start()
        board = hw.board
        if pad_dev is not None:
            pad_dev.send((EV_KEY, BTN_TL, 1))
        if not wait_until(lambda: driving(board), 5.0):
            why = session.stats().autonomy_hold or session.stats().safety_reason
            return Measurement(rule, None, False, f"never drove ({why})", setup_failed=True)
        if rule != "bounds":
            time.sleep(0.5)
            if not driving(board):
                return Measurement(rule, None, False, "stopped before the fault: "
                                   + session.stats().autonomy_hold, setup_failed=True)
        t0 = time.monotonic()
        wait = 3.0
        if rule == "presence_key":
            operator.keys.set()
            t0 = operator.last_key + cfg.safety.presence_timeout_s
            wait = cfg.safety.presence_timeout_s + 3.0
        elif rule == "presence_pad":
            pad_dev.send((EV_KEY, BTN_TL, 0))
        elif rule == "ui_freeze":
            operator.beats.set()
        elif rule == "lidar_dropout":
            hw.lidar.unplug()
        elif rule == "low_battery":
            b = hw.sim.board
            b.p = dataclasses.replace(b.p, battery_full_v=9.5, battery_empty_v=9.3)
        elif rule == "stuck":
            def blocked(_cmd: object) -> None:  # the wheels are blocked: commanded motion moves nothing
                with hw._lock:
                    hw.sim.base.send_velocity(Twist())

            hw.board.on_motion = blocked
            t0 += cfg.safety.stuck_s
            wait = cfg.safety.stuck_s + 3.0
        elif rule == "bounds":
            margin = cfg.safety.bounds_margin_m
            out: list[float] = []

            def crossed() -> bool:
                q = hw.sim.true_pose()
                if distance_outside(q.x, q.y, square) > margin:
                    out.append(time.monotonic())
                return bool(out)

            if not wait_until(crossed, 10.0, step=0.002):
                return Measurement(rule, None, False, "never left the bounds")
            t0 = out[0]
        else:
            raise ValueError(rule)
        early = 0.05 if rule in ("stuck", "bounds") else 0.0  # a stop a hair before the trigger counts as 0
        lat = first_stop_after(board, t0 - early, wait)
        if lat is not None:
            lat = max(0.0, lat - early)
        reason = session.stats().autonomy_hold
        if lat is None:
            return Measurement(rule, None, False, f"no stop ({reason or 'no hold'})")
        time.sleep(0.5)
        stayed = not moved_after(board, t0 + max(lat, 0.0) + 0.02)
        expected = {"presence_key": "presence lost", "presence_pad": "presence lost: pad",
                    "ui_freeze": "UI frozen", "lidar_dropout": "LiDAR dropout", "low_battery": "low battery",
                    "stuck": "stuck", "bounds": "left the bounds"}[rule]
        named = reason.startswith(expected)
        note = f"reason: {reason}" if named else f"WRONG reason: {reason!r}"
        if rule == "stuck":
            block_to_stop = first_stop_after(board, t0 - cfg.safety.stuck_s, 0.0)
            note += f"; stop {block_to_stop:.1f} s after the block" if block_to_stop is not None else ""
        return Measurement(rule, lat, lat <= BOUND_S and stayed and named, note)
    finally:
        if operator is not None:
            operator.close()
        if runner is not None:
            runner.stop()
        if session is not None:
            session.close()
        if pad is not None:
            pad.close()
        if pad_dev is not None:
            pad_dev.unplug()
        hw.close()


RULES = ("presence_key", "presence_pad", "ui_freeze", "lidar_dropout", "low_battery", "stuck", "bounds",
         "ssh_drop")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rules = [r for r in args.rules.split(",") if r]
    unknown = set(rules) - set(RULES)
    if unknown:
        ap.error(f"unknown rules: {', '.join(sorted(unknown))}")
    table = run_trials(rules, args.trials, measure)
    print(f"| rule | trials | median | worst | ≤ {BOUND_S} s | reason named |")
    print("|---|---|---|---|---|---|")
    out = {rule: summary(ms) for rule, ms in table.items()}
    for rule, r in out.items():
        print(f"| {rule} | {r['trials']} | {r['median_s'] * 1000:.0f} ms | {r['worst_s'] * 1000:.0f} ms | "
              f"{'yes' if r['ok'] else 'NO'} | {r['notes'][0] if r['notes'] else ''} |")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
