"""Speed of `wifi-survey simulate` (the headless survey, live LiDAR pose) and where the time goes.

Runs `robot.runner.headless_survey` — what `simulate` runs: the simulator at full sensor rates
(board 4 × 25 Hz, lidar 10 Hz × 3200 beams, WiFi ≈ 1 Hz, ground truth 100 Hz), the session, the
autopilot, every topic recorded — and times its parts in CPU seconds of the main thread
(`time.thread_time`), so the table means the same on a busy machine. The bag writer's thread is the
process CPU minus the main thread's. The live ATE (/survey/pose against /sim/ground_truth, read
back from the bag) closes the report: a speed-up must not make it worse.

    OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.sim_speed [--duration 60]
        [--seed 1] [--storage sqlite3|mcap] [--before c2b4348] [--json]

`--before REF` first runs this same script in an export of commit REF (`git archive`, this file
copied in) in a child process, then the current tree, back to back, and prints both columns and
their ratio. `--json` prints the numbers as one JSON object (what `--before` reads).
Measured numbers: docs/sim-speed.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as on the robot (before numpy loads)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

CALLBACKS = {
    "_on_board": "board callbacks (odometry; /odom /tf /survey/pose /imu /battery)",
    "_on_ground_truth": "ground-truth callbacks (/sim/ground_truth, drift)",
    "_on_scan": "WiFi callbacks (/wifi/scan, live aggregates)",
    "_on_lidar": "lidar callbacks (/scan, estimator, /tf map→odom)",
}


def measure(duration: float, seed: int, storage: str) -> dict[str, Any]:
    """One headless survey, instrumented; CPU seconds per part, the live ATE, the counts."""
    import robot.runner as runner
    from pipeline import bagread
    from pipeline.slam.ate import ate
    from robot.config import Config, replace_section

    spent: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    box: dict[str, Any] = {}

    def timed(name: str, fn):  # CPU time of the calling (main) thread
        def wrapper(*a, **k):
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.thread_time() - t
                calls[name] += 1
        return wrapper

    build = runner.build_session

    def instrumented_build(*a, **k):
        parts = build(*a, **k)
        session, sim = parts.session, parts.sim
        for name in CALLBACKS:
            setattr(session, name, timed(name, getattr(session, name)))
        session._record = timed("serialize", session._record)  # message building + serialization
        session.control_tick = timed("control_tick", session.control_tick)
        set_teleop = session.set_teleop

        def set_pilot(source):
            if source is not None:
                source.poll = timed("autopilot", source.poll)
            return set_teleop(source)

        session.set_teleop = set_pilot
        sim.advance_to = timed("advance_to", sim.advance_to)
        estimator = session.estimator
        if hasattr(estimator, "update_scan"):
            estimator.update_scan = timed("estimator", estimator.update_scan)
        box["estimator"] = estimator
        return parts

    runner.build_session = instrumented_build
    config = replace_section(replace_section(Config(), "sim", seed=seed), "survey", storage=storage)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "bag"
            cpu0, main0 = time.process_time(), time.thread_time()
            result = runner.headless_survey(config, duration, out)
            cpu, main_cpu = time.process_time() - cpu0, time.thread_time() - main0
            with bagread.open_bag(out) as bag:
                live = ate(bagread.read_trajectory(bag, "survey"), bagread.read_ground_truth(bag))
    finally:
        runner.build_session = build
    callbacks = sum(spent[n] for n in CALLBACKS)
    est = box.get("estimator")
    parts = {
        "physics": spent["advance_to"] - callbacks,
        **{name: spent[name] for name in CALLBACKS},
        "estimator": spent["estimator"],
        "control_tick": spent["control_tick"],
        "autopilot": spent["autopilot"],
        "serialize": spent["serialize"],
        "main_rest": main_cpu - spent["advance_to"] - spent["control_tick"],
        "threads": max(0.0, cpu - main_cpu),
    }
    return {
        "duration": duration, "seed": seed, "storage": storage, "cpu": cpu, "wall": result.wall_s,
        "parts": parts, "calls": dict(calls), "messages": sum(result.messages.values()),
        "per_topic": result.messages, "bag_mb": result.bag_bytes / 1e6,
        "matched": getattr(est, "scans", None), "skipped": getattr(est, "skipped_scans", 0),
        "ate_rmse_cm": live.rmse * 100, "ate_max_cm": live.max * 100, "yaw_rmse_deg": live.yaw_rmse_deg,
        "collisions": result.collisions, "distance_m": result.distance_m,
    }


ROWS = [
    ("physics", "simulator physics + sensor synthesis (lidar, WiFi, board)"),
    ("_on_board", CALLBACKS["_on_board"]),
    ("_on_ground_truth", CALLBACKS["_on_ground_truth"]),
    ("_on_scan", CALLBACKS["_on_scan"]),
    ("_on_lidar", CALLBACKS["_on_lidar"]),
    ("estimator", "  of which the pose estimator (update_scan)"),
    ("control_tick", "control tick (autopilot + safety + /cmd_vel)"),
    ("autopilot", "  of which the autopilot"),
    ("serialize", "  message building + serialization (inside the above)"),
    ("main_rest", "rest of the main thread (set-up, coverage per tick, close)"),
    ("threads", "bag writer thread (process CPU − main thread)"),
]


def report(runs: list[tuple[str, dict[str, Any]]]) -> None:
    """Print one column per run (and the ratio of the first to the last when there are two)."""
    first = runs[0][1]
    print(f"headless survey (`simulate`): {first['duration']:.0f} s simulated, seed {first['seed']}, "
          f"{first['storage']}, live LiDAR pose; CPU seconds")
    head = f"{'':<62}" + "".join(f"{name:>18}" for name, _ in runs) + ("   ratio" if len(runs) == 2 else "")
    print(head)

    def row(label: str, values: list[str], ratio: str = "") -> None:
        print(f"{label:<62}" + "".join(f"{v:>18}" for v in values) + (f"{ratio:>8}" if ratio else ""))

    def ratio(a: float, b: float) -> str:
        return f"{a / b:.2f}×" if len(runs) == 2 and b > 0 else ""

    cpus = [r["cpu"] for _, r in runs]
    per = [c / r["duration"] for c, (_, r) in zip(cpus, runs, strict=True)]
    row("CPU s per simulated s", [f"{p:.3f}" for p in per], ratio(per[0], per[-1]))
    row("× real time (CPU)", [f"{1 / p:.1f}×" for p in per])
    row("CPU s (process)", [f"{c:.2f}" for c in cpus])
    row("wall s (loaded machine: for reference)", [f"{r['wall']:.1f}" for _, r in runs])
    for key, label in ROWS:
        vals = [r["parts"][key] for _, r in runs]
        row(label, [f"{v:6.2f} {100 * v / c:4.1f}%" for v, c in zip(vals, cpus, strict=True)],
            ratio(vals[0], vals[-1]))
    row("scans matched / predicted by the motion filter",
        [f"{r['matched']} / {r['skipped']}" for _, r in runs])
    row("live ATE RMSE / max (cm)", [f"{r['ate_rmse_cm']:.2f} / {r['ate_max_cm']:.2f}" for _, r in runs])
    row("live yaw RMSE (°)", [f"{r['yaw_rmse_deg']:.3f}" for _, r in runs])
    row("messages recorded (bag MB)", [f"{r['messages']} ({r['bag_mb']:.1f})" for _, r in runs])
    topics = [r["per_topic"] for _, r in runs]
    if len(runs) == 2 and topics[0] != topics[1]:
        print("messages per topic differ:", topics)


def run_before(ref: str, args: argparse.Namespace) -> dict[str, Any]:
    """This script in an export of commit `ref`, in a child process (its JSON)."""
    here = Path(__file__).resolve()
    repo = here.parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(repo), "archive", ref], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        shutil.copy(here, Path(tmp) / "benchmarks" / "sim_speed.py")
        env = dict(os.environ, PYTHONPATH=tmp)
        out = subprocess.run(
            [sys.executable, "-m", "benchmarks.sim_speed", "--duration", str(args.duration), "--seed",
             str(args.seed), "--storage", args.storage, "--json"],
            cwd=tmp, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    ap.add_argument("--before", metavar="REF", help="also run the tree of this commit first (e.g. c2b4348)")
    ap.add_argument("--json", action="store_true", help="print the numbers as one JSON object")
    args = ap.parse_args()
    runs = []
    if args.before:
        runs.append((args.before, run_before(args.before, args)))
    now = measure(args.duration, args.seed, args.storage)
    if args.json:
        print(json.dumps(now))
        return
    runs.append(("this tree", now))
    report(runs)


if __name__ == "__main__":
    main()
