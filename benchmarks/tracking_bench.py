"""Tracking benchmark (issue 14): `locate --track` against the single-scan model, in the simulator.

What a user runs: a 320-s survey of the office (seed 1) → `slam` (the map) → `export` → `train`
(defaults: the auto model is the best single-scan model the selection found); then new visits of
the office, each tracked on that map with the bag's wheel odometry and without it (random walk):

* the second visit (120 s, seed 101: the localizer benchmark's),
* a longer walk (360 s, seed 202),
* a kidnapping: the long walk's first 60 scans, then its scans from 200 s on, the odometry stitched
  so it does not see the jump (the device carried elsewhere); recovery = scans after the jump
  until the tracked error stays under RECOVERED_M for 5 scans.

The filter's defaults were chosen on another walk (150 s, seed 7; `--tune` prints that sweep),
never on these. Errors are against the simulator's ground truth. Speed: CPU seconds per scan of
the filter (default particles) and of the observation (the model's estimate and GP posterior).

    python -m benchmarks.tracking_bench [--keep DIR] [--tune]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.localizer_bench import _quiet
from pipeline.modeldir import load
from pipeline.slam.se2 import compose, relative
from pipeline.tracking import TrackConfig
from pipeline.trackrun import TrackInput, free_space, observation_sigma, run_track, track_errors, track_inputs

VISITS = {"second visit (120 s, seed 101)": (120, 101), "long walk (360 s, seed 202)": (360, 202)}
TUNE = (150, 7)
KIDNAP_AT, KIDNAP_FROM = 60, 200
RECOVERED_M = 1.0
SEEDS = (0, 1, 2)


def _prepare(work: Path) -> tuple[Path, Path]:
    survey = work / "survey_bag"
    if not (work / "model" / "model.json").exists():
        _quiet(["simulate", "--duration", "320", "--seed", "1", "--out", str(survey)])
        _quiet(["slam", str(survey)])
        _quiet(["export", str(survey), "-o", str(work / "survey" / "survey.csv")])
        _quiet(["train", str(work / "survey" / "survey.csv"), "-o", str(work / "model")])
    return work / "model", survey / "map.yaml"


def _visit(work: Path, duration: int, seed: int) -> Path:
    bag = work / f"visit_{duration}_{seed}"
    if not (bag / "metadata.yaml").exists():
        _quiet(["simulate", "--duration", str(duration), "--seed", str(seed), "--out", str(bag)])
    return bag


def kidnapped(inputs: TrackInput, at: int, resume: int) -> TrackInput:
    """Scans [0, at) then [resume, end), times and odometry continued so neither shows the jump."""
    keep = np.r_[np.arange(at), np.arange(resume, len(inputs.t_s))]
    t = inputs.t_s[keep].copy()
    t[at:] -= t[at] - t[at - 1] - 1.0
    odom = None
    if inputs.odom is not None:
        odom = inputs.odom[keep].copy()
        a, b = inputs.odom[at - 1], inputs.odom[resume]  # the second part continues from the first's end
        odom[at:] = compose(a, relative(b, odom[at:]))
    obs = None if inputs.observations is None else [inputs.observations[i] for i in keep]
    ref = None if inputs.reference is None else inputs.reference[keep]
    return dataclasses.replace(inputs, t_s=t, single=inputs.single[keep], aps_heard=inputs.aps_heard[keep],
                               aps_known=inputs.aps_known[keep], odom=odom, reference=ref, observations=obs)


def recovery_scans(errors: np.ndarray, at: int, hold: int = 5) -> int | None:
    """Scans after `at` until the error stays under RECOVERED_M for `hold` scans (None: never)."""
    for i in range(at, len(errors) - hold + 1):
        if np.all(errors[i : i + hold] < RECOVERED_M):
            return i - at
    return None


def _row(name: str, inputs: TrackInput, space: Any, config: TrackConfig) -> dict[str, Any]:
    out: dict[str, Any] = {"set": name, "scans": len(inputs.t_s)}
    for odo in (True, False):
        runs, cpu = [], 0.0
        for seed in SEEDS:
            t0 = time.process_time()
            track = run_track(inputs, space, dataclasses.replace(config, seed=seed), use_odometry=odo)
            cpu += time.process_time() - t0
            runs.append((track_errors(inputs, track), track))
        key = "odom" if odo else "walk"
        out["single"] = runs[0][0]["single_scan"]["mean_m"]
        out[f"{key}_tracked"] = float(np.mean([r["tracked"]["mean_m"] for r, _ in runs]))
        out[f"{key}_smoothed"] = float(np.mean([r["smoothed"]["mean_m"] for r, _ in runs]))
        out[f"{key}_in_wall"] = sum(int(space.in_wall(t.filtered).sum() + space.in_wall(t.smoothed).sum())
                                    for _, t in runs)
        out[f"{key}_cpu_ms"] = 1000 * cpu / (len(SEEDS) * len(inputs.t_s))
        out[f"{key}_tracks"] = [t for _, t in runs]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keep", help="work directory to keep (reused when it holds a model)")
    ap.add_argument("--tune", action="store_true", help="also: the sweep on the tuning walk")
    args = ap.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="trackbench-"))
    work.mkdir(parents=True, exist_ok=True)
    model_dir, map_yaml = _prepare(work)
    localizer = load(model_dir)
    space = free_space(localizer, map_yaml)
    config = TrackConfig(sigma_m=observation_sigma(localizer))
    print(f"model: {localizer.meta['selection']['chosen']}; observation sigma {config.sigma_m:.2f} m; "
          f"{config.particles} particles; map {map_yaml}")
    if args.tune:
        inputs = track_inputs(localizer, _visit(work, *TUNE))
        for walk in (0.2, 0.35, 0.5):
            row = _row(f"tune walk {walk}", inputs, space, dataclasses.replace(config, walk_mps=walk))
            print(f"  tuning walk (seed {TUNE[1]}), walk_mps {walk}: single {row['single']:.3f}  "
                  f"tracked {row['walk_tracked']:.3f} / odometry {row['odom_tracked']:.3f}")
    rows = []
    for name, (duration, seed) in VISITS.items():
        bag = _visit(work, duration, seed)
        t0 = time.process_time()
        inputs = track_inputs(localizer, bag)
        observe_ms = 1000 * (time.process_time() - t0) / len(inputs.t_s)
        row = _row(name, inputs, space, config)
        row["observe_ms"] = observe_ms
        rows.append(row)
        if seed == VISITS["long walk (360 s, seed 202)"][1]:
            kid = kidnapped(inputs, KIDNAP_AT, KIDNAP_FROM)
            name = f"kidnapped at scan {KIDNAP_AT} (long walk, scans from {KIDNAP_FROM})"
            krow = _row(name, kid, space, config)
            krow["observe_ms"] = observe_ms
            for key in ("odom", "walk"):
                rec = [recovery_scans(np.hypot(*(t.filtered - kid.reference).T), KIDNAP_AT)
                       for t in krow[f"{key}_tracks"]]
                krow[f"{key}_recovery"] = rec
            rows.append(krow)
    print()
    print("| set | scans | single-scan (m) | tracked, odometry | smoothed, odometry | tracked, no odometry | "
          "smoothed, no odometry | in a wall | CPU ms/scan filter odo / walk (+ observation) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        def cell(key: str, r: dict[str, Any] = r) -> str:
            return f"{r[key]:.3f} ({100 * (r[key] / r['single'] - 1):+.0f} %)"
        print(f"| {r['set']} | {r['scans']} | {r['single']:.3f} | {cell('odom_tracked')} | "
              f"{cell('odom_smoothed')} | "
              f"{cell('walk_tracked')} | {cell('walk_smoothed')} | {r['odom_in_wall'] + r['walk_in_wall']} | "
              f"{r['odom_cpu_ms']:.1f} / {r['walk_cpu_ms']:.1f} (+ {r['observe_ms']:.1f}) |")
    for r in rows:
        if "odom_recovery" in r:
            print(f"\nkidnapping: scans to recover (error < {RECOVERED_M} m for 5 scans), seeds {SEEDS}: "
                  f"odometry {r['odom_recovery']}, no odometry {r['walk_recovery']}")
    print(f"\nmeans over filter seeds {SEEDS}; work directory {work}")


if __name__ == "__main__":
    main()
