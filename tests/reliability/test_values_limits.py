"""Impossible values (issue 11, item 5): one table of valid ranges (`pipeline.limits`); a user's
CSV or public dataset with a value outside it is refused naming row and column; a bag's impossible
values are excluded and counted; `--json` of every verb is strict JSON."""

from __future__ import annotations

import ast
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline import limits
from pipeline.datasets import read_public_csv
from pipeline.errors import InputError
from pipeline.fingerprints import read_csv
from tests.pipeline import bagfactory as bf
from tui.cli import main

ROOT = Path(__file__).resolve().parents[2]
BSSIDS = ("aa:bb:cc:00:00:01", "aa:bb:cc:00:00:02")
HEADER = "Timestamp,X_Pos,Y_Pos," + ",".join(BSSIDS)
ROWS = ["1707935831.6001,1.0000,2.0000,-50,-70", "1707935832.6001,1.5000,2.5000,,-72",
        "1707935833.6001,2.0000,3.0000,-55,", "1707935834.6001,2.5000,3.5000,-60,-75"]


def strict(text: str) -> Any:
    def refuse(token: str) -> Any:
        raise ValueError(f"bare {token} is not JSON")

    return json.loads(text, parse_constant=refuse)


def csv_with(tmp_path: Path, row: int, col: int, value: str, name: str = "fp.csv") -> Path:
    rows = [r.split(",") for r in ROWS]
    rows[row][col] = value
    p = tmp_path / name
    p.write_text("\n".join([HEADER, *(",".join(r) for r in rows)]) + "\n")
    return p


def test_the_limits_table() -> None:
    assert limits.RSSI.ok([-127, -50.5, 0, np.nan, 0.5, -127.5, np.inf, 32767, -32768]).tolist() == \
        [True, True, True, False, False, False, False, False, False]
    assert limits.RECORDED_RSSI.ok([-1, 0, -127, -128]).tolist() == [True, False, True, False]
    assert limits.FREQUENCY.ok([2412, 2484, 4920, 5180, 5955, 7115, 0, 915, 2399, 3000, 7200, 60480,
                                4294967295]).tolist() == [True] * 6 + [False] * 7
    assert limits.TIMESTAMP.ok([0, 1.7e9, 9.2e9, -1e-9, 1e308, np.nan]).tolist() == [True] * 3 + [False] * 3
    assert limits.COORDINATE.ok([-7541.26, 4864921.9, 1e308, -np.inf]).tolist() == [True, True, False, False]
    assert limits.RECORDED_RSSI.contains(-40) and not limits.RECORDED_RSSI.contains(math.nan)
    assert limits.FREQUENCY.describe() == "2400 … 2500 or 4900 … 7125 MHz"
    for name in ("0", "156", "WAP001", "wap520", "AA:bb:CC:00:11:22", "02:5e:aa:10:00:01"):
        assert limits.is_ap_name(name), name
    for name in ("", "router", "aa:bb:cc:dd:ee:f", "aa-bb-cc-dd-ee-ff", "aa:bb:cc:dd:ee:ff.1", "1.5",
                 "aa:bb:cc\x00:dd:ee:ff", " aa:bb:cc:dd:ee:ff"):
        assert not limits.is_ap_name(name), name


def test_the_docs_table_matches_the_limits() -> None:
    doc = (ROOT / "docs" / "pipeline.md").read_text(encoding="utf-8")
    for lim in limits.LIMITS:
        assert lim.describe() in doc, lim.describe()
    assert f"{limits.COORDINATE_SPAN_M:g} m" in doc


@pytest.mark.parametrize(("row", "col", "value", "shown"), [
    (1, 3, "5", "RSSI 5 dBm"), (2, 3, "inf", "RSSI inf dBm"), (0, 4, "1e308", "RSSI 1e+308 dBm"),
    (3, 4, "-200", "RSSI -200 dBm"), (2, 1, "1e308", "coordinate 1e+308 m"),
    (1, 2, "-inf", "coordinate -inf m"),
    (3, 0, "-5", "timestamp -5 s"), (0, 0, "1e308", "timestamp 1e+308 s"), (2, 2, "nan", "empty"),
])
def test_read_csv_refuses_an_impossible_value_naming_row_and_column(tmp_path: Path, row: int, col: int,
                                                                    value: str, shown: str) -> None:
    path = csv_with(tmp_path, row, col, value)
    with pytest.raises(InputError) as exc:
        read_csv(path)
    msg = str(exc.value)
    column = HEADER.split(",")[col]
    assert msg.startswith(f"{path}: row {row + 1} (line {row + 2}), column '{column}': {shown}"), msg
    assert "\n" not in msg


def test_read_csv_counts_the_other_bad_values_and_accepts_zero_dbm(tmp_path: Path) -> None:
    rows = [r.split(",") for r in ROWS]
    rows[0][3], rows[1][4], rows[3][3] = "3", "1e308", "inf"
    p = tmp_path / "many.csv"
    p.write_text("\n".join([HEADER, *(",".join(r) for r in rows)]) + "\n")
    with pytest.raises(InputError, match=r"row 1 \(line 2\), column 'aa:bb:cc:00:00:01': RSSI 3 dBm .*; "
                                         r"2 more value\(s\) out of range$"):
        read_csv(p)
    table = read_csv(csv_with(tmp_path, 0, 3, "0", "zero.csv"))  # phone datasets clamp to 0 dBm
    assert table.rssi[0, 0] == 0.0


def test_read_csv_refuses_a_table_wider_than_a_building(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"column 'X_Pos' spans 2999 m \(1 at row 1 \(line 2\) to 3000 at "
                                         r"row 4 \(line 5\)\), more than the 2000 m"):
        read_csv(csv_with(tmp_path, 3, 1, "3000"))
    assert len(read_csv(csv_with(tmp_path, 3, 1, "1999", "ok.csv"))) == 4


def test_train_refuses_inf_rssi_instead_of_nan_metrics(tmp_path: Path, capsys) -> None:
    path = csv_with(tmp_path, 1, 3, "inf")
    assert main(["train", str(path), "-o", str(tmp_path / "m"), "--model", "knn", "--json"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.count("\n") == 1
    assert "row 2 (line 3), column 'aa:bb:cc:00:00:01': RSSI inf dBm" in out.err
    assert not (tmp_path / "m").exists()


UJI = ("WAP001,WAP002,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,TIMESTAMP\n"
       "-70,100,-7541.26,4864921.9,2,1,1371713733\n"
       "100,-60,-7536.62,4864934.2,2,1,1371713691\n"
       "-65,-61,-7539.10,4864925.0,2,1,1371713700\n")


@pytest.mark.parametrize(("row", "col", "value", "shown"), [
    (1, 1, "5", "RSSI 5 dBm"), (0, 0, "-inf", "RSSI -inf dBm"), (2, 2, "1e308", "coordinate 1e+308 m"),
    (1, 3, "nan", "empty"), (2, 6, "-1", "timestamp -1 s"), (0, 6, "inf", "timestamp inf s"),
])
def test_public_import_refuses_an_impossible_value(tmp_path: Path, row: int, col: int, value: str,
                                                   shown: str) -> None:
    lines = UJI.splitlines()
    cells = lines[row + 1].split(",")
    cells[col] = value
    lines[row + 1] = ",".join(cells)
    path = tmp_path / "uji.csv"
    path.write_text("\n".join(lines) + "\n")
    column = lines[0].split(",")[col]
    where = re.escape(f"{path}: row {row + 1} (line {row + 2}), column '{column}': {shown}")
    with pytest.raises(InputError, match=where):
        read_public_csv(path)


def test_public_import_keeps_its_real_coordinates_and_zero_dbm(tmp_path: Path) -> None:
    path = tmp_path / "uji.csv"
    path.write_text(UJI.replace("-70,100", "0,100"))
    table = read_public_csv(path)  # UTM-like LATITUDE ≈ 4.86e6 m and 0 dBm are valid
    assert table.xy[0].tolist() == [-7541.26, 4864921.9] and table.rssi[0, 0] == 0.0


# --- recorded data: excluded and counted --------------------------------------------------------
def _bag(tmp_path: Path, mutate) -> Path:
    survey = bf.make_survey(duration_s=12.0, seed=4, n_aps=4)
    mutate(survey)
    return bf.write_bag(tmp_path / "bag", survey)


@pytest.mark.parametrize(("field", "values", "key"), [
    (3, (32767, 0, -32768), "observations_rssi"),
    (2, (0, 915, 60480), "observations_frequency"),
])
def test_export_excludes_and_counts_impossible_bag_values(tmp_path: Path, capsys, field: int,
                                                          values: tuple[float, ...], key: str) -> None:
    def mutate(survey) -> None:
        for k, i in enumerate(range(0, len(survey.scans), 3)):
            b = list(survey.scans[i][3][0])
            b[field] = values[k % len(values)]
            survey.scans[i][3][0] = tuple(b)

    bag = _bag(tmp_path, mutate)
    n_bad = len(range(0, len(bf.make_survey(duration_s=12.0, seed=4, n_aps=4).scans), 3))
    out = tmp_path / "out"
    assert main(["export", str(bag), "-o", str(out / "fp.csv")]) == 0
    text = capsys.readouterr().out
    assert f"excluded: {n_bad} impossible value(s)" in text
    assert "note: excluded as impossible (docs/pipeline.md, Valid ranges): " in text
    survey = strict((out / "fp.survey.json").read_text())
    zeros = {"scans_stamp": 0, "observations_rssi": 0, "observations_frequency": 0, "poses": 0}
    assert survey["excluded_values"] == {**zeros, key: n_bad}
    assert any(n.startswith("excluded as impossible") for n in survey["notes"])
    table = read_csv(out / "fp.csv")
    heard = table.rssi[~np.isnan(table.rssi)]
    assert heard.size and heard.max() <= -1 and heard.min() >= -127
    aps = (out / "fp.aps.csv").read_text().splitlines()[1:]
    assert all(int(a.split(",")[2]) in (2412, 2437, 2462) for a in aps)
    # The bag is read as recorded each time: the same counts again.
    assert main(["export", str(bag), "-o", str(tmp_path / "again" / "fp.csv"), "--json"]) == 0
    assert strict(capsys.readouterr().out)["excluded_values"][key] == n_bad


def test_export_excludes_impossible_poses_and_negative_scan_stamps(tmp_path: Path, capsys) -> None:
    def mutate(survey) -> None:
        survey.odom.x[[40, 41, 120]] = (np.nan, 1e308, np.inf)

    survey = bf.make_survey(duration_s=12.0, seed=4, n_aps=4)
    mutate(survey)
    end, _start, _e, bss = survey.scans[2]
    before_epoch = [(b, s, f, r, -7_100_000_000) for b, s, f, r, _ in bss]
    neg = [("/wifi/scan", "wifi_survey_msgs/msg/WifiScan", end + 1,
            bf.wifi_scan(-7_000_000_000, -7_400_000_000, before_epoch))]
    bag = bf.write_bag(tmp_path / "bag", survey, extra=neg)
    out = tmp_path / "out"
    assert main(["export", str(bag), "-o", str(out / "fp.csv"), "--json"]) == 0
    data = strict(capsys.readouterr().out)
    assert data["excluded_values"]["poses"] == 3 and data["excluded_values"]["scans_stamp"] == 1
    assert data["scans_total"] == len(survey.scans)  # the extra, negative-stamp scan is not among them
    table = read_csv(out / "fp.csv")
    assert np.isfinite(table.xy).all() and np.abs(table.xy).max() < 20


def test_export_refuses_a_bag_whose_every_observation_is_impossible(tmp_path: Path, capsys) -> None:
    def mutate(survey) -> None:
        for _e, _s, _e2, bss in survey.scans:
            bss[:] = [(b, s, f, 32767.0, seen) for b, s, f, _r, seen in bss]

    bag = _bag(tmp_path, mutate)
    assert main(["export", str(bag), "-o", str(tmp_path / "out" / "fp.csv")]) == 2
    err = capsys.readouterr().err
    assert "no usable WiFi observation on /wifi/scan" in err and "RSSI outside -127 … -1 dBm" in err
    assert not (tmp_path / "out").exists()


# --- --json is strict JSON ----------------------------------------------------------------------
def test_print_json_writes_null_for_non_finite_numbers_and_says_where(capsys) -> None:
    from tui.jsonout import print_json

    print_json({"vs_labels": {"rmse": float("nan"), "n": np.int64(3)}, "p": [np.float32(1.5), -np.inf],
                "ssid": "\x1b[2J", "path": Path("/x")})
    out = capsys.readouterr()
    assert strict(out.out) == {"vs_labels": {"rmse": None, "n": 3}, "p": [1.5, None], "ssid": "\x1b[2J",
                               "path": "/x"}
    assert "\x1b" not in out.out  # ASCII JSON: the escape is \u001b text
    assert out.err == "warning: not a finite number, printed as null: $.vs_labels.rmse, $.p[1]\n"
    print_json({"a": 1}, lines=True)
    assert capsys.readouterr().out == '{"a": 1}\n'


def test_evaluate_json_stays_strict_when_a_metric_is_nan(tmp_path: Path, capsys, monkeypatch) -> None:
    path = tmp_path / "fp.csv"
    path.write_text("\n".join([HEADER, *ROWS]) + "\n")
    assert main(["train", str(path), "-o", str(tmp_path / "m"), "--model", "knn", "--test-fraction", "0",
                 "--json"]) == 0
    strict(capsys.readouterr().out)
    from pipeline import evaluate as ev

    real = ev.Evaluation.to_dict
    monkeypatch.setattr(ev.Evaluation, "to_dict", lambda self: {**real(self), "mae": float("nan")})
    assert main(["evaluate", str(tmp_path / "m"), str(path), "--json"]) == 0
    out = capsys.readouterr()
    assert strict(out.out)["mae"] is None and "$.mae" in out.err


def test_every_verb_prints_json_through_the_shared_helper() -> None:
    """No verb calls json.dump/json.dumps itself (they wrote bare NaN): all go through print_json."""
    offenders, users = [], []
    for py in sorted((ROOT / "tui" / "commands").glob("*.py")):
        text = py.read_text(encoding="utf-8")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Call) and ast.unparse(node.func) in ("json.dump", "json.dumps"):
                offenders.append(f"{py.name}:{node.lineno}")
        if '"--json"' in text:
            users.append(py.name)
            assert "print_json(" in text, py.name
    assert not offenders, offenders
    assert len(users) >= 11
