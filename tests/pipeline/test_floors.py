"""pipeline.floors: floor numbers and building labels, floor events → rows, the rows sidecar."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.floors import (
    FloorEvent,
    RowFloors,
    assign_floors,
    building_values,
    decode_floor_event,
    describe_floors,
    floor_event_data,
    floor_file_name,
    floor_setting,
    floor_values,
    parse_building,
    parse_floor,
    read_row_floors,
)


def test_floor_numbers_from_ints_floats_and_text() -> None:
    got = floor_values([3, "-1", " 2 ", "5.0", 0.0, np.int64(7), "+4"], lambda i: f"row {i}")
    assert got.dtype == np.int64 and got.tolist() == [3, -1, 2, 5, 0, 7, 4]
    assert parse_floor("-99") == -99 and parse_floor(999) == 999


@pytest.mark.parametrize(("value", "shown"), [
    ("abc", "'abc'"), ("2.5", "'2.5'"), ("", "empty"), (float("nan"), "empty"), ("1e9", "'1e9'"),
    (1000, "1000"), (-100, "-100"), (True, "True"), ("inf", "'inf'"), (None, "empty"),
    ("9" * 60, "'" + "9" * 38 + "…"),
])
def test_bad_floor_is_one_line_naming_the_place(value: object, shown: str) -> None:
    with pytest.raises(InputError) as exc:
        floor_values([1, 2, value], lambda i: f"t.csv line {i + 2} FLOOR")
    assert str(exc.value) == f"t.csv line 4 FLOOR: {shown} is not a floor number (an integer from -99 to 999)"


def test_building_labels() -> None:
    got = building_values([0.0, 1, "2.0", " A ", "007", "Library-3", "", float("nan")], str)
    assert got.tolist() == ["0", "1", "2", "A", "007", "Library-3", "", ""]
    assert parse_building("B") == "B"
    for bad in ("", "x" * 33, "a\x1bb"):
        with pytest.raises(InputError, match="is not a building label"):
            parse_building(bad, "--building")


def test_floor_setting_needs_a_floor_for_a_building() -> None:
    assert floor_setting(None, "") == (None, None)
    assert floor_setting("2", "") == (2, None)
    assert floor_setting(-1, "A") == (-1, "A")
    with pytest.raises(InputError, match=r"^--building needs --floor"):
        floor_setting(None, "A", floor_name="--floor", building_name="--building")
    with pytest.raises(InputError, match=r"^--floor: 'abc' is not a floor number"):
        floor_setting("abc", None, floor_name="--floor")


def test_floor_event_round_trip_and_label_fallback() -> None:
    data = floor_event_data(3, "A")
    assert data == '{"floor":3,"building":"A"}'
    assert decode_floor_event(5, "3", data) == FloorEvent(5, 3, "A")
    assert decode_floor_event(5, "-2", "") == FloorEvent(5, -2, None)  # no data: the label
    assert decode_floor_event(5, "", '{"floor": 1, "building": null}') == FloorEvent(5, 1, None)
    with pytest.raises(InputError, match=r"kind floor at t=0.000 s: data is not JSON"):
        decode_floor_event(5, "1", "{nope")
    with pytest.raises(InputError, match=r"'x' is not a floor number"):
        decode_floor_event(5, "x", "")


def test_rows_take_the_latest_event_at_or_before_them() -> None:
    events = [FloorEvent(100, 0, "A"), FloorEvent(300, 1, "A"), FloorEvent(300, 2, "A"),
              FloorEvent(500, -1, None)]
    t = np.array([50, 100, 299, 300, 301, 499, 500, 900])
    # Any order in; of two events with one stamp, the one given later wins (bag order).
    rows = assign_floors(t, reversed(events))
    assert rows is not None and rows.floor.tolist() == [0, 0, 0, 1, 1, 1, -1, -1]
    rows = assign_floors(t, events)  # before the first event: the first event's floor
    assert rows is not None
    assert rows.floor.tolist() == [0, 0, 0, 2, 2, 2, -1, -1]
    assert rows.building is not None and rows.building.tolist() == ["A"] * 6 + ["", ""]
    assert rows.summary() == [{"floor": 0, "building": "A", "rows": 3},
                              {"floor": 2, "building": "A", "rows": 3},
                              {"floor": -1, "building": "", "rows": 2}]
    assert rows.distinct_floors() == [-1, 0, 2]
    assert assign_floors(t, []) is None


def test_rows_without_buildings_have_no_building_column() -> None:
    rows = assign_floors(np.array([1, 2, 3]), [FloorEvent(2, 4)])
    assert rows is not None and rows.building is None
    assert list(rows.columns()) == ["floor"] and rows.summary() == [{"floor": 4, "rows": 3}]
    assert describe_floors(rows.summary()) == "floor 4: 3 rows"
    summary = [{"floor": 0, "building": "A", "rows": 2}, {"floor": 1, "building": "A", "rows": 1},
               {"floor": 0, "building": "B", "rows": 5}]
    assert describe_floors(summary) == ("building A: floor 0: 2 rows, floor 1: 1 row; "
                                        "building B: floor 0: 5 rows")


def test_sidecar_reader(tmp_path: Path) -> None:
    csv = tmp_path / "fp.csv"
    csv.write_text("Timestamp,X_Pos,Y_Pos,a\n0,0,0,-50\n1,1,0,-60\n2,2,0,-70\n")
    assert read_row_floors(csv, np.array([0.0, 1.0, 2.0])) is None  # no sidecar
    side = tmp_path / "fp.rows.csv"
    side.write_text("Timestamp,x\n0,0\n1,1\n2,2\n")
    assert read_row_floors(csv, np.array([0.0, 1.0, 2.0])) is None  # a sidecar without a floor column
    side.write_text("Timestamp,floor,building\n0,3,0\n1,3.0,\n2,-1,B\n")
    rows = read_row_floors(csv, np.array([0.0, 1.0, 2.0]))
    assert isinstance(rows, RowFloors)
    assert rows.floor.tolist() == [3, 3, -1] and rows.building is not None
    assert rows.building.tolist() == ["0", "", "B"]
    with pytest.raises(InputError, match=r"fp.rows.csv: 3 rows but the CSV has 4"):
        read_row_floors(csv, np.arange(4.0))
    side.write_text("Timestamp,floor\n0,3\n1,two\n2,1\n")
    with pytest.raises(InputError, match=r"fp.rows.csv line 3 floor: 'two' is not a floor number"):
        read_row_floors(csv, np.array([0.0, 1.0, 2.0]))


def test_floor_file_names() -> None:
    assert floor_file_name("out/h.png", 3) == Path("out/h.floor3.png")
    assert floor_file_name("h.png", -1) == Path("h.floor-1.png")
