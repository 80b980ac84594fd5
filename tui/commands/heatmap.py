"""`wifi-survey heatmap CSV -o PNG`: one AP's RSSI heatmap (viridis, cell mean, unsampled cells blank).

The grid is the one the TUI's live heatmap uses (pipeline.grid, default 0.33 m cells: the paper's
floor tiles). --ap defaults to the AP heard most often. --map draws an occupancy map (ROS map
YAML + PGM, e.g. from `wifi-survey slam`) underneath. --locations draws the location samples
(all reference points) instead of an AP.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.fingerprints import read_csv
from pipeline.grid import DEFAULT_CELL_M
from pipeline.heatmap import render_heatmap, render_locations, resolve_ap
from pipeline.outputs import guard_outputs
from pipeline.slam.mapio import map_files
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
    p.add_argument("--force", action="store_true", help="overwrite an existing PNG")
    p.add_argument("--json", action="store_true", help="print what was drawn as JSON")
    p.set_defaults(run=run)


def _ssid(csv_path: Path, bssid: str) -> str:
    """The SSID from the export's aps.csv beside the CSV, if there is one."""
    aps = csv_path.with_name("aps.csv")
    if not aps.is_file():
        return ""
    import pandas as pd

    try:
        frame = pd.read_csv(aps, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError):
        return ""
    if "bssid" not in frame.columns or "ssid" not in frame.columns:
        return ""
    hit = frame.loc[frame["bssid"].str.lower() == bssid.lower(), "ssid"]
    return str(hit.iloc[0]) if len(hit) else ""


def run(args: argparse.Namespace) -> int:
    csv = Path(args.csv)
    (out,) = guard_outputs([args.output], inputs=[csv, csv.with_name("aps.csv"),
                                                  *(map_files(args.map) if args.map else [])])
    if out.exists() and not args.force:
        raise InputError(f"output exists: {out} (use --force to overwrite)")
    table = read_csv(args.csv)
    if args.locations:
        render_locations(table, out, cell=args.cell, occupancy=args.map)
        info = {"png": str(out), "kind": "locations", "samples": len(table)}
    else:
        bssid = resolve_ap(table, args.ap)
        grid = render_heatmap(table, out, bssid, cell=args.cell, occupancy=args.map,
                              ssid=_ssid(Path(args.csv), bssid))
        sampled = ~np.isnan(grid.mean)
        info = {
            "png": str(out), "kind": "heatmap", "bssid": grid.bssid, "cell_m": args.cell,
            "cells_sampled": int(sampled.sum()), "samples": int(grid.count.sum()),
            "rssi_min": float(grid.mean[sampled].min()) if sampled.any() else None,
            "rssi_max": float(grid.mean[sampled].max()) if sampled.any() else None,
        }
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        print()
    elif info["kind"] == "heatmap":
        print(f"{out}: {info['bssid']}, {info['samples']} samples in {info['cells_sampled']} cells of "
              f"{args.cell:g} m, cell means {info['rssi_min']:.1f} … {info['rssi_max']:.1f} dBm")
    else:
        print(f"{out}: {info['samples']} location samples")
    return 0
