"""The dynamic simulated world (issue 13 item 2): bad people, doors and furniture options refused with
one line, the valid ones simulated. Regression tests: tests/robot/test_sim_worlds.py (1–5) and
tests/tui/test_simulate_dynamics.py (6–9).

1. a door whose `open_s` is not shorter than its `period_s` · 2. a door with `open_during`
   intervals out of order · 3. a person with an unknown `motion` · 4. a person whose path point is
   a string · 5. a door with two schedules · 6. `simulate --furniture-shift 5` (> 2 m) ·
   7. `simulate --furniture-shift -1` · 8. `simulate --furniture-seed -3` · 9. a 3 s `simulate`
   of the corridor with `--people --furniture-shift 0.3` (valid: runs, reports collisions by kind)
"""

from __future__ import annotations

from pathlib import Path

from benchmarks.reliability.campaign import ROOT, Case, Run, Workspace

CORRIDOR = ROOT / "robot" / "sim" / "worlds" / "corridor.toml"
BOX = """name = "box"
[start]
x = 1.0
y = 1.0
[survey_area]
polygon = [[0, 0], [3, 0], [3, 2], [0, 2]]
[[wall]]
points = [[0, 0], [3, 0], [3, 2], [0, 2], [0, 0]]
[[ap]]
bssid = "aa:bb:cc:00:00:01"
ssid = "x"
x = 2.0
y = 1.0
frequency_mhz = 2437
"""
DOOR = "[[door]]\nhinge = [1, 0]\ntip = [1.9, 0]\n"
BAD_ENTRIES = {
    "door_open_longer_than_period": DOOR + "period_s = 10\nopen_s = 12\n",
    "door_intervals_out_of_order": DOOR + "open_during = [[5, 9], [1, 3]]\n",
    "person_unknown_motion": '[[person]]\npath = [[1, 1], [2, 1]]\nmotion = "teleport"\n',
    "person_path_point_string": '[[person]]\npath = [[1, 1], "kitchen"]\n',
    "door_two_schedules": DOOR + 'state = "open"\nperiod_s = 5\nopen_s = 1\n',
}


def _world(ws: Workspace, name: str, entry: str) -> Path:
    p = ws.path(f"dynamic_world/{name}.toml")
    p.write_text(BOX + entry, encoding="utf-8")
    return p


def _collisions_by_kind(run: Run) -> str | None:
    line = next((ln for ln in run.text.splitlines() if ln.startswith("collisions")), None)
    if line is None:
        return "no collisions line in the summary"
    n = int(line.split()[1])
    if n and "(" not in line:
        return f"{n} collisions but not split by kind: {line!r}"
    return None


def cases(ws: Workspace) -> list[Case]:
    out = ws.path("dynamic_world/out")
    out.mkdir(exist_ok=True)
    bad = [
        Case(name, ["simulate", "--world", str(_world(ws, name, entry)), "--duration", "2",
                    "-o", str(out / name)], outputs=[out / name])
        for name, entry in BAD_ENTRIES.items()
    ]
    sim = ["simulate", "--world", str(CORRIDOR), "--duration", "3"]

    def bad_option(name: str, *option: str) -> Case:
        return Case(name, [*sim, *option, "-o", str(out / name)], outputs=[out / name])

    return [
        *bad,
        bad_option("furniture_shift_too_big", "--furniture-shift", "5"),
        bad_option("furniture_shift_negative", "--furniture-shift", "-1"),
        bad_option("furniture_seed_negative", "--furniture-seed", "-3"),
        Case("corridor_people_moved_furniture",
             [*sim, "--people", "--furniture-shift", "0.3", "--furniture-seed", "4", "-o", str(out / "ok")],
             expect="ok", outputs=[out / "ok"], check=_collisions_by_kind),
    ]
