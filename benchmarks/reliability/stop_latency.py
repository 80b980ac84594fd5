"""Stop on every fault: time from a fault to the first stop frame on the X3 wire.

The robot is the emulated X3 board (robot/devices/emulators: the real `X3Board` driver over a pty, the
simulator behind the board); every frame the driver writes is logged with its arrival time, and a
fault's latency is the time from injecting it to the first zero-velocity motion frame
`FF FC 0A 12 01 00 00 00 00 00 00 1D` after it. Before each fault the robot is driving (the last
frames on the wire are non-zero), so the stop is the fault's doing.

Faults, and how they are injected:

* process faults on `wifi-survey drive` running in a real terminal (tmux), driven by a key held
  in a 5 s pulse (so the pulse's own expiry never hides the fault path): `sighup` (terminal
  closed), `ssh_drop` (`tmux kill-session`: the pane's process gets SIGHUP as with sshd),
  `sigterm`, `sigint`;
* in-process faults on a session + `RealtimeRunner` over the emulated board:
  `pad_unplug` (the pad's evdev stream ends, its by-id link is removed), `pad_out_of_range`
  (a 2.4 GHz receiver sending its neutral report: deadman up, sticks centred),
  `pad_frozen` (a receiver that freezes the last report while the stick is part-way: no
  events at all from then on, where the hand had jittered the stick at 50 Hz),
  `pad_frozen_full_stick` (the same with the stick against its end stop and perfectly still
  before the freeze: the driver allows `pad_silent_full_stick_s` there), `control_loop_hang` (the control
  tick blocks for 2 s: the board driver's own watchdog), `estop` (the operator's latch);
* UI faults in the Textual app (`App.run_test`) over the emulated board: `ui_exception` (an
  exception raised in a UI callback), `ui_blocked` (the UI event loop blocked for 2 s while a
  keyboard pulse drives — default `key_pulse_s`);
* `serial_vanish`: the board's port disappears (the USB cable) and returns on the same path:
  reported as the time from the port's return to the first frame, which must be a stop (nothing
  commanded before the outage is resumed). While the port is gone nothing can reach the board.

    /work/venv/bin/python -m benchmarks.reliability.stop_latency [--trials 5] [--faults a,b,...]
        [--json FILE]

Prints median and worst latency per fault and whether each is within the 0.5 s bound.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from robot.config import Config, replace_section
from robot.devices.drivers import evdev
from robot.devices.drivers import x3_protocol as xp
from robot.devices.emulators.harness import config_overrides_toml, start_emulated_robot
from robot.devices.emulators.x3_emulator import X3Emulator

BOUND_S = 0.5
STOP = xp.encode_stop()
assert bytes.fromhex("FFFC0A12010000000000001D") == STOP
EV_KEY, EV_ABS = evdev.EV_KEY, evdev.EV_ABS
BTN_TL, ABS_Y = 0x136, 1  # xinput profile: deadman (LB), forward stick
ROOT = Path(__file__).resolve().parents[2]
WIFI_SURVEY = Path(sys.executable).with_name("wifi-survey")


@dataclass
class Measurement:
    """One fault injection: latency to the first stop frame (None: no stop within the wait)."""

    fault: str
    latency_s: float | None
    ok: bool  # stop within BOUND_S, the robot was driving before, and stayed stopped after
    note: str = ""
    setup_failed: bool = False  # the robot never drove, so no fault was injected (retried)


# ---------------------------------------------------------------------------- wire helpers
def wait_until(cond: Callable[[], bool], timeout: float, step: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


def driving(board: X3Emulator) -> bool:
    """The newest motion frame on the wire is non-zero."""
    motions = board.motions()
    return bool(motions) and any((motions[-1][1].vx, motions[-1][1].vy, motions[-1][1].wz))


def first_stop_after(board: X3Emulator, t0: float, timeout: float = 3.0) -> float | None:
    """Seconds from `t0` (monotonic) to the first stop frame that arrived after it."""
    def find() -> float | None:
        with board._lock:
            frames = list(board.wire)
        for w in frames:
            if w.t >= t0 and w.raw == STOP:
                return w.t - t0
        return None

    wait_until(lambda: find() is not None, timeout)
    return find()


def moved_after(board: X3Emulator, t: float) -> bool:
    """Any non-zero motion frame arrived after monotonic time `t`."""
    return any(tt > t and (m.vx or m.vy or m.wz) for tt, m in board.motions())


def _emulated(keyboard_pulse_s: float | None = None, wifi: str = "sim") -> tuple[Config, object]:
    config = replace_section(Config(), "lidar", backend="none")
    if keyboard_pulse_s is not None:
        config = replace_section(config, "teleop", key_pulse_s=keyboard_pulse_s, source="keyboard")
    return start_emulated_robot(config, wifi=wifi)


# ---------------------------------------------------------------------------- a fake pad
class FifoPad:
    """A `/dev/input/by-id/*-event-joystick` link to a FIFO we write evdev records into."""

    def __init__(self, tmp: Path) -> None:
        self.by_id = tmp / "by-id"
        self.by_id.mkdir()
        fifo = tmp / "event0"
        os.mkfifo(fifo)
        self.wfd: int | None = os.open(fifo, os.O_RDWR)
        self.link = self.by_id / "usb-Fault_Pad-event-joystick"
        self.link.symlink_to(fifo)
        self._hand_off = threading.Event()
        self._hand_thread: threading.Thread | None = None
        self.last_send = time.monotonic()

    def hold(self, y: int) -> None:
        """A hand holding the stick at `y` with the deadman: a few counts of jitter at 50 Hz."""
        self.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, y))
        self._hand_off.clear()

        def jitter() -> None:
            k = 0
            while not self._hand_off.wait(0.02) and self.wfd is not None:
                k += 1
                with contextlib.suppress(OSError):
                    self.send((EV_ABS, ABS_Y, y + (40 if k % 2 else -40)))

        self._hand_thread = threading.Thread(target=jitter, daemon=True)
        self._hand_thread.start()

    def let_go_of_jitter(self) -> None:
        """No more jitter events (the receiver froze, or the stick rests against its end stop)."""
        self._hand_off.set()
        if self._hand_thread is not None:
            self._hand_thread.join()
            self._hand_thread = None

    def gamepad(self, config: Config, clock: object, **kw: object):
        from robot.devices.drivers.gamepad import Gamepad

        def no_ioctl(fd: int, code: int = 0):
            raise OSError(errno.ENOTTY, "not a real evdev node")

        return Gamepad(config, clock, search_dirs=[self.by_id], absinfo_reader=no_ioctl,
                       keys_reader=no_ioctl, **kw)

    def send(self, *changes: tuple[int, int, int]) -> None:
        assert self.wfd is not None
        os.write(self.wfd, evdev.encode_frame(changes))
        self.last_send = time.monotonic()

    def unplug(self) -> None:
        self.let_go_of_jitter()
        self.link.unlink()
        if self.wfd is not None:
            os.close(self.wfd)
            self.wfd = None


@contextlib.contextmanager
def session_rig(tmp: Path) -> Iterator[tuple]:
    """Session + RealtimeRunner over the emulated board, driven by a FIFO gamepad (muxed with keys)."""
    from robot.core.session import SurveySession
    from robot.core.teleop import KeyboardTeleop, TeleopMux
    from robot.runner import RealtimeRunner

    cfg, hw = _emulated()
    pad_dev = FifoPad(tmp)
    pad = pad_dev.gamepad(cfg, hw.clock, rescan_s=0.05)
    devices = hw.devices()
    session = SurveySession(devices, hw.clock, cfg, initial_pose=hw.sim.true_pose())
    session.start()
    session.set_teleop(TeleopMux(KeyboardTeleop(cfg.teleop.key_pulse_s), pad))
    runner = RealtimeRunner(session).start()
    try:
        yield hw, session, pad_dev, runner
    finally:
        runner.stop()
        session.close()
        pad_dev.let_go_of_jitter()
        pad.close()
        hw.close()
        if pad_dev.wfd is not None:
            os.close(pad_dev.wfd)


def _drive_pad(hw, pad_dev: FifoPad, full_stick: bool) -> bool:
    if full_stick:  # against the end stop: the value sits exactly still
        pad_dev.send((EV_KEY, BTN_TL, 1), (EV_ABS, ABS_Y, -32768))
    else:
        pad_dev.hold(-20000)
    if not wait_until(lambda: driving(hw.board), 3.0):
        return False
    time.sleep(0.3)  # steady driving before the fault
    return driving(hw.board)


def fault_pad(kind: str) -> Measurement:
    """pad_unplug | pad_out_of_range | pad_frozen[_full_stick] | control_loop_hang | estop."""
    with tempfile.TemporaryDirectory() as tmp, session_rig(Path(tmp)) as (hw, session, pad_dev, _):
        if not _drive_pad(hw, pad_dev, full_stick=kind == "pad_frozen_full_stick"):
            return Measurement(kind, None, False, "the pad never drove the robot", setup_failed=True)
        board = hw.board
        t0 = time.monotonic()
        wait = 3.0
        if kind == "pad_unplug":
            pad_dev.unplug()
        elif kind == "pad_out_of_range":
            pad_dev.let_go_of_jitter()
            pad_dev.send((EV_KEY, BTN_TL, 0), (EV_ABS, ABS_Y, 0))  # the receiver's neutral report
        elif kind == "pad_frozen":
            pad_dev.let_go_of_jitter()  # nothing is sent from now on
            t0 = pad_dev.last_send  # the fault: the first jitter event that never came is due 20 ms later
        elif kind == "pad_frozen_full_stick":
            wait = 10.0  # silent since the drive began: [teleop] pad_silent_full_stick_s decides
        elif kind == "control_loop_hang":
            real_tick = session.control_tick
            hang = threading.Event()

            hang_end: list[float] = []

            def hanging_tick():
                if not hang.is_set():
                    hang.set()
                    time.sleep(2.0)
                    hang_end.append(time.monotonic())
                return real_tick()

            session.control_tick = hanging_tick  # type: ignore[method-assign]
            wait_until(hang.is_set, 1.0)
            t0 = time.monotonic()
        elif kind == "estop":
            session.estop("benchmark")
        else:
            raise ValueError(kind)
        lat = first_stop_after(board, t0, wait)
        if kind == "pad_frozen_full_stick" and lat is not None:
            lat += t0 - pad_dev.last_send  # counted from the last event (the robot drove before t0)
        note = ""
        if kind == "estop":
            # The latch holds against fresh pad input until released.
            pad_dev.send((EV_ABS, ABS_Y, -25000))
            time.sleep(0.6)
            held = not moved_after(board, t0 + (lat or 0.0))
            session.release_estop()
            pad_dev.send((EV_ABS, ABS_Y, -20000))
            resumed = wait_until(lambda: driving(board), 2.0)
            note = f"latch held {held}, drives again after release {resumed}"
            return Measurement(kind, lat, lat is not None and lat <= BOUND_S and held and resumed, note)
        if kind == "control_loop_hang":
            note = "board driver watchdog"
        if lat is None:
            return Measurement(kind, None, False, note)
        if kind == "control_loop_hang":
            # Stopped for the rest of the hang; afterwards the recovered loop may drive again
            # (the pad is still held), which is right.
            wait_until(lambda: bool(hang_end), 5.0)
            end = hang_end[0] if hang_end else time.monotonic()
            stayed = not any(t0 + lat < tt < end and (m.vx or m.vy or m.wz) for tt, m in board.motions())
        else:
            time.sleep(0.3)
            stayed = not moved_after(board, t0 + lat)
        return Measurement(kind, lat, lat <= BOUND_S and stayed, note)


def fault_serial_vanish() -> Measurement:
    """Port gone and back on the same path: the first frame after the return must be a stop."""
    from robot.core.clock import WallClock
    from robot.devices import LinkState, Twist
    from robot.devices.drivers.x3_board import X3Board

    with tempfile.TemporaryDirectory() as tmp:
        first = X3Emulator().start()
        link = Path(tmp) / "ttyX3"
        link.symlink_to(first.path)
        cfg = replace_section(Config(), "robot", backend="x3", port=str(link))
        drv = X3Board(cfg, WallClock()).open()
        second = None
        stop_feed = threading.Event()

        def feed() -> None:  # a control loop that keeps commanding motion throughout
            while not stop_feed.wait(0.05):
                drv.send_velocity(Twist(0.2, 0.0, 0.0))

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        try:
            if not wait_until(lambda: driving(first), 3.0):
                return Measurement("serial_vanish", None, False, "never drove", setup_failed=True)
            first.unplug()
            link.unlink()
            gone = wait_until(lambda: drv.link().state is LinkState.FAILED, 3.0)
            second = X3Emulator().start()
            t_back = time.monotonic()
            link.symlink_to(second.path)
            if not wait_until(lambda: bool(second.wire), 5.0):
                return Measurement("serial_vanish", None, False, "driver did not reconnect")
            first_frame = second.wire[0]
            lat = first_frame.t - t_back
            motions = second.motions()
            first_motion_is_stop = bool(motions) and not any((motions[0][1].vx, motions[0][1].vy,
                                                              motions[0][1].wz))
            ok = gone and first_motion_is_stop
            return Measurement("serial_vanish", lat, ok,
                               f"failure seen {gone}; first motion frame after return is a stop "
                               f"{first_motion_is_stop} (reconnect {lat:.2f} s)")
        finally:
            stop_feed.set()
            feeder.join()
            drv.close()
            first.close()
            if second is not None:
                second.close()


# ---------------------------------------------------------------------------- UI faults
def fault_ui(kind: str) -> Measurement:
    """ui_exception (5 s key pulse: the fault path must stop it) | ui_blocked (default pulse)."""
    from tui.app import AppOptions, build_backend, make_app

    pulse = 5.0 if kind == "ui_exception" else None
    cfg, hw = _emulated(keyboard_pulse_s=pulse if pulse else Config().teleop.key_pulse_s, wifi="iw")
    result: list[Measurement] = []
    backend = None

    async def scenario() -> None:
        nonlocal backend
        backend = build_backend(cfg)
        app = make_app(backend=backend, options=AppOptions(clock_text=False))
        board = hw.board
        async with app.run_test(size=(120, 40)) as pilot:
            # Keys as the survey screen's drive action gives them (Pilot key round trips take
            # seconds on a loaded machine, longer than a default pulse).
            keyboard, clock = backend.keyboard, backend.clock
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and not driving(board):
                keyboard.press("i", clock.now_ns())
                await asyncio.sleep(0.05)
            for _ in range(6):  # steady driving for a moment
                keyboard.press("i", clock.now_ns())
                await asyncio.sleep(0.05)
            if not driving(board):
                st = backend.session.stats()
                why = f"({st.safety_reason}, {st.estop_reason}, {len(board.wire)} frames)"
                result.append(Measurement(kind, None, False, f"the key never drove the robot {why}",
                                          setup_failed=True))
                return
            if kind == "ui_exception":
                def boom() -> None:
                    raise RuntimeError("injected UI fault")

                t0 = time.monotonic()
                app.call_later(boom)
                await pilot.pause(0.5)
            else:
                keyboard.press("i", clock.now_ns())  # a fresh pulse, then the UI freezes for 2 s
                t0 = time.monotonic()
                time.sleep(2.0)  # blocks the app's event loop (this coroutine runs on it)
            lat = first_stop_after(board, t0, 3.0)
            result.append(Measurement(kind, lat, lat is not None and lat <= BOUND_S))
        app.shutdown()

    try:
        with contextlib.suppress(RuntimeError):
            asyncio.run(scenario())
    finally:
        if backend is not None:
            with contextlib.suppress(Exception):
                backend.session.close()
            devices = backend.session.devices
            for dev in (devices.base, devices.lidar, devices.wifi):  # the owner closes the drivers
                with contextlib.suppress(Exception):
                    getattr(dev, "close", lambda: None)()
        hw.close()
    if not result:
        return Measurement(kind, None, False, "scenario did not run", setup_failed=True)
    return result[0]


# ---------------------------------------------------------------------------- process faults
def fault_process(kind: str, tmp: Path) -> Measurement:
    """sighup | ssh_drop | sigterm | sigint on `wifi-survey drive` in a tmux terminal."""
    if shutil.which("tmux") is None:
        return Measurement(kind, None, False, "tmux not installed", setup_failed=True)
    cfg, hw = _emulated(keyboard_pulse_s=5.0, wifi="iw")
    conf = tmp / f"{kind}.toml"
    conf.write_text(config_overrides_toml(cfg) + '\n[teleop]\nsource = "keyboard"\nkey_pulse_s = 5.0\n'
                    f'\n[survey]\nbag_dir = "{tmp / "bags"}"\n')
    name = f"relG-{kind}-{os.getpid()}"
    env = dict(os.environ, TERM="xterm-256color")
    cmd = f"exec {WIFI_SURVEY} --config {conf} drive --keyboard-only 2>{tmp / (kind + '.err')}"
    board = hw.board
    try:
        subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "120", "-y", "40", cmd],
                       check=True, env=env)
        pid = int(subprocess.run(["tmux", "display", "-p", "-t", name, "#{pane_pid}"], check=True,
                                 capture_output=True, text=True).stdout.strip())
        deadline = time.monotonic() + 60
        while not driving(board) and time.monotonic() < deadline:
            subprocess.run(["tmux", "send-keys", "-t", name, "i"], check=False)
            wait_until(lambda: driving(board), 0.5)
        if not driving(board):
            return Measurement(kind, None, False, "the TUI never drove the robot", setup_failed=True)
        time.sleep(0.3)
        t0 = time.monotonic()
        if kind == "ssh_drop":
            subprocess.run(["tmux", "kill-session", "-t", name], check=False)
        else:
            os.kill(pid, {"sighup": signal.SIGHUP, "sigterm": signal.SIGTERM, "sigint": signal.SIGINT}[kind])
        lat = first_stop_after(board, t0, 3.0)
        exited = wait_until(lambda: not _alive(pid), 30.0, step=0.05)
        exit_s = time.monotonic() - t0
        time.sleep(0.2)
        last_is_stop = board.last_frame() == STOP
        stayed = lat is not None and not moved_after(board, t0 + lat)
        gone = f"process gone after {exit_s:.1f} s" if exited else "process still running after 30 s"
        return Measurement(kind, lat, lat is not None and lat <= BOUND_S and stayed and last_is_stop
                           and exited, f"{gone}, last frame is a stop {last_is_stop}")
    finally:
        subprocess.run(["tmux", "kill-session", "-t", name], check=False, capture_output=True)
        hw.close()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not reaped by tmux yet) counts as gone.
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    return False


PROCESS_FAULTS = ("sighup", "ssh_drop", "sigterm", "sigint")
PAD_FAULTS = ("pad_unplug", "pad_out_of_range", "pad_frozen", "pad_frozen_full_stick",
              "control_loop_hang", "estop")
UI_FAULTS = ("ui_exception", "ui_blocked")
ALL_FAULTS = (*PAD_FAULTS, *UI_FAULTS, "serial_vanish", *PROCESS_FAULTS)


def measure(fault: str, tmp: Path) -> Measurement:
    """Inject one fault and measure it."""
    if fault in PROCESS_FAULTS:
        return fault_process(fault, tmp)
    if fault in UI_FAULTS:
        return fault_ui(fault)
    if fault == "serial_vanish":
        return fault_serial_vanish()
    return fault_pad(fault)


def run_trials(names: list[str], trials: int, measure_one: Callable[[str, Path], Measurement]
               ) -> dict[str, list[Measurement]]:
    """`trials` measurements of each name (a rig that failed to start is retried twice), each
    printed to stderr as it comes."""
    table: dict[str, list[Measurement]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            for i in range(trials):
                for _attempt in range(3):  # a loaded machine may fail to start the rig: retry
                    m = measure_one(name, Path(tmp))
                    if not m.setup_failed:
                        break
                    print(f"  {name:18s} trial {i + 1}: setup failed ({m.note}), retrying", file=sys.stderr)
                table.setdefault(name, []).append(m)
                lat = "none" if m.latency_s is None else f"{m.latency_s * 1000:.0f} ms"
                print(f"  {name:18s} trial {i + 1}: {lat:>8s} {'ok' if m.ok else 'FAIL'} {m.note}",
                      file=sys.stderr, flush=True)
    return table


def summary(ms: list[Measurement]) -> dict:
    """Trials, median and worst latency (inf when one trial had no stop), all ok, the notes."""
    lats = [m.latency_s for m in ms if m.latency_s is not None]
    return {"trials": len(ms), "median_s": statistics.median(lats) if lats else float("nan"),
            "worst_s": max(lats) if len(lats) == len(ms) else float("inf"), "ok": all(m.ok for m in ms),
            "notes": sorted({m.note for m in ms if m.note})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--faults", default=",".join(ALL_FAULTS))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    faults = [f for f in args.faults.split(",") if f]
    unknown = set(faults) - set(ALL_FAULTS)
    if unknown:
        ap.error(f"unknown faults: {', '.join(sorted(unknown))}")
    table = run_trials(faults, args.trials, measure)
    print(f"{'fault':18s} {'trials':>6s} {'median':>9s} {'worst':>9s}  within {BOUND_S} s")
    out = {fault: summary(ms) for fault, ms in table.items()}
    for fault, r in out.items():
        print(f"{fault:18s} {r['trials']:6d} {r['median_s'] * 1000:7.0f}ms {r['worst_s'] * 1000:7.0f}ms  "
              f"{'yes' if r['ok'] else 'NO'}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
