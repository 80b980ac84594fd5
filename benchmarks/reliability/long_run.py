"""Long simulated survey at full sensor rates: memory, bag growth and dropped messages.

Runs the autopilot survey (what `wifi-survey simulate` runs: board reports, 10 Hz lidar with
~3200 beams, 1 Hz WiFi, ground truth, 20 Hz commands, every topic recorded) for `--duration`
simulated seconds as fast as the CPU allows, sampling every `--sample` simulated seconds:
RSS (from /proc/self/status), bag bytes, recorder backlog. At the end the bag is re-read with
rosbags and every topic's count is compared with what the session enqueued (no message dropped).

    /work/venv/bin/python -m benchmarks.reliability.long_run [--duration 7200] [--storage sqlite3]
        [--seed 1] [--out DIR] [--json FILE]

Prints peak RSS, RSS growth per simulated hour (least squares over the second half, after the
warm-up), bag MB per hour, and enqueued vs written vs read-back per topic.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.core.recorder import bag_size
from robot.factory import build_session
from robot.features.autopilot import Autopilot
from robot.runner import run_fast


def rss_bytes() -> int:
    """Resident set size of this process now (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def growth_per_hour(t_s: list[float], values: list[float]) -> float:
    """Least-squares slope (per hour) over the second half of the samples (after warm-up)."""
    n = len(t_s)
    if n < 4:
        return float("nan")
    t = np.asarray(t_s[n // 2:]) / 3600.0
    v = np.asarray(values[n // 2:], dtype=float)
    return float(np.polyfit(t, v, 1)[0])


def long_run(duration_s: float, storage: str, seed: int, out: Path, sample_s: float = 60.0) -> dict[str, Any]:
    """Run the survey and return the measurements (see the module docstring)."""
    config = replace_section(Config(), "survey", storage=storage)
    config = replace_section(config, "sim", seed=seed)
    parts = build_session(config, SimClock())
    session, sim = parts.session, parts.sim
    samples: list[dict[str, float]] = []
    wall0 = time.perf_counter()
    try:
        session.start()
        session.set_teleop(Autopilot.for_session(session))
        session.start_recording(out)
        rec = session.recorder
        t = 0.0
        while t < duration_s:
            step = min(sample_s, duration_s - t)
            run_fast(sim, session, step)
            t += step
            samples.append({
                "sim_s": t, "wall_s": time.perf_counter() - wall0, "rss": rss_bytes(),
                "bag_bytes": bag_size(out), "backlog": rec.backlog(),
            })
            last = samples[-1]
            print(f"  sim {t:7.0f} s  wall {last['wall_s']:7.1f} s  RSS {last['rss'] / 1e6:6.1f} MB"
                  f"  bag {last['bag_bytes'] / 1e6:7.1f} MB  backlog {last['backlog']}",
                  file=sys.stderr, flush=True)
        session.stop_recording()
        counts = rec.counts()
    finally:
        parts.close()
    wall = time.perf_counter() - wall0
    from rosbags.rosbag2 import Reader

    with Reader(out) as reader:
        read_back = {c.topic: c.msgcount for c in reader.connections}
        # Every message really is there, not only the metadata's count.
        iterated = sum(1 for _ in reader.messages())
    ts = [s["sim_s"] for s in samples]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    topics = sorted(t for t in counts.enqueued if counts.enqueued[t])
    return {
        "duration_s": duration_s, "storage": storage, "seed": seed, "wall_s": wall,
        "speedup": duration_s / wall,
        "peak_rss_mb": peak / 1e6,
        "rss_start_mb": samples[0]["rss"] / 1e6, "rss_end_mb": samples[-1]["rss"] / 1e6,
        "rss_growth_mb_per_h": growth_per_hour(ts, [s["rss"] / 1e6 for s in samples]),
        "bag_mb": samples[-1]["bag_bytes"] / 1e6,
        "bag_mb_per_h": bag_size(out) / 1e6 / (duration_s / 3600.0),
        "max_backlog": max(s["backlog"] for s in samples),
        "enqueued": {t: counts.enqueued[t] for t in topics},
        "written": {t: counts.written[t] for t in topics},
        "read_back": {t: read_back.get(t, 0) for t in topics},
        "iterated": iterated,
        "dropped": sum(counts.enqueued.values()) - sum(read_back.values()),
        "samples": samples,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=7200.0, help="simulated seconds (default 2 h)")
    ap.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sample", type=float, default=60.0, help="simulated seconds between samples")
    ap.add_argument("--out", type=Path, default=None, help="bag directory (default: a temporary one)")
    ap.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "long"
        r = long_run(args.duration, args.storage, args.seed, out, args.sample)
    print(f"long run: {r['duration_s'] / 3600:.2f} h simulated in {r['wall_s'] / 60:.1f} min "
          f"({r['speedup']:.1f}x real time), storage {r['storage']}, seed {r['seed']}")
    print(f"  peak RSS {r['peak_rss_mb']:.0f} MB; RSS {r['rss_start_mb']:.0f} MB after the first sample → "
          f"{r['rss_end_mb']:.0f} MB at the end; growth {r['rss_growth_mb_per_h']:+.1f} MB/h (second half)")
    print(f"  bag {r['bag_mb']:.0f} MB ({r['bag_mb_per_h']:.0f} MB per hour); max writer backlog "
          f"{r['max_backlog']} messages")
    print(f"  messages: {sum(r['enqueued'].values())} enqueued, {sum(r['written'].values())} written, "
          f"{sum(r['read_back'].values())} read back ({r['iterated']} iterated); dropped {r['dropped']}")
    for t in r["enqueued"]:
        print(f"    {t:20s} {r['enqueued'][t]:9d} {r['written'][t]:9d} {r['read_back'][t]:9d}")
    if args.json:
        args.json.write_text(json.dumps(r, indent=1))
    sys.exit(0 if r["dropped"] == 0 else 1)


if __name__ == "__main__":
    main()
