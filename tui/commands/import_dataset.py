"""`wifi-survey import FILE -o CSV`: a public fingerprint dataset → fingerprint CSV.

Reads UJIIndoorLoc / SURIMI-format CSVs (one column per AP, +100 = not detected, LONGITUDE and
LATITUDE in metres, FLOOR, BUILDINGID, …) and writes the paper's CSV (Timestamp,X_Pos,Y_Pos,
<AP columns>, empty = unheard), so `train` and `evaluate` run on it unchanged. The metadata go
to NAME.rows.csv beside it: FLOOR as `floor` (an integer level; a FLOOR that is not an integer
is refused, naming its line), BUILDINGID as `building` (a label), the others lower-cased. With
--test FILE2 --test-output CSV2 the second file (the dataset's test split) is written with
exactly the same AP columns.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.errors import InputError
from pipeline.options import NOT_DETECTED

if TYPE_CHECKING:
    from pipeline.fingerprints import FingerprintTable
from pipeline.outputs import guard_outputs, output_path, writing
from tui.jsonout import print_json
from tui.options import finite_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("import", help="public dataset (UJIIndoorLoc/SURIMI CSV) → fingerprint CSV",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="dataset CSV (AP columns, LONGITUDE, LATITUDE, …)")
    p.add_argument("-o", "--output", required=True, help="fingerprint CSV to write")
    p.add_argument("--test", help="the dataset's second (test) CSV, written with the same AP columns")
    p.add_argument("--test-output", help="fingerprint CSV for --test")
    p.add_argument("--not-detected", type=finite_float, default=NOT_DETECTED,
                   help=f"RSSI code meaning 'not heard' (default: {NOT_DETECTED:g})")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(run=run)


def _write(table: FingerprintTable, out: Path) -> dict:
    import numpy as np

    from pipeline.fingerprints import rows_path, write_csv
    from pipeline.floors import RowFloors

    with writing(out):
        write_csv(table, out)
        if len(table.extras.columns):
            table.extras.to_csv(rows_path(out), index=False)
    heard = ~np.isnan(table.rssi)
    floors = RowFloors.of_extras(table.extras)
    return {"csv": str(out), "rows": len(table), "ap_columns": len(table.bssids),
            "aps_heard": int(heard.any(axis=0).sum()), "mean_aps_per_row": float(heard.sum(axis=1).mean())
            if len(table) else 0.0, "extras": list(table.extras.columns),
            "floors": floors.summary() if floors is not None else None}


def run(args: argparse.Namespace) -> int:
    from pipeline.datasets import read_public_csv, shared_ap_columns
    from pipeline.fingerprints import rows_path
    from pipeline.floors import describe_floors

    if (args.test is None) != (args.test_output is None):
        raise InputError("--test and --test-output go together")
    jobs = [(Path(args.file), output_path(args.output, "--output"))]
    if args.test:
        jobs.append((Path(args.test), output_path(args.test_output, "--test-output")))
    for src, _ in jobs:
        if not src.exists():
            raise InputError(f"no such file: {src}")
    guard_outputs([p for _, out in jobs for p in (out, rows_path(out))], inputs=[src for src, _ in jobs])
    for _, out in jobs:
        for p in (out, rows_path(out)):
            if p.exists() and not args.force:
                raise InputError(f"output exists: {p} (use --force to overwrite)")
    columns = shared_ap_columns(*[s for s, _ in jobs]) if len(jobs) > 1 else None
    tables = [read_public_csv(src, not_detected=args.not_detected, ap_columns=columns) for src, _ in jobs]
    summary = [{"source": str(src), **_write(t, out)} for (src, out), t in zip(jobs, tables, strict=True)]
    if args.json:
        print_json(summary)
    else:
        for s in summary:
            print(f"{s['csv']}: {s['rows']} rows × {s['ap_columns']} AP columns ({s['aps_heard']} heard, "
                  f"{s['mean_aps_per_row']:.1f} per row) from {s['source']}")
            if s["floors"]:
                print(f"  floors: {describe_floors(s['floors'])}")
    return 0
