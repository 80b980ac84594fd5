"""pipeline.datasets: UJIIndoorLoc/SURIMI CSV import (the shared DSI1/DSI2 copies and small fixtures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.datasets import read_public, read_public_csv
from pipeline.errors import InputError
from pipeline.fingerprints import read_csv, write_csv
from tests.shared_data import FINGERPRINTS

DATA = FINGERPRINTS
needs_dsi = pytest.mark.skipif(not (DATA / "DSI1").is_dir(), reason="shared DSI datasets not present")


@needs_dsi
@pytest.mark.parametrize(("name", "rows"), [("DSI1/Train.csv", 1369), ("DSI1/Test.csv", 348),
                                            ("DSI2/Train.csv", 576), ("DSI2/Test.csv", 348)])
def test_dsi_row_and_column_counts(name: str, rows: int) -> None:
    table = read_public_csv(DATA / name)
    raw = pd.read_csv(DATA / name)
    assert len(table) == rows
    # SURIMI format: AP columns "0" … "156", then LONGITUDE, LATITUDE, ALTITUDE, FLOOR, BUILDINGID.
    assert table.bssids == [str(i) for i in range(157)]
    assert list(table.extras.columns) == ["altitude", "floor", "building"]
    assert table.extras["floor"].tolist() == raw["FLOOR"].astype(int).tolist()  # 1.0 → 1
    assert table.extras["building"].tolist() == [str(int(b)) for b in raw["BUILDINGID"]]
    assert np.array_equal(table.xy[:, 0], raw["LONGITUDE"].to_numpy(float))
    assert np.array_equal(table.xy[:, 1], raw["LATITUDE"].to_numpy(float))
    ap = raw.iloc[:, :157].to_numpy(float)
    assert np.array_equal(np.isnan(table.rssi), ap == 100)  # +100 → NaN, nothing else
    assert np.nanmax(table.rssi) < 0
    assert table.timestamp.tolist() == list(range(rows))  # no TIMESTAMP column → row index


@needs_dsi
def test_dsi_round_trips_through_the_paper_csv(tmp_path: Path) -> None:
    table = read_public_csv(DATA / "DSI2" / "Test.csv")
    back = read_csv(write_csv(table, tmp_path / "t.csv"))
    assert back.bssids == table.bssids
    assert np.array_equal(back.rssi, table.rssi, equal_nan=True)
    assert np.abs(back.xy - table.xy).max() < 5e-5  # 4 decimals


def test_uji_style_columns_timestamp_and_shared_columns(tmp_path: Path) -> None:
    train = tmp_path / "train.csv"
    train.write_text(
        "WAP001,WAP002,WAP003,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,SPACEID,RELATIVEPOSITION,USERID,PHONEID,TIMESTAMP\n"
        "-70,100,-85,-7541.26,4864921.9,2,1,106,2,2,23,1371713733\n"
        "100,-60,100,-7536.62,4864934.2,2,1,106,2,2,23,1371713691\n"
    )
    test = tmp_path / "test.csv"
    test.write_text("WAP002,WAP004,LONGITUDE,LATITUDE,FLOOR,BUILDINGID\n-50,-77,1.5,2.5,0,0\n")
    t = read_public_csv(train)
    assert t.bssids == ["WAP001", "WAP002", "WAP003"]
    assert t.timestamp.tolist() == [1371713733.0, 1371713691.0]
    assert t.xy.tolist() == [[-7541.26, 4864921.9], [-7536.62, 4864934.2]]
    assert list(t.extras.columns) == ["floor", "building", "spaceid", "relativeposition", "userid",
                                      "phoneid"]
    assert t.extras["floor"].tolist() == [2, 2] and t.extras["building"].tolist() == ["1", "1"]
    assert t.extras["spaceid"].tolist() == [106, 106]  # the other metadata as read
    assert np.array_equal(t.rssi, [[-70, np.nan, -85], [np.nan, -60, np.nan]], equal_nan=True)
    pair = read_public([train, test])
    assert [p.table.bssids for p in pair] == [["WAP001", "WAP002", "WAP003", "WAP004"]] * 2
    assert np.array_equal(pair[1].table.rssi, [[np.nan, -50, np.nan, -77]], equal_nan=True)
    assert pair[1].layout.aps == ["WAP002", "WAP004"]


def test_bad_inputs_are_one_line(tmp_path: Path) -> None:
    nopos = tmp_path / "nopos.csv"
    nopos.write_text("WAP001,WAP002,FLOOR\n-70,100,1\n")
    with pytest.raises(InputError, match=r"no LONGITUDE or LATITUDE column") as exc:
        read_public_csv(nopos)
    assert "\n" not in str(exc.value)
    with pytest.raises(InputError, match="no such file"):
        read_public_csv(tmp_path / "missing.csv")
    with pytest.raises(InputError, match="directory"):
        read_public_csv(tmp_path)
    onlypos = tmp_path / "onlypos.csv"
    onlypos.write_text("LONGITUDE,LATITUDE\n1,2\n")
    with pytest.raises(InputError, match="no AP columns"):
        read_public_csv(onlypos)
    text = tmp_path / "text.csv"
    text.write_text("WAP001,LONGITUDE,LATITUDE\nstrong,1,2\n")
    with pytest.raises(InputError, match="non-numeric"):
        read_public_csv(text)


needs_floors = pytest.mark.skipif(not (DATA / "LIB1").is_dir() or not (DATA / "TUT5").is_dir(),
                                  reason="shared LIB1/TUT5 datasets not present")


@needs_floors
@pytest.mark.parametrize(("name", "floors"), [
    ("LIB1/Train.csv", {3: 288, 5: 288}), ("LIB1/Test.csv", {3: 1560, 5: 1560}),
    ("TUT5/Train.csv", {0: 123, 1: 219, 2: 104}), ("TUT5/Test.csv", {0: 186, 1: 692, 2: 104}),
])
def test_multi_floor_sets_give_integer_floors(name: str, floors: dict[int, int]) -> None:
    table = read_public_csv(DATA / name)
    assert table.extras["floor"].dtype == np.int64
    values, counts = np.unique(table.extras["floor"], return_counts=True)
    assert dict(zip(values.tolist(), counts.tolist(), strict=True)) == floors
    assert set(table.extras["building"]) == {"0"}  # one building, BUILDINGID 0.0


def test_text_floor_is_one_line_naming_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("WAP001,LONGITUDE,LATITUDE,FLOOR,BUILDINGID\n-70,1,2,0,1\n-60,1,3,2nd,1\n-50,1,4,1.5,1\n")
    with pytest.raises(InputError) as exc:
        read_public_csv(bad)
    assert str(exc.value) == (f"{bad} line 3 FLOOR: '2nd' is not a floor number "
                              "(an integer from -99 to 999)")
