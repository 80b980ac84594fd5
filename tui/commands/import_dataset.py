"""`wifi-survey import FILE -o CSV`: a public fingerprint dataset → fingerprint CSV.

Reads UJIIndoorLoc / SURIMI / SODIndoorLoc-style CSVs (one column per AP, a "not detected" code,
the x/y position in metres, floor, building, …) and writes the paper's CSV (Timestamp,X_Pos,Y_Pos,
<AP columns>, empty = unheard), so `train` and `evaluate` run on it unchanged.

Columns: x/y are found by their usual names (LONGITUDE/LATITUDE, ECoord/NCoord, X/Y, …), the
floor (FLOOR, FloorID), building (BUILDINGID, BuildingID) and time (TIMESTAMP) likewise;
--x-column, --y-column, --floor-column, --building-column, --time-column name others and
--ignore-columns leaves columns out. A remaining column is an AP only if its values look like
RSSI (negative dBm or the not-detected code); any other one is kept as row metadata and named in
one line. The not-detected code (+100, -105, -110 or 0) is guessed from the data and printed;
--not-detected gives it.

The metadata go to NAME.rows.csv beside it: the floor as `floor` (an integer level; a floor that
is not an integer is refused, naming its line), the building as `building` (a label), the others
lower-cased. With --test FILE2 --test-output CSV2 the second file (the dataset's test split) is
written with exactly the same AP columns. FILE may be a .zip: one CSV in it is imported; a
train/test pair (member names saying train and test) is imported as such with --test-output;
--member NAME picks one.
"""

from __future__ import annotations

import argparse
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.datasets import PublicImport
from pipeline.outputs import guard_outputs, output_path, writing
from tui.jsonout import print_json
from tui.options import finite_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("import", help="public dataset (UJIIndoorLoc/SURIMI CSV) → fingerprint CSV",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="dataset CSV (AP columns, LONGITUDE, LATITUDE, …) or a .zip of them")
    p.add_argument("-o", "--output", required=True, help="fingerprint CSV to write")
    p.add_argument("--test", help="the dataset's second (test) CSV, written with the same AP columns")
    p.add_argument("--test-output", help="fingerprint CSV for --test (or for the test CSV of a .zip)")
    p.add_argument("--member", help="the CSV to import from a .zip archive holding several")
    p.add_argument("--not-detected", type=finite_float, default=None,
                   help="RSSI code meaning 'not heard' (default: guessed from the data among "
                        "+100, -105, -110, 0)")
    for role in ("x", "y", "floor", "building", "time"):
        p.add_argument(f"--{role}-column", help=f"the {role} column (default: found by its usual names)")
    p.add_argument("--ignore-columns", default="",
                   help="comma-separated columns to leave out (neither AP nor row metadata)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(run=run)


def _write(imported: PublicImport, out: Path) -> dict:
    import numpy as np

    from pipeline.fingerprints import rows_path, write_csv
    from pipeline.floors import RowFloors

    table = imported.table
    with writing(out):
        write_csv(table, out)
        if len(table.extras.columns):
            table.extras.to_csv(rows_path(out), index=False)
    heard = ~np.isnan(table.rssi)
    floors = RowFloors.of_extras(table.extras)
    return {"csv": str(out), "rows": len(table), "ap_columns": len(table.bssids),
            "aps_heard": int(heard.any(axis=0).sum()), "mean_aps_per_row": float(heard.sum(axis=1).mean())
            if len(table) else 0.0, "extras": list(table.extras.columns),
            "floors": floors.summary() if floors is not None else None,
            "columns": imported.layout.roles, "not_aps": imported.layout.not_aps,
            "ignored": imported.layout.ignored, "not_detected": imported.not_detected.to_dict()}


def _archive_sources(args: argparse.Namespace, archive: Path, into: Path) -> list[Path]:
    """The CSVs to import from a ZIP archive, unpacked into `into` (see the module docstring)."""
    from pipeline.datasets import archive_csvs, extract_member, train_test_pair

    members = archive_csvs(archive)
    if not members:
        raise InputError(f"{archive}: a ZIP archive with no CSV file in it")
    if args.member is not None:
        picked = [args.member]
    elif len(members) == 1:
        picked = members
    else:
        pair = train_test_pair(members)
        listed = ", ".join(members[:8]) + (", …" if len(members) > 8 else "")
        if pair is None:
            raise InputError(f"{archive} holds {len(members)} CSV files ({listed}): "
                             "pick one with --member NAME")
        if args.test_output is None or args.test is not None:
            raise InputError(f"{archive} holds {len(members)} CSV files ({listed}), {pair[0]} and {pair[1]} "
                             "a train/test pair: add --test-output CSV to import both, or pick one with "
                             "--member NAME")
        picked = list(pair)
    return [extract_member(archive, m, into) for m in picked]


def run(args: argparse.Namespace) -> int:
    from pipeline.datasets import ColumnMap, read_public
    from pipeline.fingerprints import rows_path
    from pipeline.floors import describe_floors

    src = Path(args.file)
    if not src.exists():
        raise InputError(f"no such file: {src}")
    archive = src.is_file() and zipfile.is_zipfile(src)
    if args.member is not None and not archive:
        raise InputError(f"--member picks a file from a .zip archive; {src} is none")
    if args.test is not None and args.test_output is None:
        raise InputError("--test and --test-output go together")
    if args.test_output is not None and args.test is None and not archive:
        raise InputError("--test and --test-output go together")
    outputs = [output_path(args.output, "--output")]
    if args.test_output is not None:
        outputs.append(output_path(args.test_output, "--test-output"))
    inputs = [src] + ([Path(args.test)] if args.test else [])
    for p in inputs:
        if not p.exists():
            raise InputError(f"no such file: {p}")
    guard_outputs([p for out in outputs for p in (out, rows_path(out))], inputs=inputs)
    for out in outputs:
        for p in (out, rows_path(out)):
            if p.exists() and not args.force:
                raise InputError(f"output exists: {p} (use --force to overwrite)")
    mapping = ColumnMap(x=args.x_column, y=args.y_column, floor=args.floor_column,
                        building=args.building_column, time=args.time_column,
                        ignore=tuple(c.strip() for c in args.ignore_columns.split(",") if c.strip()))
    with tempfile.TemporaryDirectory(prefix="wifi-survey-import-") as tmp:
        sources = _archive_sources(args, src, Path(tmp)) if archive else [src]
        if args.test:
            sources.append(Path(args.test))
        if len(sources) != len(outputs):
            raise InputError("--test-output needs --test FILE (or a .zip holding a train/test pair, "
                             "without --member)")
        try:
            imported = read_public(sources, columns=mapping, not_detected=args.not_detected)
        except InputError as exc:  # name the archive's member, not the temporary copy
            raise InputError(str(exc).replace(f"{tmp}/", f"{src}:")) from None
        shown = [f"{src}:{s.name}" if archive and s.parent == Path(tmp) else str(s) for s in sources]
        summary = [{"source": name, **_write(imp, out)} for name, imp, out in zip(shown, imported, outputs,
                                                                                   strict=True)]
    if args.json:
        print_json(summary)
        return 0
    for s, imp in zip(summary, imported, strict=True):
        print(f"{s['csv']}: {s['rows']} rows × {s['ap_columns']} AP columns ({s['aps_heard']} heard, "
              f"{s['mean_aps_per_row']:.1f} per row) from {s['source']}")
        print(f"  {imp.not_detected.describe()}")
        if s["not_aps"]:
            print(f"  not APs (kept as row metadata): "
                  f"{'; '.join(f'{c} ({why})' for c, why in s['not_aps'].items())}")
        if s["floors"]:
            print(f"  floors: {describe_floors(s['floors'])}")
    return 0
