"""Label smear per row with the scan-aware speed governor on vs off (same world, seed, duration).

Each case runs `robot.runner.headless_survey` (the autopilot survey of the simulator) into a bag,
exports it (`pipeline.export.export_bag`, interp, the survey's own pose) and reads the rows
sidecar's `smear_m` (the distance the pose track travelled during each row's dwell) and
survey.json's `label_smear`. Cases: the default config (3 channels, 0.2 m/s) and a long-dwell one
(all 13 2.4 GHz channels, ≈ 1.6 s per scan, autopilot at 0.5 m/s), each with the governor off and on.

    .venv/bin/python -m benchmarks.governor_smear [--duration 120] [--seed 1] [--world PATH]

Prints one table row per case: scans, mean dwell, mean and p95 smear (m and cells), the time
the survey took (simulated), CPU seconds.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from pipeline.export import export_bag, sidecar_paths
from robot.config import Config, replace_section
from robot.runner import headless_survey

ALL_24GHZ = tuple(2412 + 5 * k for k in range(13))


def cases() -> list[tuple[str, Config]]:
    base = replace_section(Config(), "lidar", pose_estimator="odom")  # the scan matcher is not the subject
    long_dwell = replace_section(replace_section(base, "wifi", frequencies_mhz=ALL_24GHZ), "survey",
                                 survey_speed=0.5)
    out = []
    for name, cfg in (("default (3 ch, 0.2 m/s)", base), ("long dwell (13 ch, 0.5 m/s)", long_dwell)):
        for on in (False, True):
            out.append((f"{name}, governor {'on' if on else 'off'}",
                        replace_section(cfg, "survey", governor_autopilot=on)))
    return out


def run_case(config: Config, duration_s: float, work: Path, name: str) -> dict:
    bag = work / name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "")
    cpu0 = time.process_time()
    result = headless_survey(config, duration_s, bag)
    cpu = time.process_time() - cpu0
    csv = bag.with_suffix(".csv")
    export_bag(bag, csv)
    paths = sidecar_paths(csv)
    rows = pd.read_csv(paths["rows"])
    survey = json.loads(paths["survey"].read_text())
    smear = survey["label_smear"]
    return {"case": name, "rows": len(rows), "dwell_s": float(rows["dwell_s"].mean()),
            "mean_m": smear["mean"], "p95_m": smear["p95"], "mean_cells": smear["mean_cells"],
            "p95_cells": smear["p95_cells"], "distance_m": result.distance_m,
            "coverage_pct": result.coverage_pct, "cpu_s": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--world", default="")
    ap.add_argument("--only", default="", help="run only cases whose name contains this")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg in cases():
            if args.only and args.only not in name:
                continue
            cfg = replace_section(cfg, "sim", seed=args.seed, world=args.world)
            rows.append(run_case(cfg, args.duration, Path(tmp), name))
            r = rows[-1]
            print(f"| {r['case']} | {r['rows']} | {r['dwell_s']:.2f} s | {r['mean_m']:.3f} m "
                  f"({r['mean_cells']:.2f} cell) | {r['p95_m']:.3f} m ({r['p95_cells']:.2f} cell) | "
                  f"{r['distance_m']:.1f} m | {r['coverage_pct']:.0f} % | {r['cpu_s']:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
