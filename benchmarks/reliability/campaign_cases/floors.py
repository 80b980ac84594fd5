"""Floors (issue 10 item 4): bad floor/building input on every path that takes one, and the valid
paths giving the right floors. Regression tests: tests/reliability/test_reliability_floors.py.

1. `drive --floor abc` · 2. `drive --floor 1e9` · 3. `drive --building A` (no floor)
4. `simulate --floor 2.5` (nothing recorded) · 5. `simulate --floor -1 --building B` → the bag's
   floor event, exported per row · 6. config `floor = "two"` · 7. config `floor = 5000`
8. `import` of a FLOOR "2nd" (one line naming the line, nothing written) · 9. `import` LIB1 →
   288 + 288 rows on floors 3 and 5 · 10. `heatmap` with a sidecar floor "three" · 11. `heatmap
   --floor abc` · 12. `heatmap --floor 9` (no such floor) · 13. `heatmap --floor 0` without a
   floor column · 14. `heatmap` of a two-floor CSV → one PNG per floor · 15. `heatmap --map` on
   a two-floor CSV without --floor
"""

from __future__ import annotations

import csv
import threading
from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace, run_cli

LIB1 = Path("/work/shared/data/fingerprints/LIB1/Train.csv")
_lock = threading.Lock()


def _two_floor_csv(ws: Workspace) -> Path:
    """A 6-row fingerprint CSV and its rows sidecar: floors 0 and 1 (made once, shared)."""
    with _lock:
        fp = ws.path("floors/valid/two.csv")
        if not fp.exists():
            fp.write_text("Timestamp,X_Pos,Y_Pos,aa:00:00:00:00:01,aa:00:00:00:00:02\n"
                          "0.0000,0.0000,0.0000,-50,-70\n1.0000,1.0000,0.0000,-55,\n"
                          "2.0000,2.0000,0.0000,-60,-72\n3.0000,0.0000,1.0000,-65,-60\n"
                          "4.0000,1.0000,1.0000,,-62\n5.0000,2.0000,1.0000,-70,-64\n")
            fp.with_name("two.rows.csv").write_text(
                "Timestamp,floor,building\n0.0000,0,A\n1.0000,0,A\n2.0000,0,A\n3.0000,1,A\n4.0000,1,A\n"
                "5.0000,1,A\n")
    return fp


def _copy_with_sidecar(ws: Workspace, name: str, sidecar: str) -> Path:
    src = _two_floor_csv(ws)
    dst = ws.path(f"floors/{name}/fp.csv")  # (its folder is made by path())
    dst.write_text(src.read_text())
    dst.with_name("fp.rows.csv").write_text(sidecar)
    return dst


def _pngs(*paths: Path) -> object:
    def check(run: Run) -> str | None:
        missing = [str(p) for p in paths if not p.is_file() or p.read_bytes()[:4] != b"\x89PNG"]
        return f"no PNG written: {', '.join(missing)}" if missing else None
    return check


def _absent(*paths: Path) -> object:
    def check(run: Run) -> str | None:
        there = [str(p) for p in paths if p.exists()]
        return f"written despite the error: {', '.join(there)}" if there else None
    return check


def _sidecar_floors(rows_csv: Path, expected: dict[str, int], building: str | None) -> object:
    """The rows sidecar's floor counts (and one building label) as a correct import/export gives."""
    def check(run: Run) -> str | None:
        if not rows_csv.is_file():
            return f"no rows sidecar {rows_csv}"
        with rows_csv.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        counts: dict[str, int] = {}
        for r in rows:
            counts[r.get("floor", "<none>")] = counts.get(r.get("floor", "<none>"), 0) + 1
        if counts != expected:
            return f"floor counts {counts}, expected {expected}"
        labels = {r.get("building") for r in rows}
        if labels != {building}:
            return f"building labels {labels}, expected {{{building!r}}}"
        return None
    return check


def _floor_bag_export(out: Path, bag: Path, csv_path: Path) -> object:
    def check(run: Run) -> str | None:
        export = run_cli(["export", str(bag), "-o", str(csv_path)])
        if export.rc != 0:
            return f"export of the floor bag failed: {export.text.strip()}"
        with csv_path.with_name(f"{csv_path.stem}.rows.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        got = {(r.get("floor"), r.get("building")) for r in rows}
        return None if rows and got == {("-1", "B")} else f"rows' (floor, building): {got}"
    return check


def cases(ws: Workspace) -> list[Case]:
    d = ws.path("floors")
    d.mkdir(parents=True, exist_ok=True)
    cfg_text, cfg_range = d / "cfg_text.toml", d / "cfg_range.toml"
    cfg_text.write_text('[survey]\nfloor = "two"\n')
    cfg_range.write_text("[survey]\nfloor = 5000\n")
    bad_floor = d / "uji_bad_floor.csv"
    bad_floor.write_text("WAP001,LONGITUDE,LATITUDE,FLOOR,BUILDINGID\n-70,1,2,0,1\n-60,1,3,2nd,1\n")
    fp2 = _two_floor_csv(ws)
    no_column = _copy_with_sidecar(ws, "nocolumn", "Timestamp,x\n0,0\n1,0\n2,0\n3,0\n4,0\n5,0\n")
    text_floor = _copy_with_sidecar(ws, "textfloor", "Timestamp,floor\n0,0\n1,0\n2,three\n3,1\n4,1\n5,1\n")
    two = d / "two_out"
    bag_ok = d / "bag_floor"
    out: list[Case] = [
        Case("drive_floor_text", ["drive", "--sim", "--floor", "abc"]),
        Case("drive_floor_huge", ["drive", "--sim", "--floor", "1e9"]),
        Case("drive_building_without_floor", ["drive", "--sim", "--building", "A"]),
        Case("simulate_floor_fraction",
             ["simulate", "--duration", "2", "--floor", "2.5", "-o", str(d / "b1")],
             outputs=[d / "b1"], check=_absent(d / "b1")),
        Case("simulate_floor_ok", ["simulate", "--duration", "4", "--floor", "-1", "--building", "B",
                                   "-o", str(bag_ok)], expect="ok", outputs=[bag_ok, d / "bag_export"],
             check=_floor_bag_export(d, bag_ok, d / "bag_export" / "fp.csv")),
        Case("config_floor_text",
             ["--config", str(cfg_text), "simulate", "--duration", "1", "-o", str(d / "b2")],
             outputs=[d / "b2"], check=_absent(d / "b2")),
        Case("config_floor_out_of_range", ["--config", str(cfg_range), "drive", "--sim"]),
        Case("import_text_floor", ["import", str(bad_floor), "-o", str(d / "imp" / "x.csv")],
             outputs=[d / "imp"], check=_absent(d / "imp" / "x.csv", d / "imp" / "x.rows.csv")),
        Case("heatmap_sidecar_text_floor", ["heatmap", str(text_floor), "-o", str(d / "h1.png")],
             outputs=[d / "h1.png"]),
        Case("heatmap_floor_text", ["heatmap", str(fp2), "-o", str(d / "h2.png"), "--floor", "abc"],
             outputs=[d / "h2.png"]),
        Case("heatmap_floor_absent", ["heatmap", str(fp2), "-o", str(d / "h3.png"), "--floor", "9"],
             outputs=[d / "h3.png"]),
        Case("heatmap_floor_no_column", ["heatmap", str(no_column), "-o", str(d / "h4.png"), "--floor", "0"],
             outputs=[d / "h4.png"]),
        Case("heatmap_per_floor_ok", ["heatmap", str(fp2), "-o", str(two / "h.png")],
             expect="ok", outputs=[two], check=_pngs(two / "h.floor0.png", two / "h.floor1.png")),
        Case("heatmap_map_multi_floor", ["heatmap", str(fp2), "-o", str(d / "h5.png"),
                                         "--map", str(d / "none.yaml")], outputs=[d / "h5.png"]),
    ]
    if LIB1.is_file():
        lib = d / "lib1"
        out.append(Case("import_lib1_ok", ["import", str(LIB1), "-o", str(lib / "train.csv")], expect="ok",
                        outputs=[lib],
                        check=_sidecar_floors(lib / "train.rows.csv", {"3": 288, "5": 288}, "0")))
    return out
