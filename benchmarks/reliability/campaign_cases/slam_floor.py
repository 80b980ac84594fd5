"""SLAM at floor scale (issue 12 item 6): the loop-closure switches and progress off a terminal.
Regression tests: tests/pipeline/test_slam_offline.py (test_loop_closure_forced_on_and_off,
test_slam_verb_on_a_read_only_lidar_only_foreign_bag, test_loop_closure_is_on_by_default_beyond_a_room).

1. `slam BAG --loop-closure --no-loop-closure` → one line, exit 2, nothing written
2. `slam BAG` of a 25 s room survey, stderr a pipe → progress lines per 10 %, loop closure off by
   the "beyond a room" criterion (said in the notes), a trajectory and a map written
3. `slam BAG --loop-closure` of the same room → forced on (a pose graph note)
"""

from __future__ import annotations

import json

from benchmarks.reliability.campaign import Case, Run, Workspace


def _default_room(run: Run) -> str | None:
    try:
        notes = json.loads(run.stdout)["notes"]
    except (ValueError, KeyError):
        return "no JSON summary with notes"
    err = run.stderr.decode("utf-8", "replace").splitlines()
    if not err or not err[-1].startswith("slam: 100 % ("):
        return f"no final progress line on stderr: {err[-1:]!r}"
    if any("\r" in line for line in err):
        return "progress rewritten with \\r although stderr is not a terminal"
    if not any(n.startswith("loop closure off (trajectory ") for n in notes):
        return f"loop closure not off by the room criterion: {notes}"
    return None


def _forced(run: Run) -> str | None:
    try:
        notes = json.loads(run.stdout)["notes"]
    except (ValueError, KeyError):
        return "no JSON summary with notes"
    return None if any(n.startswith("pose graph: ") for n in notes) else f"--loop-closure ignored: {notes}"


def cases(ws: Workspace) -> list[Case]:
    bag = ws.bag
    out = ws.path("slam_floor/out")
    return [
        Case("slam_floor/both_switches", ["slam", str(bag), "--loop-closure", "--no-loop-closure",
                                          "--out", str(ws.path("slam_floor/never"))]),
        Case("slam_floor/default_room_progress", ["slam", str(bag), "--out", str(out / "a"), "--json"],
             expect="ok", outputs=[out / "a"], check=_default_room),
        Case("slam_floor/forced_on", ["slam", str(bag), "--loop-closure", "--out", str(out / "b"), "--json"],
             expect="ok", outputs=[out / "b"], check=_forced),
    ]
