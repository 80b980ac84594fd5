"""Sites in the simulator: sessions started at different poses of the office, put into one site
frame by `wifi-survey slam --site`, measured against the truth in that frame.

Every session runs with `[sim] odom_origin = "start"`: its odometry (and its own map) starts at
(0, 0, 0) where the robot stands, as on a real robot, so the sessions' own frames really differ.
The site frame is the first session's start frame; the truth in it is the simulator's ground
truth carried by the inverse of that session's true start pose.

    python benchmarks/site_bench.py [--durations 120 45 45] [--quality full|live] [--loop-closure]
                                    [--later-day] [--keep DIR]

Prints per session: how it was placed (first map / global localization: score, ambiguity, the
error of the found start pose), the error of its stored trajectory and of its exported labels
in the site frame, and the CPU seconds of its `slam --site`. `--later-day`: the last session on a
rearranged office (furniture moved 0.3 m, seed 2) with people walking (`[sim] people`).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
import tempfile
import time
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline import bagread  # noqa: E402
from pipeline.slam.se2 import compose, inverse, wrap  # noqa: E402
from pipeline.trajectory import Trajectory  # noqa: E402

OFFICE = ROOT / "robot" / "sim" / "worlds" / "office.toml"
# (x, y, yaw°) in the world: the office's own start, the west end, the middle of the north side.
STARTS = {"mon": (9.0, 2.0, 180.0), "tue": (2.0, 2.0, 45.0), "wed": (5.0, 3.3, -90.0)}
LATER_DAY = "people = true\nfurniture_shift_m = 0.3\nfurniture_seed = 2\n"  # [sim]: a later day


def world_starting_at(path: Path, x: float, y: float, yaw_deg: float) -> Path:
    """The office world file with its [start] moved to (x, y, yaw°)."""
    text, n = re.subn(r"\[start\]\nx = [^\n]*\ny = [^\n]*\nyaw_deg = [^\n]*\n",
                      f"[start]\nx = {x}\ny = {y}\nyaw_deg = {yaw_deg}\n", OFFICE.read_text())
    if n != 1:
        raise SystemExit(f"{OFFICE}: no [start] x/y/yaw_deg block to move")
    path.write_text(text)
    return path


def simulate_sessions(work: Path, durations: dict[str, float], extra_config: dict[str, str] | None = None,
                      starts: dict[str, tuple[float, float, float]] = STARTS) -> dict[str, Path]:
    """One `wifi-survey simulate` bag per start pose (seeds 1, 2, 3, …), odometry starting at
    (0, 0, 0) where the robot stands; `extra_config`: more [sim] lines per session."""
    from tui.cli import main

    work.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    for seed, name in enumerate(starts, start=1):
        cfg = work / f"{name}.cfg.toml"
        cfg.write_text(f'[sim]\nodom_origin = "start"\n{(extra_config or {}).get(name, "")}')
        world = world_starting_at(work / f"{name}.world.toml", *starts[name])
        argv = ["--config", str(cfg), "simulate", "--duration", str(durations[name]), "--seed", str(seed),
                "--world", str(world), "--out", str(work / name), "--json"]
        with redirect_stdout(StringIO()):
            code = main(argv)
        if code != 0:
            raise RuntimeError(f"simulate {name} failed (exit {code})")
        out[name] = work / name
    return out


def site_origin(first_bag: Path) -> np.ndarray:
    """The site frame in the world: the first session's true pose where its odometry started
    (its first ground-truth pose)."""
    with bagread.open_bag(first_bag) as b:
        gt = bagread.read_ground_truth(b)
    return np.array([gt.x[0], gt.y[0], gt.yaw[0]])


def site_truth(bag: Path, stamps: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(n, 3) true poses of a session at `stamps` (ns) in the site frame (`site_origin`)."""
    with bagread.open_bag(bag) as b:
        gt = bagread.read_ground_truth(b)
    g = gt.interpolate(np.asarray(stamps, dtype=np.int64))
    return compose(inverse(origin)[None, :], np.column_stack([g.x, g.y, g.yaw]))


def true_start(bag: Path, trajectory: Trajectory, origin: np.ndarray) -> np.ndarray:
    """(3,) the session's true pose at its first scan (its trajectory's first stamp: the pose
    `slam --site` localizes), in the site frame."""
    return site_truth(bag, trajectory.stamps[:1], origin)[0]


def _cli_json(argv: list[str]) -> dict:
    from tui.cli import main

    buf = StringIO()
    with redirect_stdout(buf):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"wifi-survey {' '.join(argv)}: exit {code}")
    return json.loads(buf.getvalue())


def put_into_site(bags: dict[str, Path], site: Path, quality: str, loop_closure: bool) -> list[dict]:
    """`slam --site` for each session (in order), then `export --site`: one row per session."""
    rows = []
    for name, bag in bags.items():
        cpu0 = time.process_time()
        argv = ["slam", str(bag), "--site", str(site), "--floor", "0", "--quality", quality, "--json"]
        summary = _cli_json(argv + (["--loop-closure"] if loop_closure else []))
        rows.append({"session": name, "slam_cpu_s": time.process_time() - cpu0, "summary": summary})
    _cli_json(["export", "--site", str(site), "--floor", "0", "--json"])
    return rows


def measure(bags: dict[str, Path], site: Path, rows: list[dict]) -> list[dict]:
    """Each session's start pose, trajectory and exported labels against the truth in the site frame."""
    import pandas as pd

    from pipeline import site as sitemod

    s = sitemod.open_site(site)
    labels = pd.read_csv(s.exports(0)[0].with_suffix(".rows.csv"))
    origin = site_origin(bags[rows[0]["session"]])
    for row in rows:
        name, bag = row["session"], bags[row["session"]]
        loc = row["summary"]["localization"]
        traj = s.session(0, name).trajectory()
        truth0 = true_start(bag, traj, origin)
        if loc["method"] != "first map":
            x, y, yaw_deg = loc["pose"]
            row["start_err_cm"] = 100 * math.hypot(x - truth0[0], y - truth0[1])
            row["start_err_deg"] = abs(math.degrees(wrap(math.radians(yaw_deg) - truth0[2])))
        t = site_truth(bag, traj.stamps, origin)
        e = np.hypot(traj.x - t[:, 0], traj.y - t[:, 1])
        row["traj_mean_cm"], row["traj_max_cm"] = 100 * e.mean(), 100 * e.max()
        part = labels[labels["session"] == name]
        t = site_truth(bag, part["t_ns"].to_numpy(np.int64), origin)
        e = np.hypot(part["x"].to_numpy() - t[:, 0], part["y"].to_numpy() - t[:, 1])
        row["labels"] = len(part)
        row["label_mean_cm"], row["label_p95_cm"] = 100 * e.mean(), 100 * np.percentile(e, 95)
        row["label_max_cm"] = 100 * e.max()
        row["true_start"] = truth0
    return rows


def print_table(rows: list[dict]) -> None:
    print("| session | true start (site frame) | placed by | score / ambiguity | start error | "
          "trajectory error mean / max | labels | label error mean / p95 / max | slam CPU |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        loc = r["summary"]["localization"]
        x, y, yaw = r["true_start"]
        start = f"({x:.2f}, {y:.2f}, {math.degrees(yaw):.1f}°)"
        if loc["method"] == "first map":
            how, score, err = "first map (defines the frame)", "–", "–"
        else:
            how = f"{loc['method']}: {loc['status'].split(' score')[0]}"
            score = f"{loc['score']:.2f} / {loc['ambiguity']:.2f}"
            err = f"{r['start_err_cm']:.2f} cm, {r['start_err_deg']:.2f}°"
        labels = f"{r['label_mean_cm']:.2f} / {r['label_p95_cm']:.2f} / {r['label_max_cm']:.2f} cm"
        print(f"| {r['session']} | {start} | {how} | {score} | {err} | {r['traj_mean_cm']:.2f} / "
              f"{r['traj_max_cm']:.2f} cm | {r['labels']} | {labels} | {r['slam_cpu_s']:.1f} s |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--durations", nargs=3, type=float, default=[120.0, 45.0, 45.0],
                    metavar=("MON", "TUE", "WED"), help="simulated seconds per session")
    ap.add_argument("--quality", choices=("full", "live"), default="full")
    ap.add_argument("--loop-closure", action="store_true")
    ap.add_argument("--later-day", action="store_true",
                    help="the last session on another day (moved furniture, people)")
    ap.add_argument("--keep", help="work in this directory and keep it")
    args = ap.parse_args()
    extra = {}
    if args.later_day:
        extra["wed"] = LATER_DAY
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="site_bench_"))
    try:
        cpu0 = time.process_time()
        durations = dict(zip(STARTS, args.durations, strict=True))
        bags = simulate_sessions(work / "bags", durations, extra)
        sim_cpu = time.process_time() - cpu0
        _cli_json(["site", "init", str(work / "site"), "--name", "office", "--json"])
        placed = put_into_site(bags, work / "site", args.quality, args.loop_closure)
        rows = measure(bags, work / "site", placed)
        print(f"sessions {durations} s, quality {args.quality}, loop closure "
              f"{args.loop_closure}, later day {args.later_day}; simulation CPU {sim_cpu:.1f} s")
        print_table(rows)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
