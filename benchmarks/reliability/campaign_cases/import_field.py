"""Import as the field's files come (issue 12 item 4). Regression tests:
tests/pipeline/test_import_field.py.

1. SODIndoorLoc layout (ECoord/NCoord, FloorID, BuildingID, SceneID, UserID, PhoneID, SampleTimes)
   → exactly the three MAC columns as APs, the floor in the sidecar · 2. an unknown column that is
   no RSSI (RoomID 1…3) → not an AP, one line names it · 3–5. not-detected codes −105, −110, 0 →
   guessed, printed, none left as a reading · 6. `--not-detected 100` on a −105 file → −105 kept as
   a reading · 7. a ZIP of Train.csv + Test.csv without --test-output → one line naming both ·
   8. the same with --test-output → both, byte for byte as the two CSVs imported directly ·
   9. a ZIP of three CSVs → one line listing them · 10. `--member` picks one · 11. a ZIP without a
   CSV · 12. a truncated ZIP · 13. `--member` on a CSV · 14. `train` on a raw public file → one line
   pointing to `import` · 15. `evaluate` on one · 16. `train` on a ZIP · 17. `--x-column` naming no
   column · 18. `--ignore-columns` naming no column · 19. `--x-column` and `--y-column` naming one
   column · 20. explicit --x-column/--y-column for odd names → the right positions
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

from benchmarks.reliability.campaign import Case, Run, Workspace

SOD = (
    "MAC1,MAC2,MAC3,ECoord,NCoord,FloorID,BuildingID,SceneID,UserID,PhoneID,SampleTimes\n"
    "-40,100,-70,45.0,17.5,1,1,1,4,3,1\n"
    "100,-71,-60,46.5,18.25,3,1,2,4,3,2\n"
    "-55,-66,100,47.0,19.0,2,1,5,4,3,3\n"
)
DSI1 = Path("/work/shared/data/fingerprints/DSI1")


def _file(ws: Workspace, name: str, text: str) -> Callable[[], None]:
    def make() -> None:
        ws.path(f"import_field/in/{name}").write_text(text)
    return make


def _zip(ws: Workspace, name: str, members: dict[str, str | Path]) -> Callable[[], None]:
    def make() -> None:
        with zipfile.ZipFile(ws.path(f"import_field/in/{name}"), "w") as archive:
            for member, content in members.items():
                archive.writestr(member, content.read_bytes() if isinstance(content, Path) else content)
    return make


def _header(path: Path, want: str) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        if not path.is_file():
            return f"no output {path}"
        got = path.read_text().splitlines()[0]
        return None if got == want else f"header {got!r}, want {want!r}"
    return check


def _says(*texts: str, then: Callable[[Run], str | None] | None = None) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        missing = [t for t in texts if t not in run.text]
        if missing:
            return f"output does not say {missing[0]!r}: {run.text.strip()[:200]}"
        return then(run) if then else None
    return check


def _no_code_left(path: Path, code: str) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        rows = [line.split(",")[3:] for line in path.read_text().splitlines()[1:]] if path.is_file() else None
        if rows is None:
            return f"no output {path}"
        left = sum(cell == code for row in rows for cell in row)
        return f"{left} cell(s) still hold the not-detected code {code}" if left else None
    return check


def cases(ws: Workspace) -> list[Case]:
    inp, out = ws.path("import_field/in/x").parent, ws.path("import_field/out/x").parent
    aps = "Timestamp,X_Pos,Y_Pos,MAC1,MAC2,MAC3"

    def imp(name: str, src: str, *extra: str, **kw) -> Case:
        res = out / f"{name}.csv"
        return Case(f"import_field_{name}", ["import", str(inp / src), "-o", str(res), *extra],
                    outputs=[res, out / f"{name}.rows.csv"], **kw)

    room = SOD.replace("SampleTimes", "RoomID")
    c = [
        imp("sod", "sod.csv", expect="ok", setup=_file(ws, "sod.csv", SOD),
            check=_header(out / "sod.csv", aps)),
        imp("room", "room.csv", expect="ok", setup=_file(ws, "room.csv", room),
            check=_says("not APs (kept as row metadata): RoomID", then=_header(out / "room.csv", aps))),
    ]
    for code in ("-105", "-110", "0"):
        name = f"code{code.replace('-', 'm')}"
        c.append(imp(name, f"{name}.csv", expect="ok",
                     setup=_file(ws, f"{name}.csv", SOD.replace("100,", f"{code},")),
                     check=_says(f"not detected = {int(code):+d} (guessed",
                                 then=_no_code_left(out / f"{name}.csv", code))))
    c.append(imp("code_given", "code_given.csv", "--not-detected", "100", expect="ok",
                 setup=_file(ws, "code_given.csv", SOD.replace("100,", "-105,")),
                 check=_says("not detected = +100 (given)")))
    pair = {"Train.csv": DSI1 / "Train.csv", "Test.csv": DSI1 / "Test.csv"} if DSI1.is_dir() else \
        {"Train.csv": SOD, "Test.csv": SOD}
    c.append(imp("zip_pair_one_output", "pair.zip", setup=_zip(ws, "pair.zip", pair),
                 check=_says("Train.csv and Test.csv a train/test pair")))
    test_out = out / "zip_pair_test.csv"
    c.append(Case("import_field_zip_pair", ["import", str(inp / "pair2.zip"), "-o", str(out / "zip_pair.csv"),
                                            "--test-output", str(test_out)], expect="ok",
                  outputs=[out / "zip_pair.csv", out / "zip_pair.rows.csv", test_out,
                           out / "zip_pair_test.rows.csv"],
                  setup=_zip(ws, "pair2.zip", pair), check=_same_as_direct(ws, pair, out)))
    three = {"a.csv": SOD, "b.csv": room, "c.csv": SOD}
    c.append(imp("zip_three", "three.zip", setup=_zip(ws, "three.zip", three),
                 check=_says("holds 3 CSV files (a.csv, b.csv, c.csv): pick one with --member NAME")))
    c.append(imp("zip_member", "three2.zip", "--member", "b.csv", expect="ok",
                 setup=_zip(ws, "three2.zip", three),
                 check=_says("RoomID", then=_header(out / "zip_member.csv", aps))))
    c.append(imp("zip_no_csv", "nocsv.zip", setup=_zip(ws, "nocsv.zip", {"README.txt": "nothing"})))
    c.append(imp("zip_truncated", "cut.zip", setup=_truncated(ws)))
    c.append(imp("member_on_csv", "sod.csv", "--member", "a.csv", setup=_file(ws, "sod.csv", SOD)))
    raw = inp / "raw.csv"
    c.append(Case("import_field_train_raw", ["train", str(raw), "-o", str(out / "m_raw")],
                  outputs=[out / "m_raw"],
                  setup=_file(ws, "raw.csv", SOD), check=_says(f"wifi-survey import {raw} -o CSV")))
    c.append(Case("import_field_evaluate_raw", ["evaluate", str(ws.model), str(raw)],
                  setup=_file(ws, "raw.csv", SOD), check=_says(f"wifi-survey import {raw} -o CSV")))
    c.append(Case("import_field_train_zip", ["train", str(inp / "pair3.zip"), "-o", str(out / "m_zip")],
                  outputs=[out / "m_zip"], setup=_zip(ws, "pair3.zip", {"Train.csv": SOD, "Test.csv": SOD}),
                  check=_says("a ZIP archive, not a CSV")))
    c.append(imp("x_column_missing", "sod.csv", "--x-column", "East", setup=_file(ws, "sod.csv", SOD),
                 check=_says("no column 'East' (--x-column)")))
    c.append(imp("ignore_missing", "sod.csv", "--ignore-columns", "Nope", setup=_file(ws, "sod.csv", SOD),
                 check=_says("no column 'Nope' to ignore")))
    c.append(imp("two_roles", "sod.csv", "--x-column", "ECoord", "--y-column", "ecoord",
                 setup=_file(ws, "sod.csv", SOD), check=_says("is named for two roles")))
    odd = "WAP001,WAP002,east,north\n-50,100,1.5,2.5\n100,-60,3.0,4.0\n"
    c.append(imp("named_xy", "odd.csv", "--x-column", "east", "--y-column", "north", expect="ok",
                 setup=_file(ws, "odd.csv", odd), check=_positions(out / "named_xy.csv", ["1.5000,2.5000",
                                                                                           "3.0000,4.0000"])))
    return c


def _truncated(ws: Workspace) -> Callable[[], None]:
    def make() -> None:
        target = ws.path("import_field/in/cut.zip")
        _zip(ws, "cut.zip", {"Train.csv": SOD * 50})()
        data = target.read_bytes()
        target.write_bytes(data[: len(data) // 2])
    return make


def _positions(path: Path, want: list[str]) -> Callable[[Run], str | None]:
    def check(run: Run) -> str | None:
        lines = path.read_text().splitlines()[1:] if path.is_file() else []
        got = [",".join(line.split(",")[1:3]) for line in lines]
        return None if got == want else f"positions {got}, want {want}"
    return check


def _same_as_direct(ws: Workspace, pair: dict[str, str | Path], out: Path) -> Callable[[Run], str | None]:
    """The archive's pair imported as the same two CSVs imported directly: byte for byte."""
    from benchmarks.reliability.campaign import run_cli

    def check(run: Run) -> str | None:
        srcs = []
        for name, content in pair.items():
            p = ws.path(f"import_field/direct/{name}")
            p.write_bytes(content.read_bytes() if isinstance(content, Path) else content.encode())
            srcs.append(p)
        d = ws.path("import_field/direct/out/x").parent
        r = run_cli(["import", str(srcs[0]), "-o", str(d / "tr.csv"), "--test", str(srcs[1]), "--test-output",
                     str(d / "te.csv"), "--force"])
        if r.rc != 0:
            return f"direct import failed: {r.text.strip()[:160]}"
        for a, b in ((out / "zip_pair.csv", d / "tr.csv"), (out / "zip_pair_test.csv", d / "te.csv")):
            if not a.is_file() or a.read_bytes() != b.read_bytes():
                return f"{a} differs from the direct import {b}"
        return None
    return check
