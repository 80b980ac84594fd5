"""`wifi-survey import` as the field's files come (issue 12 item 4): coordinate and floor columns by
their other usual names, columns that are no RSSI kept out of the APs, the not-detected code
guessed and printed, ZIP archives of a train/test pair, and `train`/`evaluate` on a raw public file
pointing to `import`. The shared public sets import byte for byte as before the change.

Before the change: ECoord/NCoord → "no LONGITUDE or LATITUDE column"; FloorID/SceneID/SampleTimes
→ three "APs"; −105 → read as a −105 dBm reading on every unheard cell; a ZIP → internal error
(ValueError "Multiple files found in ZIP file"); train on a raw file → "missing column(s)" only.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from pipeline.datasets import ColumnMap, guess_not_detected, read_public, read_public_csv
from pipeline.errors import InputError
from pipeline.fingerprints import read_csv
from tests.reliability.test_reliability_floors import one_line
from tests.shared_data import FINGERPRINTS
from tui.cli import main

# SODIndoorLoc's layout: MACn APs, +100 = not detected, ECoord/NCoord, FloorID, BuildingID, and
# SceneID (a region label: as an AP it would give the answer away), UserID, PhoneID, SampleTimes.
SOD = (
    "MAC1,MAC2,MAC3,ECoord,NCoord,FloorID,BuildingID,SceneID,UserID,PhoneID,SampleTimes\n"
    "-40,100,-70,45.0,17.5,1,1,1,4,3,1\n"
    "100,-71,-60,46.5,18.25,3,1,2,4,3,2\n"
    "-55,-66,100,47.0,19.0,2,1,5,4,3,3\n"
)
SOD_CSV = ("Timestamp,X_Pos,Y_Pos,MAC1,MAC2,MAC3\n"
           "0.0000,45.0000,17.5000,-40,,-70\n"
           "1.0000,46.5000,18.2500,,-71,-60\n"
           "2.0000,47.0000,19.0000,-55,-66,\n")
SOD_ROWS = ("floor,building,sceneid,userid,phoneid,sampletimes\n"
            "1,1,1,4,3,1\n3,1,2,4,3,2\n2,1,5,4,3,3\n")


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_ecoord_ncoord_floorid_and_labels_are_no_aps(tmp_path: Path, capsys) -> None:
    src = _write(tmp_path, "sod.csv", SOD)
    out = tmp_path / "o" / "sod.csv"
    assert main(["import", str(src), "-o", str(out)]) == 0
    assert out.read_text() == SOD_CSV  # three APs, none of FloorID, SceneID, SampleTimes
    assert (tmp_path / "o" / "sod.rows.csv").read_text() == SOD_ROWS
    assert "not detected = +100 (guessed from the data: 33.3 % of the AP cells" in capsys.readouterr().out


def test_an_unknown_column_that_is_no_rssi_is_named_in_one_line_and_kept_out(tmp_path: Path, capsys) -> None:
    src = _write(tmp_path, "room.csv", SOD.replace("SampleTimes", "RoomID"))
    out = tmp_path / "room_out.csv"
    assert main(["import", str(src), "-o", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln for ln in lines if "not APs" in ln] == [
        "  not APs (kept as row metadata): RoomID (values 1 … 3, no RSSI)"]
    assert read_csv(out).bssids == ["MAC1", "MAC2", "MAC3"]
    assert (tmp_path / "room_out.rows.csv").read_text().splitlines()[0].endswith(",roomid")


def test_named_columns_and_ignored_ones(tmp_path: Path) -> None:
    src = _write(tmp_path, "odd.csv",
                 "WAP001,WAP002,east,north,lvl,note\n-50,100,1.5,2.5,0,7\n100,-60,3.0,4.0,1,8\n")
    with pytest.raises(InputError, match=r"no LONGITUDE or LATITUDE column .*--x-column/--y-column"):
        read_public_csv(src)
    mapping = ColumnMap(x="east", y="NORTH", floor="lvl", ignore=("note",))
    [imp] = read_public([src], columns=mapping)
    assert imp.table.bssids == ["WAP001", "WAP002"]
    assert imp.table.xy.tolist() == [[1.5, 2.5], [3.0, 4.0]]
    assert imp.table.extras.to_dict("list") == {"floor": [0, 1]}  # note left out entirely
    assert imp.layout.ignored == ["note"] and imp.layout.not_aps == {}
    with pytest.raises(InputError, match=r"no column 'up' \(--y-column\)"):
        read_public([src], columns=ColumnMap(x="east", y="up"))


def test_named_column_errors_are_one_line_via_the_cli(tmp_path: Path, capsys) -> None:
    src = _write(tmp_path, "odd.csv", "WAP001,east,north\n-50,1.5,2.5\n")
    line = one_line(["import", str(src), "-o", str(tmp_path / "x.csv"), "--x-column", "east",
                     "--y-column", "north", "--ignore-columns", "nope"], capsys)
    assert line.endswith("no column 'nope' to ignore (--ignore-columns); has WAP001, east, north")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize(("code", "share"), [(-105, 1 / 3), (-110, 1 / 3), (0, 1 / 3), (100, 1 / 3)])
def test_the_not_detected_code_is_guessed_and_printed(tmp_path: Path, capsys, code: int,
                                                       share: float) -> None:
    src = _write(tmp_path, "c.csv", SOD.replace("100,", f"{code},"))
    out = tmp_path / "c_out.csv"
    assert main(["import", str(src), "-o", str(out)]) == 0
    assert out.read_text() == SOD_CSV  # the code → empty, whatever it is
    assert f"not detected = {code:+g} (guessed from the data: {share * 100:.1f} % of the AP cells" \
        in capsys.readouterr().out


def test_an_explicit_not_detected_overrides_the_guess(tmp_path: Path, capsys) -> None:
    src = _write(tmp_path, "c.csv", SOD.replace("100,", "-105,"))
    out = tmp_path / "c_out.csv"
    assert main(["import", str(src), "-o", str(out), "--not-detected", "100", "--json"]) == 0
    assert '"guessed": false' in capsys.readouterr().out
    assert np.array_equal(read_csv(out).rssi[0], [-40, -105, -70])  # −105 kept as a reading


def test_guess_not_detected_picks_the_most_frequent_code() -> None:
    cells = np.array([[-105, -105, -60], [-105, 100, -70]], float)
    guess = guess_not_detected(cells)
    assert (guess.value, guess.guessed, guess.share) == (-105.0, True, 0.5)
    assert guess_not_detected(np.array([[-50.0, -60.0]])).value == 100.0  # no code in it: +100


def _zip(path: Path, members: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, text in members.items():
            archive.writestr(name, text)
    return path


def test_a_zip_of_a_train_test_pair_imports_both(tmp_path: Path, capsys) -> None:
    test_text = "MAC2,MAC4,ECoord,NCoord,FloorID,BuildingID\n-50,-77,45.5,18.0,1,1\n"
    archive = _zip(tmp_path / "sod.zip", {"data/Training_SYL.csv": SOD, "data/Testing_SYL.csv": test_text,
                                          "README.txt": "x"})
    line = one_line(["import", str(archive), "-o", str(tmp_path / "tr.csv")], capsys)
    assert line.endswith("holds 2 CSV files (data/Training_SYL.csv, data/Testing_SYL.csv), "
                         "data/Training_SYL.csv and data/Testing_SYL.csv a train/test pair: add "
                         "--test-output CSV to import both, or pick one with --member NAME")
    assert main(["import", str(archive), "-o", str(tmp_path / "tr.csv"),
                 "--test-output", str(tmp_path / "te.csv")]) == 0
    out = capsys.readouterr().out
    assert f"from {archive}:Training_SYL.csv" in out and f"from {archive}:Testing_SYL.csv" in out
    train, test = read_csv(tmp_path / "tr.csv"), read_csv(tmp_path / "te.csv")
    assert train.bssids == test.bssids == ["MAC1", "MAC2", "MAC3", "MAC4"]
    assert np.array_equal(test.rssi, [[np.nan, -50, np.nan, -77]], equal_nan=True)


def test_a_zip_of_several_csvs_says_which_and_member_picks_one(tmp_path: Path, capsys) -> None:
    archive = _zip(tmp_path / "many.zip", {"a.csv": SOD, "b.csv": SOD, "c.csv": SOD})
    line = one_line(["import", str(archive), "-o", str(tmp_path / "x.csv")], capsys)
    assert line.endswith("holds 3 CSV files (a.csv, b.csv, c.csv): pick one with --member NAME")
    line = one_line(["import", str(archive), "-o", str(tmp_path / "x.csv"), "--member", "d.csv"], capsys)
    assert line.endswith("has no member 'd.csv' (it holds: a.csv, b.csv, c.csv)")
    assert main(["import", str(archive), "-o", str(tmp_path / "x.csv"), "--member", "b.csv"]) == 0
    assert (tmp_path / "x.csv").read_text() == SOD_CSV


def test_an_error_inside_a_zip_names_the_member(tmp_path: Path, capsys) -> None:
    archive = _zip(tmp_path / "bad.zip", {"Train.csv": SOD.replace("-70,", "-70x,")})
    line = one_line(["import", str(archive), "-o", str(tmp_path / "x.csv")], capsys)
    assert f"{archive}:Train.csv" in line and "wifi-survey-import-" not in line


def test_train_and_evaluate_on_a_raw_public_file_point_to_import(tmp_path: Path, capsys) -> None:
    raw = _write(tmp_path, "raw.csv", SOD)
    line = one_line(["train", str(raw), "-o", str(tmp_path / "m")], capsys)
    assert line.endswith("it looks like a public dataset: convert it with "
                         f"`wifi-survey import {raw} -o CSV`")
    fp = _write(tmp_path, "fp.csv", SOD_CSV)
    assert main(["train", str(fp), "-o", str(tmp_path / "m"), "--model", "knn", "--test-fraction", "0"]) == 0
    line = one_line(["evaluate", str(tmp_path / "m"), str(raw)], capsys)
    assert "wifi-survey import" in line
    archive = _zip(tmp_path / "raw.zip", {"Train.csv": SOD, "Test.csv": SOD})
    line = one_line(["train", str(archive), "-o", str(tmp_path / "m2")], capsys)
    assert line.endswith(f"a ZIP archive, not a CSV (`wifi-survey import {archive} -o CSV` reads the "
                         "fingerprint datasets it holds)")


# SHA-256 of the files `wifi-survey import Train.csv -o train.csv --test Test.csv --test-output
# test.csv` wrote for each shared set before this change (commit a950e55): the import must not move a byte.
BEFORE = {
    "DSI1": ("66f51d47aa0b009afd21f0c6dc61456e67ee9d0bf516bf97aa8f62f9fddb827a",
             "60e2a242711b8a1f4752fbde6127b9f379ee5f3e3df5c972ca6cda2c3826da57",
             "0b2534169fd827da65376c7fe21f8aa366acb825b7279c343f6cfb1a05338a1b",
             "55fe19050163b9c1e52f9eb2cf19b2cef9a4fbf9bb46450cd9c31dcb8e719ca9"),
    "DSI2": ("b82808909b9e7bc01a1d88ce1d152afa9842a5419fd2ef9576db7e11d65bfade",
             "cb260f89201600426fc69a1e17c9e5fa0605eabb58e61d4cec8380352a837af5",
             "0b2534169fd827da65376c7fe21f8aa366acb825b7279c343f6cfb1a05338a1b",
             "55fe19050163b9c1e52f9eb2cf19b2cef9a4fbf9bb46450cd9c31dcb8e719ca9"),
    "LIB1": ("529d9caf18a5c123def9cce03c9a2ffa975d0ebf955eb930cb54e8fc5528afc0",
             "7f6cb37ee87d6f628f87ab20ff0ec461839f5da72888a0ad82f2d988b1fba92d",
             "d7e8b3a0e4cd6f499f0acb01378600e6ccb270fdab822e2b23d711c0d7568cb7",
             "a204d2b0adc056d2d5562133161cbb268240f5559a8699fab047d081fe70315f"),
    "TUT5": ("c4e64ace2471321c8da6f9c669e42bd59daed03ba58e5b453b6b8c3d1c2f336e",
             "b78266e4785c7695e552315f1de066b2afe5e4a898454a0f58ff6fe5e14b42f5",
             "e70461c0595def5db234bd05cfb6c472f99369c806882170c01b7d6fc0246515",
             "227609e7f9217112b6ee3702729608923844d115b9f5eaf8d8a114250b40646f"),
}


def _import_digests(tmp_path: Path, name: str) -> tuple[str, ...]:
    src = FINGERPRINTS / name
    if not (src / "Train.csv").is_file():
        pytest.skip(f"shared {name} dataset not present")
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    assert main(["import", str(src / "Train.csv"), "-o", str(train), "--test", str(src / "Test.csv"),
                 "--test-output", str(test)]) == 0
    files = (train, tmp_path / "train.rows.csv", test, tmp_path / "test.rows.csv")
    return tuple(hashlib.sha256(p.read_bytes()).hexdigest() for p in files)


def test_dsi2_imports_byte_for_byte_as_before(tmp_path: Path) -> None:
    assert _import_digests(tmp_path, "DSI2") == BEFORE["DSI2"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["DSI1", "LIB1", "TUT5"])
def test_the_other_shared_sets_import_byte_for_byte_as_before(tmp_path: Path, name: str) -> None:
    assert _import_digests(tmp_path, name) == BEFORE[name]


def test_a_truncated_zip_is_one_line(tmp_path: Path, capsys) -> None:
    whole = _zip(tmp_path / "whole.zip", {"Train.csv": SOD * 50}).read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(whole[: len(whole) // 2])
    for argv in (["import", str(cut), "-o", str(tmp_path / "x.csv")],
                 ["train", str(cut), "-o", str(tmp_path / "m")]):
        assert one_line(argv, capsys).endswith(f"{cut}: not a readable CSV (File is not a zip file)")
