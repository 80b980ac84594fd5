"""Sites (issue 12 item 1, offline side): `site init/show`, `slam --site`, `export --site`.
Regression tests: tests/pipeline/test_site.py, tests/tui/test_cli_site.py.

1. `site init` of a non-empty folder → refused, the folder untouched · 2. a name with terminal
   escapes · 3. `site show` of a folder without site.toml · 4. of a broken site.toml · 5. of a
   newer schema · 6. of a floor folder that is no integer · 7. `site show --json` of a new site ·
   8. `slam --site` without `--floor` · 9. `--floor` without `--site` · 10. `--site` with `--out`
   · 11. `--floor x` · 11b. `--floor 1e9` · 12. `--session ../evil` · 13. `--initial-pose 1 nan 0`
   · 14. `export --site` of a floor without sessions · 15. `export BAG --site` · 16. `export` of
   nothing · 17. a bag found nowhere on the floor map → the line names --initial-pose, nothing
   registered, the bag untouched · 18. `slam --site` of a first bag → registered with its
   trajectory, the floor map written, the source bag unchanged · 19. `export --site` of a
   session without a site-frame trajectory → refused · 20. `site show` / 21. `slam --site` of a
   floor whose map.npz is damaged (was: an internal BadZipFile error)
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from benchmarks.reliability.campaign import Case, Run, Workspace

ESC = "\x1b"
Check = Callable[[Run], "str | None"]

if TYPE_CHECKING:
    from pipeline.slam.occupancy import OccupancyGrid


def _site(root: Path, name: str) -> Path:
    """A fresh site folder (made by the API, as `site init` would)."""
    from pipeline.site import create_site

    d = root / name
    if d.exists():
        shutil.rmtree(d)
    create_site(d)
    return d


def _no_sessions(site: Path) -> Check:
    def check(run: Run) -> str | None:
        there = sorted(p.name for p in (site / "floors").glob("*/sessions/*"))
        return f"registered despite the error: {there}" if there else None
    return check


def _not_placed(site: Path) -> Check:
    def check(run: Run) -> str | None:
        if "--initial-pose" not in run.text:
            return "the error names no option to give the pose"
        return _no_sessions(site)(run)
    return check


def _first_session(site: Path) -> Check:
    def check(run: Run) -> str | None:
        from pipeline.site import open_site

        s = open_site(site)
        sessions = s.sessions(0)
        if [x.name for x in sessions] != ["bag"] or not sessions[0].has_trajectory():
            return f"sessions {[x.name for x in sessions]}: expected 'bag' with its trajectory"
        return None if s.floor_paths(0).map_npz.is_file() else "no floor map written"
    return check


def _small_room_map() -> OccupancyGrid:
    """The map of a bare 3 m × 2 m room, scanned from its middle."""
    from pipeline.slam.occupancy import OccupancyGrid
    from pipeline.slam.synthetic import box, raycast

    angles = np.linspace(-np.pi, np.pi, 1440, endpoint=False)
    r = raycast(box(0.0, 0.0, 3.0, 2.0), np.array([1.5, 1.0, 0.0]), angles)
    grid = OccupancyGrid(0.04)
    grid.insert(np.array([1.5, 1.0]), np.column_stack([1.5 + r * np.cos(angles), 1.0 + r * np.sin(angles)]))
    return grid


def cases(ws: Workspace) -> list[Case]:
    from pipeline.site import open_site, register_session, save_floor_map

    root = ws.path("sites")
    bag = ws.bag
    busy = root / "busy"
    busy.mkdir(parents=True, exist_ok=True)
    (busy / "notes.txt").write_text("mine\n")
    site = _site(root, "site")
    broken = root / "broken"
    for d, text in ((broken / "garbage", "name = [\n"), (broken / "newer", 'name = "x"\nschema = 99\n')):
        d.mkdir(parents=True, exist_ok=True)
        (d / "site.toml").write_text(text)
    attic = _site(root, "attic")
    (attic / "floors" / "attic").mkdir()
    elsewhere = _site(root, "elsewhere")  # a floor map of another room: the office scan fits nowhere
    save_floor_map(open_site(elsewhere), 0, _small_room_map())
    damaged = _site(root, "damaged")  # a floor map that is not a whole zip
    (damaged / "floors" / "0").mkdir(parents=True)
    (damaged / "floors" / "0" / "map.npz").write_bytes(b"PK\x03\x04 cut short")
    first = root / "first"
    nosidecar = _site(root, "nosidecar")
    register_session(open_site(nosidecar), 0, bag)

    def fresh_first() -> None:
        _site(root, "first")

    out = root / "out"
    return [
        Case("site_init_nonempty", ["site", "init", str(busy)]),
        Case("site_init_escape_name", ["site", "init", str(out / "esc"), "--name", f"{ESC}]0;pwn\a"],
             outputs=[out / "esc"]),
        Case("site_show_not_a_site", ["site", "show", str(busy)]),
        Case("site_show_broken_toml", ["site", "show", str(broken / "garbage")]),
        Case("site_show_newer_schema", ["site", "show", str(broken / "newer")]),
        Case("site_show_floor_not_integer", ["site", "show", str(attic)]),
        Case("site_show_json_new", ["site", "show", str(site), "--json"], expect="ok",
             check=lambda r: None if json.loads(r.stdout)["floors"] == [] else "floors listed in a new site"),
        Case("slam_site_without_floor", ["slam", str(bag), "--site", str(site)], check=_no_sessions(site)),
        Case("slam_floor_without_site", ["slam", str(bag), "--floor", "0"]),
        Case("slam_site_with_out", ["slam", str(bag), "--site", str(site), "--floor", "0", "--out",
                                    str(out / "o")], outputs=[out / "o"]),
        Case("slam_site_floor_not_int", ["slam", str(bag), "--site", str(site), "--floor", "x"]),
        Case("slam_site_floor_out_of_range", ["slam", str(bag), "--site", str(site), "--floor", "1e9"],
             check=_no_sessions(site)),
        Case("slam_site_session_escape_path", ["slam", str(bag), "--site", str(site), "--floor", "0",
                                               "--session", "../evil"], check=_no_sessions(site)),
        Case("slam_site_initial_pose_nan", ["slam", str(bag), "--site", str(site), "--floor", "0",
                                            "--initial-pose", "1", "nan", "0"], check=_no_sessions(site)),
        Case("export_site_no_sessions", ["export", "--site", str(site), "--floor", "0"]),
        Case("export_site_and_bag", ["export", str(bag), "--site", str(site), "--floor", "0"]),
        Case("export_nothing", ["export", "-o", str(out / "x.csv")], outputs=[out / "x.csv"]),
        Case("slam_site_not_found", ["slam", str(bag), "--site", str(elsewhere), "--floor", "0", "--quality",
                                     "live"], check=_not_placed(elsewhere)),
        Case("slam_site_first_map", ["slam", str(bag), "--site", str(first), "--floor", "0", "--quality",
                                     "live", "--json"], expect="ok", outputs=[first], setup=fresh_first,
             check=_first_session(first)),
        Case("site_show_damaged_map", ["site", "show", str(damaged)]),
        Case("slam_site_damaged_map", ["slam", str(bag), "--site", str(damaged), "--floor", "0"],
             check=_no_sessions(damaged)),
        Case("export_site_session_without_trajectory", ["export", "--site", str(nosidecar), "--floor", "0"]),
    ]
