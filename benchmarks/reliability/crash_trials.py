"""Crash-safe recording: SIGKILL a recording survey at random moments, recover, count what survived.

Each trial starts a child process that runs a full simulated survey session (autopilot, every
sensor at its real rate, every topic recorded through `robot.core.recorder.BagRecorder`) either in
real time (`RealtimeRunner`, as under the TUI) or as fast as the CPU allows (`run_fast`, as
`wifi-survey simulate`). The child journals every message it hands to the recorder — topic,
stamp, wall time of the hand-off, CRC-32 of the bytes — with unbuffered appends (the kernel
keeps them across a SIGKILL). At a random moment the parent sends SIGKILL, then runs
`wifi-survey recover BAG` and checks the bag with three readers:

* rosbags (`rosbags.rosbag2.Reader`, what the pipeline uses),
* an independent one: the `.db3` tables through Python's `sqlite3`, or the `.mcap` through the
  `mcap` package's `StreamReader` (record by record, no summary needed),

requiring every message handed to the recorder more than `WINDOW_S` (1 s) before the kill to be
present with identical bytes, and nothing that was never written. The independent reader also
reads the crashed files *before* recovery (a copy of the `.db3`; the `.mcap.crashed` original),
so `recover` cannot have invented anything.

    /work/venv/bin/python -m benchmarks.reliability.crash_trials [--trials 20] [--seed 0]
        [--min-s 1.5] [--max-s 6]

Prints one line per trial and a summary (messages lost beyond the 1 s window must be 0).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WINDOW_S = 1.0  # DESIGN.md: every message stamped more than 1 s before the kill survives
NS = 1_000_000_000

Key = tuple[str, int, int]  # topic, stamp ns, crc32 of the serialized bytes


# ----------------------------------------------------------------------------- the child
def child(bag: str, storage: str, journal: str, mode: str) -> None:
    """Record a simulated survey into `bag` until killed, journaling every hand-off."""
    from robot.config import Config, replace_section
    from robot.core.recorder import BagRecorder
    from robot.factory import build_session
    from robot.features.autopilot import Autopilot
    from robot.runner import RealtimeRunner, run_fast

    fd = os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    original = BagRecorder.write_raw

    def journaled(self: BagRecorder, topic: str, t_ns: int, data: bytes) -> None:
        original(self, topic, t_ns, data)
        os.write(fd, f"{topic}\t{int(t_ns)}\t{time.time_ns()}\t{zlib.crc32(data)}\n".encode())

    BagRecorder.write_raw = journaled  # type: ignore[method-assign]
    config = replace_section(Config(), "survey", storage=storage)
    parts = build_session(config)
    session = parts.session
    session.start()
    session.set_teleop(Autopilot.for_session(session))
    session.start_recording(bag)
    print("recording", flush=True)
    if mode == "realtime":
        RealtimeRunner(session, sim=parts.sim).start()
        while True:
            time.sleep(1.0)
    while True:
        run_fast(parts.sim, session, 1.0)


# ----------------------------------------------------------------------------- readers
def read_journal(path: Path) -> list[tuple[Key, int]]:
    """(key, wall ns of the hand-off) per complete journal line (a torn last line is ignored)."""
    out = []
    for line in path.read_bytes().split(b"\n"):
        parts = line.split(b"\t")
        if len(parts) == 4:
            topic, t, wall, crc = parts
            out.append(((topic.decode(), int(t), int(crc)), int(wall)))
    return out


def read_rosbags(bag: Path) -> list[Key]:
    """Every message through rosbags' Reader (what the pipeline uses)."""
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return [(c.topic, t, zlib.crc32(data)) for c, t, data in reader.messages()]


def read_sqlite(db: Path) -> list[Key]:
    """Every message straight from the .db3 tables (no rosbags)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = conn.execute(
            "SELECT topics.name, messages.timestamp, messages.data FROM messages "
            "JOIN topics ON messages.topic_id = topics.id"
        ).fetchall()
    finally:
        conn.close()
    return [(name, int(t), zlib.crc32(data)) for name, t, data in rows]


def read_mcap_stream(path: Path) -> list[Key]:
    """Every complete message record of an MCAP file with the `mcap` stream reader (no summary
    needed; a torn final record ends the stream)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    out: list[Key] = []
    with path.open("rb") as fh:
        try:
            for rec in StreamReader(fh, emit_chunks=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    out.append((channels[rec.channel_id], rec.log_time, zlib.crc32(rec.data)))
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the crash tore the last record or chunk: everything before it counts
    return out


def read_independent(bag: Path) -> list[Key]:
    """The bag's messages through the non-rosbags reader of its storage."""
    dbs = sorted(bag.glob("*.db3"))
    if dbs:
        return read_sqlite(dbs[0])
    return read_mcap_stream(sorted(bag.glob("*.mcap"))[0])


# ----------------------------------------------------------------------------- one trial
@dataclass
class TrialResult:
    """What one kill-and-recover trial found."""

    storage: str
    mode: str
    kill_after_s: float
    handed: int  # messages handed to the recorder before the kill
    required: int  # of those, handed more than WINDOW_S before the kill
    recovered: int  # messages in the recovered bag (rosbags)
    lost_required: int  # required messages missing from the recovered bag (must be 0)
    independent_ok: bool  # the independent reader sees the same messages as rosbags
    precrash_ok: bool  # the crashed files (before recover) already held every required message
    invented: int  # recovered messages never handed to the recorder (must be 0)
    oldest_lost_age_s: float  # how long before the kill the oldest lost message was handed (<= WINDOW_S)
    recover_rc: int

    @property
    def ok(self) -> bool:
        return (self.lost_required == 0 and self.invented == 0 and self.independent_ok
                and self.precrash_ok and self.recover_rc == 0)


def crash_trial(tmp: Path, storage: str, kill_after_s: float, mode: str = "realtime") -> TrialResult:
    """Run one trial in directory `tmp` (see the module docstring)."""
    bag = tmp / "bag"
    journal = tmp / "journal.tsv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.reliability.crash_trials", "--child", str(bag), storage,
         str(journal), mode],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=env,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        if line != "recording":
            raise RuntimeError(f"child did not start recording: {line!r}")
        time.sleep(kill_after_s)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    handed = read_journal(journal)
    required = {k for k, wall in handed if wall < kill_ns - int(WINDOW_S * NS)}
    handed_keys = {k for k, _ in handed}

    # Before recovery: what the crash left on disk, read by the independent reader alone.
    pre = tmp / "precrash"
    pre.mkdir()
    for f in bag.iterdir():
        shutil.copy2(f, pre / f.name)
    pre_keys = set(read_independent(pre))

    rc = subprocess.run(
        [sys.executable, "-m", "tui.cli", "recover", str(bag)], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=300,
    ).returncode
    got = read_rosbags(bag) if rc == 0 else []
    got_keys = set(got)
    indep = read_independent(bag) if rc == 0 else []
    lost = required - got_keys
    wall_of = {k: wall for k, wall in handed}
    oldest_lost = max(((kill_ns - wall_of[k]) / NS for k in handed_keys - got_keys), default=0.0)
    return TrialResult(
        storage=storage, mode=mode, kill_after_s=kill_after_s, handed=len(handed),
        required=len(required), recovered=len(got), lost_required=len(lost),
        independent_ok=sorted(indep) == sorted(got),
        precrash_ok=required <= pre_keys,
        invented=len(got_keys - handed_keys), oldest_lost_age_s=oldest_lost, recover_rc=rc,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-s", type=float, default=1.5, help="earliest kill after recording starts")
    ap.add_argument("--max-s", type=float, default=6.0, help="latest kill after recording starts")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", nargs=4, metavar=("BAG", "STORAGE", "JOURNAL", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    rng = random.Random(args.seed)
    results: list[TrialResult] = []
    for i in range(args.trials):
        storage = ("sqlite3", "mcap")[i % 2]
        mode = ("realtime", "fast")[(i // 2) % 2]
        when = round(rng.uniform(args.min_s, args.max_s), 3)
        with tempfile.TemporaryDirectory() as tmp:
            r = crash_trial(Path(tmp), storage, when, mode)
        results.append(r)
        print(f"trial {i + 1:2d} {storage:7s} {mode:8s} kill at {when:5.2f} s: handed {r.handed:6d}, "
              f"required {r.required:6d}, recovered {r.recovered:6d}, lost {r.lost_required}, "
              f"invented {r.invented}, oldest lost {r.oldest_lost_age_s:.2f} s, independent "
              f"{'ok' if r.independent_ok else 'MISMATCH'}, "
              f"pre-recover {'ok' if r.precrash_ok else 'MISSING'}"
              f"{'' if r.ok else '  FAIL'}", flush=True)
    bad = [r for r in results if not r.ok]
    lost_window = max(r.oldest_lost_age_s for r in results)
    print(f"{len(results)} trials ({sum(r.storage == 'sqlite3' for r in results)} sqlite3, "
          f"{sum(r.storage == 'mcap' for r in results)} mcap): {sum(r.required for r in results)} messages "
          f"required, {sum(r.lost_required for r in results)} lost, {len(bad)} failed trials; "
          f"the oldest lost message was handed {lost_window:.2f} s before its kill (window {WINDOW_S:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
