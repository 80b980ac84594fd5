"""Speed of offline `wifi-survey slam` (`pipeline.slam.offline.run_slam`) per stage, old vs new path.

    OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python -m benchmarks.slam_speed BAG
        [--scans N] [--variant both|before|after] [--loop-closure auto|on|off]

Runs `run_slam` on the bag (default settings: `SlamParams.offline()`, loop closure when the
trajectory is longer than a room, as `wifi-survey slam BAG` does) once on the old path
(`LEGACY`: every ray cleared whole, the search on every matched scan, the likelihood field
rebuilt over the whole map after each keyframe) and once on the new one (every 8th ray whole and
every ray's last 0.3 m, the search only when tracking is lost, the field updated in place around
the cells the keyframe changed), in this process, and prints
CPU seconds (`time.process_time`) per stage and the speed over real time. Stages are
timed by wrapping the functions that implement them; "rest of the front end" is what the front
end spends outside them (reading the bag, LaserScan → points, de-skew, voxel filters, quality
checks), "final map" what the pose graph spends outside the loop search and the solve (moving the
scans with their keyframes and rebuilding the map at the optimised poses). With
/sim/ground_truth in the bag (the simulator's), the ATE of each run closes its column: a speed-up
must not cost accuracy. `--scans N` runs only the bag's first N scans (quicker iterations).

Measured numbers and commands: docs/slam-speed.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core (before numpy loads)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import dataclasses
import itertools
import resource
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import bagread
from pipeline.slam import frontend, offline, posegraph
from pipeline.slam.ate import ate
from pipeline.slam.frontend import ScanMatchingSlam, SlamParams
from pipeline.slam.occupancy import OccupancyGrid

# The old path: every point clears its whole ray, the search runs on every matched scan, and the
# likelihood field is rebuilt over the whole map after every keyframe.
LEGACY = dataclasses.replace(SlamParams.offline(), free_ray_stride=1, free_tail=0.0,
                             search_only_when_lost=False, incremental_field=False)

STAGES = (
    ("insert", "front end: map insertion (occupancy.insert)"),
    ("field", "front end: likelihood field (rebuild / update)"),
    ("search", "front end: correlative search"),
    ("refine", "front end: refinement + curvature"),
    ("fe_rest", "front end: rest (bag, points, de-skew, filters)"),
    ("front_end", "front end total"),
    ("loops", "graph: loop search"),
    ("solve", "graph: solve + outlier rounds"),
    ("final_map", "graph: final map (scans moved, map rebuilt)"),
    ("graph", "graph total"),
    ("total", "run_slam total"),
)


class StageTimer:
    """CPU seconds per stage, by wrapping the functions of each stage (undone by `restore`)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)
        self._undo: list[tuple[object, str, object]] = []
        self._phase = "front_end"  # where an OccupancyGrid.insert belongs

    def wrap(self, owner: object, name: str, stage: str, phase: str | None = None) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            before = self._phase
            if phase is not None:
                self._phase = phase
            c0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.cpu[stage] += time.process_time() - c0
                self._phase = before

        self._undo.append((owner, name, original))
        setattr(owner, name, timed)

    def wrap_insert(self) -> None:
        original = OccupancyGrid.insert
        timer = self

        def insert(grid, *args, **kwargs):
            c0 = time.process_time()
            try:
                return original(grid, *args, **kwargs)
            finally:
                if timer._phase == "front_end":
                    timer.cpu["insert"] += time.process_time() - c0

        self._undo.append((OccupancyGrid, "insert", original))
        OccupancyGrid.insert = insert

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


@contextmanager
def timed_stages() -> Iterator[StageTimer]:
    t = StageTimer()
    t.wrap(offline, "front_end", "front_end", "front_end")
    t.wrap(offline, "optimise_with_loop_stats", "graph", "graph")
    t.wrap(posegraph, "search_loops", "loops", "loops")
    t.wrap(posegraph, "optimise_rejecting_outliers", "solve", "graph")
    t.wrap(frontend, "correlative_search", "search")
    t.wrap(frontend, "refine", "refine")
    t.wrap(ScanMatchingSlam, "field", "field")
    t.wrap_insert()
    try:
        yield t
    finally:
        t.restore()


@contextmanager
def first_scans(n: int | None) -> Iterator[None]:
    """Only the bag's first n scans reach the front end (None: all)."""
    if n is None:
        yield
        return
    original = offline.iter_scans
    offline.iter_scans = lambda bag, topic, max_range: itertools.islice(original(bag, topic, max_range), n)
    try:
        yield
    finally:
        offline.iter_scans = original


def run(bag: Path, params: SlamParams, loop_closure: bool | None, scans: int | None) -> dict:
    """One `run_slam` with its stage times, ATE (when the bag has ground truth) and real-time factor."""
    with first_scans(scans), timed_stages() as t:
        c0 = time.process_time()
        res = offline.run_slam(bag, params, loop_closure=loop_closure)
        total = time.process_time() - c0
    cpu = dict(t.cpu)
    cpu["total"] = total
    cpu["fe_rest"] = cpu["front_end"] - sum(cpu.get(k, 0.0) for k in ("insert", "field", "search", "refine"))
    cpu["final_map"] = cpu.get("graph", 0.0) - cpu.get("loops", 0.0) - cpu.get("solve", 0.0)
    stamps = res.trajectory.stamps
    real_s = (int(stamps[-1]) - int(stamps[0])) / 1e9 if len(stamps) > 1 else 0.0
    out = {"cpu": cpu, "real_s": real_s, "scans": res.scans, "keyframes": res.keyframes,
           "loops": res.loop_closures, "ate": None, "notes": res.notes}
    with bagread.open_bag(bag) as b:
        if b.has("/sim/ground_truth"):
            out["ate"] = ate(res.trajectory, bagread.read_ground_truth(b)).as_dict()
    return out


def table(results: dict[str, dict]) -> str:
    names = list(results)
    lines = [f"| stage (CPU s) | {' | '.join(names)} |", "|---|" + "---|" * len(names)]
    for key, label in STAGES:
        cells = [f"{r['cpu'].get(key, 0.0):.1f}" for r in results.values()]
        if key == "total" and len(names) == 2 and results[names[1]]["cpu"]["total"] > 0:
            ratio = results[names[0]]["cpu"]["total"] / results[names[1]]["cpu"]["total"]
            cells[1] += f" ({ratio:.1f}× less)"
        lines.append(f"| {label} | {' | '.join(cells)} |")
    rows: list[tuple[str, Callable[[dict], str]]] = [
        ("× real time (CPU)", lambda r: f"{r['real_s'] / max(r['cpu']['total'], 1e-9):.1f}×"),
        ("scans / keyframes / loops closed", lambda r: f"{r['scans']} / {r['keyframes']} / {r['loops']}"),
        ("ATE RMSE / max (cm)", lambda r: "n/a" if r["ate"] is None
         else f"{100 * r['ate']['rmse']:.2f} / {100 * r['ate']['max']:.2f}"),
    ]
    for label, fmt in rows:
        lines.append(f"| {label} | {' | '.join(fmt(r) for r in results.values())} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", type=Path)
    ap.add_argument("--scans", type=int, help="only the first N scans")
    ap.add_argument("--variant", choices=("both", "before", "after"), default="both")
    ap.add_argument("--loop-closure", choices=("auto", "on", "off"), default="auto")
    args = ap.parse_args(argv)
    loop = {"auto": None, "on": True, "off": False}[args.loop_closure]
    variants = {"before": LEGACY, "after": SlamParams.offline()}
    chosen = list(variants) if args.variant == "both" else [args.variant]
    results = {}
    for name in chosen:
        results[name] = run(args.bag, variants[name], loop, args.scans)
        r = results[name]
        print(f"{name}: {r['cpu']['total']:.1f} s CPU for {r['real_s']:.0f} s of bag; "
              f"ATE {r['ate']}; {'; '.join(r['notes'])}", flush=True)
    print(f"\nbag {args.bag}, {args.scans or 'all'} scans, loop closure {args.loop_closure}, "
          f"load average {os.getloadavg()[0]:.1f}, peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB\n")
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
