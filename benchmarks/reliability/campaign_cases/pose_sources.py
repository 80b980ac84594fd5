"""Pose sources as real robots have them (issue 12 item 3): a sparse AMCL map pose beside dense,
drifting odometry, as ROS 2 Humble records it (`tests/pipeline/robotbag.py`). Regression tests:
tests/pipeline/test_posefusion.py (1–4, 10–12) and tests/reliability/test_reliability_pose_sources.py.

1. `export` of an AMCL + /odom bag (sqlite3), no options → fused, labels ≈ truth, one choice line
2. the same bag in MCAP · 3. `--pose-source topic:/amcl_pose` → one line naming --max-gap and
   fused · 4. the same with `--max-gap 2.5` → every scan inside the fixes kept
5. `--pose-source fused` on a bag without odometry · 6. `fused:/odom` (odometry is no map pose)
7. `fused:/nope` · 8. `fused:/wifi/scan` (not a pose type) · 9. `fused:` (no topic name)
10. AMCL fixes an hour away from the odometry: `--pose-source fused` says so
11. `slam --import-bag AMCLBAG --import-source topic:/amcl_pose`, then a plain `export` → fused
12. scans whose BSS entries have no seen time → labelled at the scan midpoint, said once
13. `export --json` carries `pose_source_choice`
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.reliability.campaign import Case, Run, Workspace, run_cli

_lock = threading.Lock()


def _once(ws: Workspace, name: str, make: Callable[[Path], object]) -> Path:
    """A valid input made once (cases share it), under pose_sources/valid/."""
    with _lock:
        path = ws.path(f"pose_sources/valid/{name}")
        if not path.exists():
            make(path)
    return path


def _robot_bag(ws: Workspace, name: str, **kwargs: Any) -> Path:
    """A 40 s real-robot-style bag (`tests/pipeline/robotbag.py`)."""
    from tests.pipeline import robotbag as rb

    return _once(ws, name, lambda p: rb.synthetic_robot_bag(p, **{"duration_s": 40.0, **kwargs}))


def _no_seen(path: Path) -> None:
    """A survey bag whose BSS entries carry no seen time (0)."""
    from tests.pipeline import bagfactory as bf

    survey = bf.make_survey(10.0, seed=3)
    survey.scans = [(end, start, e, [(b, s, f, r, 0) for b, s, f, r, _ in bss])
                    for end, start, e, bss in survey.scans]
    bf.write_bag(path, survey)


def _fused_export(csv: Path, source: str = "fused(topic:/amcl_pose, tf-odom)") -> object:
    def check(run: Run) -> str | None:
        s = json.loads(csv.with_name(csv.stem + ".survey.json").read_text())
        if s["pose_source"] != source or s["pose_frame"] != "map":
            return f"pose source {s['pose_source']} in {s['pose_frame']}, expected {source} in map"
        if s["ground_truth"]["err_mean_m"] > 0.03:
            return f"labels {s['ground_truth']['err_mean_m']:.3f} m from the truth (fused: < 0.03)"
        if s["scans_dropped"].get("pose_gap"):
            return f"{s['scans_dropped']['pose_gap']} scans dropped for a pose gap"
        if run.text.count("pose source: fused(") != 1:
            return "the choice of pose source is not said exactly once"
        return None
    return check


def _says(*words: str) -> object:
    def check(run: Run) -> str | None:
        missing = [w for w in words if w not in run.text]
        return f"the error does not say {missing}" if missing else None
    return check


def _wide_gap(csv: Path) -> object:
    def check(run: Run) -> str | None:
        s = json.loads(csv.with_name(csv.stem + ".survey.json").read_text())
        return None if s["scans_dropped"].get("pose_gap", 0) == 0 and s["rp_count"] >= 35 else \
            f"{s['rp_count']} rows, dropped {s['scans_dropped']}"
    return check


def _midpoints(bag: Path, csv: Path) -> object:
    def check(run: Run) -> str | None:
        from pipeline.bagread import open_bag, read_wifi

        with open_bag(bag) as b:
            scans = read_wifi(b)
        rows = pd.read_csv(csv.with_name(csv.stem + ".rows.csv"))
        k = rows["scan_index"].to_numpy()
        mid = scans.start_ns[k] + (scans.end_ns[k] - scans.start_ns[k]) // 2
        if not np.array_equal(rows["t_ns"].to_numpy(), mid):
            return "labels not at the scan midpoints"
        if run.text.count("without a seen time") != 1:
            return "the fallback is not said exactly once"
        return None
    return check


def _json_choice(run: Run) -> str | None:
    s = json.loads(run.stdout)
    choice = s.get("pose_source_choice", "")
    return None if choice.startswith("fused(topic:/amcl_pose, tf-odom) (25 Hz in map): ") else \
        f"pose_source_choice is {choice!r}"


def _slam_then(ws: Workspace, bag: Path, amcl: Path) -> object:
    def setup() -> None:
        r = run_cli(["slam", str(bag), "--import-bag", str(amcl), "--import-source", "topic:/amcl_pose"])
        if r.rc != 0:
            raise RuntimeError(r.text)
    return setup


def cases(ws: Workspace) -> list[Case]:
    d = ws.path("pose_sources")
    d.mkdir(parents=True, exist_ok=True)
    sq = _robot_bag(ws, "amcl_sqlite3")
    mc = _robot_bag(ws, "amcl_mcap", storage="mcap")
    no_odom = _robot_bag(ws, "amcl_only", with_tf=False, with_odom_topic=False)
    survey_only = _robot_bag(ws, "survey_for_slam", fixes=False)
    amcl_other = _robot_bag(ws, "amcl_for_slam", with_tf=False, with_odom_topic=False, truth=False)
    survey_copy = ws.copy(survey_only, "pose_sources/slam_target")
    shifted = _robot_bag(ws, "shifted", duration_s=30.0, fix_shift_s=3600.0)
    noseen = _once(ws, "noseen", _no_seen)

    def exp(name: str, bag: Path, *opts: str, expect: str = "error", check: object = None) -> Case:
        out = d / name / "fp.csv"
        return Case(name, ["export", str(bag), "-o", str(out), *opts], expect=expect, outputs=[d / name],
                    check=check)  # type: ignore[arg-type]

    return [
        exp("amcl_odom_auto", sq, expect="ok", check=_fused_export(d / "amcl_odom_auto" / "fp.csv")),
        exp("amcl_odom_auto_mcap", mc, expect="ok",
            check=_fused_export(d / "amcl_odom_auto_mcap" / "fp.csv")),
        exp("amcl_alone", sq, "--pose-source", "topic:/amcl_pose",
            check=_says("pose_gap", "--max-gap 2.", "--pose-source fused")),
        exp("amcl_alone_wide_gap", sq, "--pose-source", "topic:/amcl_pose", "--max-gap", "2.5", expect="ok",
            check=_wide_gap(d / "amcl_alone_wide_gap" / "fp.csv")),
        exp("fused_without_odometry", no_odom, "--pose-source", "fused",
            check=_says("no odometry to fuse with")),
        exp("fused_odom_topic", sq, "--pose-source", "fused:/odom", check=_says("not a map frame")),
        exp("fused_missing_topic", sq, "--pose-source", "fused:/nope", check=_says("no /nope")),
        exp("fused_not_a_pose", sq, "--pose-source", "fused:/wifi/scan", check=_says("not a pose type")),
        exp("fused_no_name", sq, "--pose-source", "fused:", check=_says("names no topic")),
        exp("fused_fixes_elsewhere_in_time", shifted, "--pose-source", "fused",
            check=_says("0 of its", "fall inside the odometry's time")),
        Case("slam_import_sparse_then_export", ["export", str(survey_copy), "-o", str(d / "slam" / "fp.csv")],
             expect="ok", outputs=[d / "slam"], setup=_slam_then(ws, survey_copy, amcl_other),
             check=_fused_export(d / "slam" / "fp.csv",
                                 "fused(bag:amcl_for_slam:topic:/amcl_pose, tf-odom)")),
        exp("no_seen_times", noseen, expect="ok", check=_midpoints(noseen, d / "no_seen_times" / "fp.csv")),
        exp("json_choice", sq, "--json", expect="ok", check=_json_choice),
    ]
