"""Sites from the TUI (issue 12's "all from the TUI"): the floor export `e` runs, `drive --model`.
Regression tests: tests/tui/test_tui_site_train.py.

1. `export --site` of a floor with a session that recorded the floor (as `drive --site --floor 0`
   does) and one that did not (a bag put in by `slam --site`) → one dataset, every row on floor 0
   (was: refused, "… label(s) each row's floor but … do(es) not") · 2. `drive --model svm` → one
   line · 3. `drive --site … --model knn` off a terminal → one line (the site opened first, nothing
   registered)
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace, _must


def _register(site: Path, bag: Path, name: str) -> None:
    """A bag as a session of floor 0 with its own /survey/pose as the site-frame trajectory."""
    from pipeline import bagread
    from pipeline.site import open_site, register_session
    from pipeline.slam import tum

    with bagread.open_bag(bag) as b:
        traj = bagread.read_trajectory(b, "survey")
    session = register_session(open_site(site), 0, bag, name)
    tum.save_refined(session.path, traj, {"source_frame": "site"})


def _every_row_on_floor_0(site: Path) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        import pandas as pd

        rows = site / "floors" / "0" / "exports" / "floor0.rows.csv"
        if not rows.is_file():
            return None  # not written: the verdict is the exit code's
        frame = pd.read_csv(rows)
        if sorted(frame["session"].unique()) != ["live", "offline"]:
            return f"sessions {sorted(frame['session'].unique())}: expected live and offline"
        if "floor" not in frame.columns or not (frame["floor"] == 0).all():
            return "rows not labelled floor 0"
        return None
    return check


def cases(ws: Workspace) -> list[Case]:
    from pipeline.site import create_site

    root = ws.path("sites_tui")
    site = root / "mixed"
    if site.exists():
        shutil.rmtree(site)
    create_site(site)
    live = root / "live-bag"
    if not live.exists():
        _must(["simulate", "--duration", "8", "--seed", "4", "--floor", "0", "--out", str(live)])
    _register(site, live, "live")
    _register(site, ws.bag, "offline")
    untouched = root / "mixed-drive"  # drive's own copy: the export's case writes into `site`
    if untouched.exists():
        shutil.rmtree(untouched)
    shutil.copytree(site, untouched)
    return [
        Case("export_site_mixed_floor_labels", ["export", "--site", str(site), "--floor", "0", "--json"],
             expect="ok", outputs=[site], check=_every_row_on_floor_0(site)),
        Case("drive_model_unknown", ["drive", "--sim", "--model", "svm"]),
        Case("drive_site_no_terminal",
             ["drive", "--sim", "--site", str(untouched), "--floor", "0", "--model", "knn"]),
    ]
