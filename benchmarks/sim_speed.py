"""Speed of the full headless survey (what `wifi-survey simulate` runs) and where the time goes.

Full sensor rates: board reports 4 × 25 Hz, lidar 10 Hz (~3200 beams), WiFi 1 Hz, ground truth,
commands at 20 Hz, every topic recorded. Prints the speed-up over real time (wall and CPU) and a
per-stage table: simulator physics + sensor synthesis, the session's device callbacks
(odometry, message building), the control tick (autopilot + safety), message serialization, and
the bag writer thread — in CPU seconds, so the table means the same on a busy machine.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.sim_speed [--duration 320] [--seed 1]
        [--storage sqlite3|mcap]

The pose estimator is the configured one (the default "auto" = the live lidar scan matcher in the
simulator); its own CPU per scan is a row of the table, and the ATE of the live pose
(/survey/pose) against /sim/ground_truth closes the report: a speed-up must leave it unchanged.

Measured 2026-12-18 (office, seed 1, CPU seconds of this process, old tree 798a99a and new
back to back on the same loaded 2-core machine; details in docs/slam.md, "Speed of the live
matcher and of `simulate`"):

| run | CPU s / sim s | × real time (CPU) | estimator ms/scan (share) | live ATE RMSE / max |
|---|---|---|---|---|
| `--duration 60`, before | 0.211 | 4.7× | 13.07 (62 %) | 0.35 / 0.90 cm |
| `--duration 60`, after | 0.142 | 7.1× | 6.59 (46 %) | 0.35 / 0.85 cm |
| `--duration 320`, before | 0.218 | 4.6× | 14.31 (66 %) | 0.51 / 1.48 cm |
| `--duration 320`, after | 0.144 | 7.0× | 7.24 (50 %) | 0.67 / 1.77 cm |

(The issue's target, 20×, is not reached: the rest of the run alone is ≈ 14×, see docs/slam.md.)
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as on the robot (before numpy loads)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from pipeline import bagread
from pipeline.slam.ate import ate
from robot.autopilot import Autopilot
from robot.clock import SimClock
from robot.config import Config, replace_section
from robot.factory import build_session
from robot.recorder import bag_size
from robot.runner import run_fast

STAGES = {
    "_on_board": "board callbacks (odometry, /odom /tf /survey/pose /imu /battery)",
    "_on_scan": "WiFi callbacks (/wifi/scan, live aggregates)",
    "_on_lidar": "lidar callbacks (/scan, estimator, /tf map→odom)",
    "_on_ground_truth": "ground-truth callbacks (/sim/ground_truth, drift)",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=320.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    args = ap.parse_args()
    config = replace_section(replace_section(Config(), "sim", seed=args.seed), "survey", storage=args.storage)

    spent: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)

    def timed(name: str, fn):  # CPU time of the calling (main) thread: independent of other load
        def wrapper(*a, **k):
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.thread_time() - t
                calls[name] += 1
        return wrapper

    try:
        with tempfile.TemporaryDirectory() as tmp:
            parts = build_session(config, SimClock())
            session, sim = parts.session, parts.sim
            for name in STAGES:
                setattr(session, name, timed(name, getattr(session, name)))
            for name in ("_record", "_record_cdr"):  # message building + serialization + queueing
                if hasattr(session, name):
                    setattr(session, name, timed("serialize", getattr(session, name)))
            session.start()
            pilot = Autopilot.for_session(session)
            pilot.poll = timed("autopilot", pilot.poll)  # type: ignore[method-assign]
            session.set_teleop(pilot)
            session.control_tick = timed("control_tick", session.control_tick)  # type: ignore[method-assign]
            sim.advance_to = timed("advance_to", sim.advance_to)  # type: ignore[method-assign]
            estimator = session.estimator
            if hasattr(estimator, "update_scan"):
                estimator.update_scan = timed("estimator", estimator.update_scan)
            out = Path(tmp) / "bag"
            wall0, cpu0, main0 = time.perf_counter(), time.process_time(), time.thread_time()
            session.start_recording(out)
            run_fast(sim, session, args.duration)
            main_cpu = time.thread_time() - main0
            recorder = session.recorder
            session.close()
            wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
            counts = session.stats()
            written = recorder.counts().total_written if recorder is not None else 0
            size = bag_size(out)
            parts.close()
            with bagread.open_bag(out) as bag:
                live = ate(bagread.read_trajectory(bag, "survey"), bagread.read_ground_truth(bag))
    finally:
        pass

    callbacks = sum(spent[n] for n in STAGES)
    rows = [
        ("simulator physics + sensor synthesis", spent["advance_to"] - callbacks, calls["advance_to"]),
        *((label, spent[name], calls[name]) for name, label in STAGES.items() if name != "_on_lidar"),
        (STAGES["_on_lidar"], spent["_on_lidar"], calls["_on_lidar"]),
        ("  of which the pose estimator (update_scan)", spent["estimator"], calls["estimator"]),
        ("control tick (autopilot + safety + /cmd_vel)", spent["control_tick"], calls["control_tick"]),
        ("  of which autopilot", spent["autopilot"], calls["autopilot"]),
        ("  message serialization (inside the above)", spent["serialize"], calls["serialize"]),
        ("bag writer thread (CPU, other threads)", max(0.0, cpu - main_cpu), 0),
    ]
    print(f"headless survey: {args.duration:.0f} s simulated, seed {args.seed}, {args.storage}, "
          f"{counts.scans_total} scans, {written} messages, {size / 1e6:.1f} MB")
    print(f"wall {wall:.2f} s → {args.duration / wall:.1f}× real time;  CPU {cpu:.2f} s → "
          f"{args.duration / cpu:.1f}× (CPU-bound speed-up, unaffected by other load)")
    print()
    print(f"{'stage (CPU seconds)':<66} {'CPU s':>7} {'% CPU':>6} {'calls':>7} {'µs/call':>8}")
    for label, secs, n in rows:
        per = f"{secs / n * 1e6:8.1f}" if n else f"{'':>8}"
        print(f"{label:<66} {secs:7.2f} {100 * secs / cpu:5.1f}% {n:7d} {per}")
    print()
    print(f"CPU per simulated second {cpu / args.duration:.3f} s; live pose (/survey/pose) ATE RMSE "
          f"{live.rmse * 100:.2f} cm, max {live.max * 100:.2f} cm, yaw {live.yaw_rmse_deg:.2f}°")


if __name__ == "__main__":
    main()
