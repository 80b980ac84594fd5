"""CLI start-up cost (issue 11 item 13): CPU seconds of `wifi-survey --help`, every verb's `--help`
and `doctor`, against `python -c pass` measured in the same run; and `drive`'s first frame.

    .venv/bin/python benchmarks/cli_startup.py [--repeat 5] [--no-drive]

Each command runs `--repeat` times in a child process; the table shows the median CPU seconds
(user + system, from the kernel's accounting of the finished child), the ratio to the baseline and
the median wall time. `doctor` checks this machine (no robot: some checks fail; its exit status is
ignored). The target is under 0.5 s CPU for each.

`drive` runs in a pseudo-terminal (80x24, the simulator, a fresh config directory) as an operator
starts it; the first frame is the first time the screen holds the status panel (its title and
its "scans" row).
Reported: wall seconds from the spawn to that frame and the child's CPU seconds at that moment
(/proc/PID/stat), then the app is quit with ctrl+q.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import pty
import re
import select
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VERBS = ("drive", "simulate", "export", "train", "evaluate", "import", "slam", "heatmap", "demo",
         "locate", "doctor", "recover")
TARGET_CPU_S = 0.5
ANSI = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\x1b[()][A-Z0-9]|\x1b[=>]")


def cpu_of(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(CPU s, wall s) of one run of argv to completion."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, env=env, cwd=ROOT)
    _pid, _status, usage = os.wait4(proc.pid, 0)
    proc.returncode = 0  # reaped above
    return usage.ru_utime + usage.ru_stime, time.perf_counter() - start


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def drive_first_frame(env: dict[str, str], timeout_s: float = 120.0) -> tuple[float, float]:
    """(wall s, CPU s) from spawning `wifi-survey drive --sim` in a pty to its first full screen."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: the CLI on the pty (80x24)
        os.execve(sys.executable, [sys.executable, "-m", "tui.cli", "drive", "--sim", "--keyboard-only"], env)
    start = time.perf_counter()
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    seen = b""
    wall = cpu = float("nan")
    try:
        while time.perf_counter() - start < timeout_s:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if not ready:
                continue
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                break
            seen += chunk
            text = ANSI.sub(b"", seen)
            if b"status" in text and b"scans" in text:  # the status panel is drawn: the screen is up
                wall, cpu = time.perf_counter() - start, _proc_cpu_s(pid)
                break
        os.write(fd, b"\x11")  # ctrl+q: not recording, so it quits at once
        deadline = time.perf_counter() + 20
        while time.perf_counter() < deadline:
            done, _status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            with contextlib.suppress(OSError):
                if select.select([fd], [], [], 0.1)[0]:
                    os.read(fd, 65536)
        else:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
    finally:
        os.close(fd)
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-drive", action="store_true", help="skip the first-frame measurement")
    args = ap.parse_args(argv)
    home = Path(tempfile.mkdtemp(prefix="cli-startup-"))
    env = {**os.environ, "XDG_CONFIG_HOME": str(home / "config"), "XDG_CACHE_HOME": str(home / "cache"),
           "TERM": "xterm-256color", "COLUMNS": "80", "LINES": "24"}
    env.setdefault("PYTHONPATH", str(ROOT))
    cli = [sys.executable, "-m", "tui.cli"]
    commands = [("python -c pass (baseline)", [sys.executable, "-c", "pass"]),
                ("wifi-survey --help", [*cli, "--help"])]
    commands += [(f"wifi-survey {v} --help", [*cli, v, "--help"]) for v in VERBS]
    commands.append(("wifi-survey doctor", [*cli, "doctor"]))
    rows = []
    try:
        for name, command in commands:
            runs = [cpu_of(command, env) for _ in range(args.repeat)]
            rows.append((name, statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)))
        base = rows[0][1]
        width = max(len(r[0]) for r in rows)
        print(f"{'command':{width}s}  CPU s  × baseline  wall s  (median of {args.repeat}; target < "
              f"{TARGET_CPU_S} s CPU)")
        worst = 0.0
        for name, cpu, wall in rows:
            flag = "" if cpu < TARGET_CPU_S else "  OVER"
            print(f"{name:{width}s}  {cpu:5.3f}  {cpu / base:9.1f}  {wall:6.3f}{flag}")
            worst = max(worst, cpu if name != rows[0][0] else 0.0)
        if not args.no_drive:
            frames = [drive_first_frame(env) for _ in range(max(1, min(3, args.repeat)))]
            wall = statistics.median(f[0] for f in frames)
            cpu = statistics.median(f[1] for f in frames)
            print(f"\nwifi-survey drive --sim (80x24 pty): first frame after {wall:.2f} s wall, "
                  f"{cpu:.2f} s CPU (median of {len(frames)}; baseline python {base:.3f} s CPU)")
        return 0 if worst < TARGET_CPU_S else 1
    finally:
        shutil.rmtree(home, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
