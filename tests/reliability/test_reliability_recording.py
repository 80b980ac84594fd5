"""Crash-safe recording: SIGKILL + recover keeps everything older than 1 s; a full disk stops the
recording cleanly while driving stays supervised. The long run: benchmarks/reliability/crash_trials.py."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from benchmarks.reliability.crash_trials import crash_trial, read_rosbags, read_sqlite
from robot.config import Config, replace_section
from robot.factory import build_session
from robot.features.autopilot import Autopilot
from robot.runner import run_fast
from tui.cli import main


def test_sigkill_at_random_moments_then_recover_loses_nothing_older_than_one_second(tmp_path: Path) -> None:
    cases = [("sqlite3", 2.3, "realtime"), ("mcap", 2.6, "fast")]
    dirs = []
    for storage, _, _ in cases:
        d = tmp_path / storage
        d.mkdir()
        dirs.append(d)
    with ThreadPoolExecutor(len(cases)) as pool:
        results = list(pool.map(lambda a: crash_trial(a[0], *a[1]), zip(dirs, cases, strict=True)))
    for r in results:
        assert r.recover_rc == 0
        assert r.required > 50, r  # the trial really recorded for more than a second
        assert r.lost_required == 0, r
        assert r.invented == 0 and r.independent_ok and r.precrash_ok, r
        assert r.oldest_lost_age_s <= 1.0


def _session(storage: str, events: list):
    config = replace_section(Config(), "survey", storage=storage)
    parts = build_session(config, on_event=events.append)
    s = parts.session
    s.start()
    s.set_teleop(Autopilot.for_session(s))
    return parts, s


def test_a_failed_writer_stops_the_recording_with_one_clear_event_and_driving_goes_on(tmp_path: Path) -> None:
    events: list = []
    parts, s = _session("sqlite3", events)
    try:
        s.start_recording(tmp_path / "bag")
        run_fast(parts.sim, s, 2.0)
        rec = s.recorder
        rec._error = OSError(errno.ENOSPC, "No space left on device")  # what the writer thread stores
        rec.write_raw("/cmd_vel", 0, b"x")  # callbacks before the session notices: dropped, never raised
        assert rec.counts().rejected == 1
        s.control_tick()
        assert not s.recording and s.stats().recorder_backlog == 0
        msgs = [e.text for e in events if e.level == "error" and e.kind == "recording"]
        assert len(msgs) == 1 and "disk full" in msgs[0] and "wifi-survey recover" in msgs[0]
        run_fast(parts.sim, s, 1.0)  # the control loop still drives and supervises
        st = s.stats()
        assert st.safety_reason == "ok" and abs(st.last_cmd.vx) + abs(st.last_cmd.wz) > 0
        assert s.stop_recording() is None
    finally:
        parts.close()


@pytest.fixture
def tiny_fs(tmp_path: Path):
    """A 1 MiB tmpfs (needs root); skipped elsewhere."""
    d = tmp_path / f"tiny-{uuid.uuid4().hex[:6]}"
    d.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tiny tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)], capture_output=True)
    if r.returncode:
        pytest.skip(f"cannot mount tmpfs: {r.stderr.decode().strip()}")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_disk_full_while_recording(tiny_fs: Path, tmp_path: Path, storage: str, capsys) -> None:
    events: list = []
    parts, s = _session(storage, events)
    bag = tiny_fs / "bag"
    try:
        s.start_recording(bag)
        # At about twice real time (the recorder commits every 0.5 s of wall time, as on the robot).
        for _ in range(600):
            run_fast(parts.sim, s, 0.1)
            time.sleep(0.05)
            if not s.recording:
                break
        assert not s.recording, "1 MiB should fill within 60 simulated seconds"
        errors = [e.text for e in events if e.level == "error"]
        assert len(errors) == 1 and errors[0].startswith("recording stopped: disk full"), errors
        run_fast(parts.sim, s, 1.0)
        st = s.stats()
        assert st.safety_reason == "ok" and not st.estop_latched  # still driving under supervision
    finally:
        parts.close()
    # Recover on the full disk: one clear line, exit 2, the original untouched.
    before = {p.name: p.stat().st_size for p in bag.iterdir()}
    rc = main(["recover", str(bag)])
    err = capsys.readouterr().err
    if rc != 0:
        assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert {p.name for p in bag.iterdir()} >= set(before)
    # What was committed is readable: copied off the full disk, recovered, read by rosbags.
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)
    assert main(["recover", str(copy)]) == 0
    got = read_rosbags(copy)
    assert len(got) > 100
    if storage == "sqlite3":
        assert sorted(read_sqlite(next(copy.glob("*.db3")))) == sorted(got)


FSYNC_WRITER = """
import sys, time
from robot.core import rosmsg
from robot.devices import Twist
from robot.core.recorder import BagRecorder
rec = BagRecorder(sys.argv[1], storage=sys.argv[2]).open()
t_end = time.monotonic() + 2.0
i = 0
while time.monotonic() < t_end:
    rec.write("/cmd_vel", time.time_ns(), rosmsg.twist(Twist(float(i), 0.0, 0.0)))
    i += 1
    time.sleep(0.005)
rec.close()
"""


@pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_power_cut_policy_fsyncs_the_data_every_commit_period(tmp_path: Path, storage: str) -> None:
    """What survives a power cut is what was fsynced: the data file (sqlite3: its WAL) at least
    once per 0.5 s commit period, and the bag directory's entries."""
    import sys

    bag = tmp_path / "bag"
    trace = tmp_path / "trace.txt"
    root = Path(__file__).resolve().parents[2]
    subprocess.run(["strace", "-f", "-qq", "-y", "-e", "trace=fsync,fdatasync", "-o", str(trace),
                    sys.executable, "-c", FSYNC_WRITER, str(bag), storage], check=True, cwd=root,
                   timeout=120)
    calls = [ln for ln in trace.read_text().splitlines() if "fsync(" in ln or "fdatasync(" in ln]
    data = "bag.db3-wal" if storage == "sqlite3" else "bag.mcap"
    on_data = [ln for ln in calls if f"/bag/{data}>" in ln]
    assert len(on_data) >= 4, calls  # 2 s of recording at one durable commit per 0.5 s
    assert any(ln.rstrip().endswith("= 0") and f"{bag}>" in ln for ln in calls)  # the directory itself
