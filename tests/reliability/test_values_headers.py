"""AP column names (issue 11, item 6): a repeated BSSID column (pandas renamed it `….1`), a
header with NUL bytes or any other non-AP name is refused with one line saying which; BSSIDs in
any case, their hashed form and the public datasets' numeric/WAPnnn names keep working."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.datasets import read_public_csv
from pipeline.errors import InputError
from pipeline.export import hash_bssid
from pipeline.fingerprints import FingerprintTable, read_csv, write_csv
from tests.shared_data import FINGERPRINTS
from tui.cli import main

ROWS = "1.0,0.0,0.0,-50,-60,-70\n2.0,1.0,0.0,-51,-61,-71\n3.0,0.0,1.0,-52,-62,-72\n"


def _csv(tmp_path: Path, names: list[str], name: str = "fp.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(("Timestamp,X_Pos,Y_Pos," + ",".join(names) + "\n" + ROWS).encode("utf-8"))
    return p


@pytest.mark.parametrize(("names", "message"), [
    (["aa:bb:cc:00:00:01", "aa:bb:cc:00:00:02", "aa:bb:cc:00:00:01"],
     "column 'aa:bb:cc:00:00:01' appears twice; each column must be unique"),
    (["aa:bb:cc:00:00:01", "AA:BB:CC:00:00:01", "aa:bb:cc:00:00:02"],
     "column 'AA:BB:CC:00:00:01' appears twice ('aa:bb:cc:00:00:01' and 'AA:BB:CC:00:00:01')"),
    (["aa:bb:cc:00:00:01", "aa:bb\x00:cc:00:00:02", "aa:bb:cc:00:00:03"],
     "column 'aa:bb\\x00:cc:00:00:02' is not an AP name"),
    (["aa:bb:cc:00:00:01", "\x1b[2Jrouter", "aa:bb:cc:00:00:03"],
     "column '\\x1b[2Jrouter' is not an AP name"),
    (["aa:bb:cc:00:00:01", "aa:bb:cc:00:00:01.1", "aa:bb:cc:00:00:03"],
     "column 'aa:bb:cc:00:00:01.1' is not an AP name"),
    (["aa:bb:cc:00:00:01", "", "aa:bb:cc:00:00:03"], "column '' is not an AP name"),
    (["aa-bb-cc-00-00-01", "aa:bb:cc:00:00:02", "aa:bb:cc:00:00:03"], "column 'aa-bb-cc-00-00-01' is not"),
    (["Timestamp", "aa:bb:cc:00:00:02", "aa:bb:cc:00:00:03"], "column 'Timestamp' appears twice"),
])
def test_bad_ap_column_names_are_refused_in_one_line(tmp_path: Path, capsys, names: list[str],
                                                     message: str) -> None:
    path = _csv(tmp_path, names)
    with pytest.raises(InputError) as exc:
        read_csv(path)
    assert str(exc.value).startswith(f"{path}: {message}"), str(exc.value)
    assert main(["train", str(path), "-o", str(tmp_path / "m"), "--model", "knn"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\x00" not in err and "\x1b" not in err
    assert not (tmp_path / "m").exists()


def test_valid_names_keep_working(tmp_path: Path) -> None:
    upper = read_csv(_csv(tmp_path, ["AA:BB:CC:00:00:01", "aa:bb:cc:00:00:02", "Aa:Bb:Cc:00:00:03"], "u.csv"))
    assert upper.bssids == ["AA:BB:CC:00:00:01", "aa:bb:cc:00:00:02", "Aa:Bb:Cc:00:00:03"]
    hashed = [hash_bssid(f"aa:bb:cc:00:00:0{i}", "salt") for i in range(3)]
    assert read_csv(_csv(tmp_path, hashed, "h.csv")).bssids == hashed
    assert read_csv(_csv(tmp_path, ["0", "1", "156"], "n.csv")).bssids == ["0", "1", "156"]
    waps = ["WAP001", "WAP002", "WAP520"]
    assert read_csv(_csv(tmp_path, waps, "w.csv")).bssids == waps


def test_public_import_refuses_repeated_and_garbage_ap_names(tmp_path: Path) -> None:
    base = "LONGITUDE,LATITUDE,FLOOR\n"
    for header, message in [("WAP001,WAP001,", "column 'WAP001' appears twice"),
                            ("WAP001,wap001,", "column 'wap001' appears twice ('WAP001' and 'wap001')"),
                            ("WAP001,WAP\x00002,", "column 'WAP\\x00002' is not an AP name"),
                            ("WAP001,router,", "column 'router' is not an AP name"),
                            ("WAP001,WAP002,LONGITUDE,", "column 'LONGITUDE' appears twice")]:
        p = tmp_path / "d.csv"
        values = "-50,-60,1.0,2.0,0" + (",3.0" if "LONGITUDE," in header else "")
        p.write_bytes((header + base + values + "\n").encode("utf-8"))
        with pytest.raises(InputError) as exc:
            read_public_csv(p)
        assert str(exc.value).startswith(f"{p}: {message}"), str(exc.value)


@pytest.mark.skipif(not (FINGERPRINTS / "DSI1").is_dir(), reason="shared DSI datasets not present")
def test_imported_numeric_columns_train(tmp_path: Path, capsys) -> None:
    out = tmp_path / "dsi.csv"
    assert main(["import", str(FINGERPRINTS / "DSI1" / "Test.csv"), "-o", str(out)]) == 0
    assert read_csv(out).bssids == [str(i) for i in range(157)]
    assert main(["train", str(out), "-o", str(tmp_path / "m"), "--model", "knn"]) == 0


def test_a_table_written_by_us_reads_back(tmp_path: Path) -> None:
    import numpy as np

    t = FingerprintTable(np.array([1.0, 2.0]), np.zeros((2, 2)), ["aa:bb:cc:00:00:01", "WAP007"],
                         np.array([[-50.0, np.nan], [np.nan, -60.0]]))
    assert read_csv(write_csv(t, tmp_path / "t.csv")).bssids == t.bssids


def test_rows_longer_than_the_header_are_refused_not_shifted(tmp_path: Path) -> None:
    # pandas makes the first values of such rows the index and shifts the rest one column left.
    p = tmp_path / "long.csv"
    p.write_text("Timestamp,X_Pos,Y_Pos,aa:bb:cc:00:00:01\n1.0,2.0,3.0,-50,-60\n")
    with pytest.raises(InputError, match=r"long\.csv: rows have more values than the header has names \(4\)"):
        read_csv(p)
    uji = tmp_path / "uji.csv"
    uji.write_text("WAP001,LONGITUDE,LATITUDE\n-50,1.0,2.0,7\n")
    with pytest.raises(InputError, match="rows have more values than the header has names"):
        read_public_csv(uji)
