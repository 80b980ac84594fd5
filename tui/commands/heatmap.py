"""`wifi-survey heatmap CSV -o PNG`: one AP's RSSI heatmap (viridis, cell mean, unsampled cells blank).

The grid is the one the TUI's live heatmap uses (pipeline.grid, default 0.33 m cells: the paper's
floor tiles). --ap defaults to the AP heard most often. --map draws an occupancy map (ROS map
YAML + PGM, e.g. from `wifi-survey slam`) underneath. --locations draws the location samples
(all reference points) instead of an AP.

Per floor: when the CSV's rows sidecar (NAME.rows.csv) has a `floor` column with more than one
floor, one PNG per floor is written, OUT.floor<F>.png beside -o OUT.png, each with that floor's
rows only (and its own most heard AP unless --ap; a floor where --ap was never heard gets no PNG,
and says so); --floor F draws floor F alone to -o.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.errors import InputError
from pipeline.options import DEFAULT_CELL_M

if TYPE_CHECKING:
    from pipeline.fingerprints import FingerprintTable
from pipeline.outputs import guard_outputs
from pipeline.text import unescape_ssid
from tui.jsonout import print_json
from tui.options import positive_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("heatmap", help="CSV → PNG heatmap of one AP (or the sample locations)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="fingerprint CSV (Timestamp,X_Pos,Y_Pos,<BSSIDs>)")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--ap", help="BSSID (CSV column) to draw (default: the AP heard most often)")
    p.add_argument("--cell", type=positive_float, default=DEFAULT_CELL_M,
                   help=f"cell size, m (default: {DEFAULT_CELL_M})")
    p.add_argument("--map", help="occupancy map YAML (ROS map_server format) to draw underneath")
    p.add_argument("--locations", action="store_true", help="draw all reference-point locations instead")
    p.add_argument("--floor", metavar="F",
                   help="draw this floor's rows only (the rows sidecar's floor column); default: one "
                        "PNG per floor when the CSV has several")
    p.add_argument("--force", action="store_true", help="overwrite an existing PNG")
    p.add_argument("--json", action="store_true", help="print what was drawn as JSON")
    p.set_defaults(run=run)


def _ssid(csv_path: Path, bssid: str) -> str:
    """The SSID from the export's aps.csv beside the CSV (`NAME.aps.csv`, or an older export's
    `aps.csv`), if there is one."""
    from pipeline.dataset import find_sidecar

    aps = find_sidecar(csv_path, "aps")
    if aps is None:
        return ""
    import pandas as pd

    try:
        frame = pd.read_csv(aps, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError):
        return ""
    if "bssid" not in frame.columns or "ssid" not in frame.columns:
        return ""
    hit = frame.loc[frame["bssid"].str.lower() == bssid.lower(), "ssid"]
    return unescape_ssid(str(hit.iloc[0])) if len(hit) else ""  # the title escapes it for display


def floor_jobs(table: FingerprintTable, csv: Path, out: Path, floor: str | None
               ) -> list[tuple[Path, FingerprintTable, int | None]]:
    """(PNG, rows, floor) to draw: the whole table, the --floor one, or one per floor."""
    from pipeline.fingerprints import rows_path
    from pipeline.floors import floor_file_name, parse_floor, read_row_floors

    floors = read_row_floors(csv, table.timestamp)
    if floor is not None:
        wanted = parse_floor(floor, "--floor")
        if floors is None:
            raise InputError(f"--floor: {csv} has no floor column (in {rows_path(csv).name})")
        rows = floors.floor == wanted
        if not rows.any():
            have = ", ".join(map(str, floors.distinct_floors()))
            raise InputError(f"--floor {wanted}: no rows on that floor (the CSV's floors: {have})")
        return [(out, table.subset(rows), wanted)]
    if floors is None or len(floors.distinct_floors()) < 2:
        only = floors.distinct_floors() if floors is not None else []
        return [(out, table, only[0] if only else None)]
    return [(floor_file_name(out, f), table.subset(floors.floor == f), f) for f in floors.distinct_floors()]


def _draw(args: argparse.Namespace, table: FingerprintTable, out: Path, bssid: str | None,
          floor: int | None) -> dict[str, Any]:
    import numpy as np

    from pipeline.heatmap import render_heatmap, render_locations, resolve_ap

    label = f"floor {floor}" if floor is not None else ""
    if args.locations:
        render_locations(table, out, cell=args.cell, occupancy=args.map, label=label)
        return {"png": str(out), "kind": "locations", "samples": len(table)}
    bssid = resolve_ap(table, bssid)
    ssid = _ssid(Path(args.csv), bssid)
    grid = render_heatmap(table, out, bssid, cell=args.cell, occupancy=args.map, ssid=ssid, label=label)
    sampled = ~np.isnan(grid.mean)
    return {
        "png": str(out), "kind": "heatmap", "bssid": grid.bssid, "ssid": ssid, "cell_m": args.cell,
        "cells_sampled": int(sampled.sum()), "samples": int(grid.count.sum()),
        "rssi_min": float(grid.mean[sampled].min()) if sampled.any() else None,
        "rssi_max": float(grid.mean[sampled].max()) if sampled.any() else None,
    }


def _line(info: dict[str, Any], cell: float) -> str:
    where = f"floor {info['floor']}: " if info.get("floor") is not None else ""
    if "skipped" in info:
        return f"{where}no PNG ({info['skipped']})"
    if info["kind"] == "heatmap":
        return (f"{where}{info['png']}: {info['bssid']}, {info['samples']} samples in "
                f"{info['cells_sampled']} cells of {cell:g} m, cell means {info['rssi_min']:.1f} … "
                f"{info['rssi_max']:.1f} dBm")
    return f"{where}{info['png']}: {info['samples']} location samples"


def run(args: argparse.Namespace) -> int:

    from pipeline.fingerprints import LEGACY_SIDECAR_NAMES, read_csv, sidecar_path
    from pipeline.heatmap import ap_counts, resolve_ap
    from pipeline.slam.mapio import map_files

    csv = Path(args.csv)
    aps = [sidecar_path(csv, "aps"), csv.with_name(LEGACY_SIDECAR_NAMES["aps"])]  # read for the SSID
    inputs = [csv, *aps, *(map_files(args.map) if args.map else [])]
    (out,) = guard_outputs([args.output], inputs=inputs)
    table = read_csv(csv)
    jobs = floor_jobs(table, csv, out, args.floor)
    per_floor = len(jobs) > 1
    if per_floor and args.map:
        raise InputError("--map is one floor's map: choose the floor with --floor "
                         f"(the CSV's floors: {', '.join(str(f) for _, _, f in jobs)})")
    guard_outputs([png for png, _, _ in jobs], inputs=inputs)
    for png, _, _ in jobs:
        if png.exists() and not args.force:
            raise InputError(f"output exists: {png} (use --force to overwrite)")
    # An unknown AP, or one never heard on any floor: refused before anything is drawn.
    fixed_ap = resolve_ap(table, args.ap) if args.ap is not None and not args.locations else None
    infos = []
    for png, rows, floor in jobs:
        if per_floor and not args.locations:  # one floor without the AP must not stop the others
            heard = ap_counts(rows)
            if not (heard[fixed_ap] if fixed_ap else any(heard.values())):
                what = f"AP {fixed_ap} was" if fixed_ap else "no AP was"
                infos.append({"floor": floor, "skipped": f"{what} never heard on this floor"})
                continue
        infos.append({**_draw(args, rows, png, fixed_ap, floor), "floor": floor})
    if args.json:
        print_json(infos if per_floor else infos[0])
    else:
        for info in infos:
            print(_line(info, args.cell))
    return 0
