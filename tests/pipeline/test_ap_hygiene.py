"""AP hygiene (issue 12 item 5): rare APs, locally administered BSSIDs and one radio's BSSIDs, in
`fit_spec`, in model.json and through `train` → `evaluate`/`locate`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.features import (
    FeatureSpec,
    fit_spec,
    is_locally_administered,
    match_columns,
    radio_groups,
    scan_row,
)
from pipeline.fingerprints import FingerprintTable, read_csv, write_csv
from pipeline.modeldir import load
from pipeline.options import TrainConfig
from tui.cli import main

RADIO = ["24:de:c6:a1:10:c0", "24:de:c6:a1:10:c1"]  # two SSIDs of one radio
TEST_APS = ["02:1a:11:f0:00:01", "02:1a:11:f0:00:02"]  # adjacent, locally administered, two devices
OTHER = "24:de:c6:a1:10:d0"  # same first five octets, another nibble: the 5 GHz radio
RARE = "50:c7:bf:7a:2c:10"  # heard in one row only


def survey(n: int = 48, seed: int = 0) -> FingerprintTable:
    """Rows on a 6 × 8 grid; RSSI falls off with the distance to each AP's position."""
    rng = np.random.default_rng(seed)
    xy = np.array([(x, y) for x in range(6) for y in range(8)], float)[:n]
    sites = {RADIO[0]: (0, 0), RADIO[1]: (0, 0), TEST_APS[0]: (0, 7), TEST_APS[1]: (5, 0), OTHER: (5, 7),
             RARE: (3, 3)}
    rssi = np.full((len(xy), len(sites)), np.nan)
    for j, (x0, y0) in enumerate(sites.values()):
        d = np.hypot(xy[:, 0] - x0, xy[:, 1] - y0)
        rssi[:, j] = np.round(-40 - 20 * np.log10(np.maximum(d, 0.5)) + rng.normal(0, 1, len(xy)))
    rssi[1:, 5] = np.nan  # RARE: heard once
    return FingerprintTable(np.arange(len(xy), dtype=float), xy, list(sites), rssi)


def test_locally_administered_is_the_0x02_bit_of_a_mac_name() -> None:
    names = ("02:1a:11:f0:00:01", "2A:6f:91:c4:0e:51", "de:4c:88:01:f3:9b", "24:de:c6:a1:10:c0",
             "00:18:0a:31:0a:5e", "17", "WAP001")
    assert [is_locally_administered(b) for b in names] == [True, True, True, False, False, False, False]


def test_radio_groups_need_adjacent_addresses_and_the_same_readings() -> None:
    t = survey()
    assert radio_groups(t.bssids, t.rssi) == [[0, 1], [2], [3], [4], [5]]  # the test APs stay apart
    assert radio_groups(["1", "2"], np.array([[-50.0, -50.0]])) == [[0], [1]]  # no MAC names: alone


def test_fit_spec_hygiene_options() -> None:
    t = survey()
    assert fit_spec(t).bssids == tuple(t.bssids)  # defaults: as before
    assert fit_spec(t).members == ()
    assert RARE not in fit_spec(t, min_rows=2).bssids
    assert fit_spec(t, drop_local=True).bssids == (RADIO[0], RADIO[1], OTHER, RARE)
    grouped = fit_spec(t, group_radios=True, min_rows=2, drop_local=True)
    assert grouped.bssids == (RADIO[0], OTHER)
    assert grouped.members == ((RADIO[0], RADIO[1]), (OTHER,))
    rssi, info = match_columns(grouped, t)
    assert np.array_equal(rssi[:, 0], np.fmax(t.rssi[:, 0], t.rssi[:, 1]))  # the strongest of the radio
    assert (info.matched, info.unknown) == (2, 3)
    row, matched = scan_row(grouped, {RADIO[1]: -61.0, RADIO[0]: -65.0, TEST_APS[0]: -40.0})
    assert matched == 1 and row[0, 0] == -61.0 and np.isnan(row[0, 1])
    with pytest.raises(InputError, match=r"no AP was heard in 100 or more training rows \(--min-ap-rows\)"):
        fit_spec(t, min_rows=100)
    hashed = FingerprintTable(t.timestamp, t.xy, ["02:00:00:00:00:01", "06:00:00:00:00:02"], t.rssi[:, :2])
    with pytest.raises(InputError, match="every AP left is a locally administered BSSID"):
        fit_spec(hashed, drop_local=True)


def test_spec_members_round_trip_and_old_specs_read_as_before() -> None:
    spec = fit_spec(survey(), group_radios=True)
    assert FeatureSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    plain = fit_spec(survey()).to_dict()
    assert "members" not in plain and FeatureSpec.from_dict(plain).members == ()
    assert TrainConfig.from_dict({"model": "knn"}).hygiene is False


def test_hygiene_goes_through_train_model_json_evaluate_and_locate(tmp_path: Path, capsys) -> None:
    train_csv = write_csv(survey(seed=1), tmp_path / "train.csv")
    model = tmp_path / "m"
    assert main(["train", str(train_csv), "-o", str(model), "--model", "wknn", "--test-fraction", "0",
                 "--min-ap-rows", "2", "--drop-local-bssids", "--group-radios"]) == 0
    printed = capsys.readouterr().out
    assert "  AP hygiene: 6 AP columns → 2 features (2 BSSIDs merged into radios)\n" in printed
    data = json.loads((model / "model.json").read_text())
    assert data["features"]["bssids"] == [RADIO[0], OTHER]
    assert data["features"]["members"] == [RADIO, [OTHER]]
    assert {k: data["training"][k] for k in ("min_ap_rows", "drop_local_bssids", "group_radios")} == \
        {"min_ap_rows": 2, "drop_local_bssids": True, "group_radios": True}
    assert data["ap_hygiene"] == {"ap_columns": 6, "features": 2, "grouped_bssids": 2}
    # A second visit where only the radio's second BSSID was heard: it still reads the radio's feature.
    visit = survey(seed=2)
    visit.rssi[:, 0] = np.nan
    test_csv = write_csv(visit, tmp_path / "test.csv")
    capsys.readouterr()
    assert main(["evaluate", str(model), str(test_csv), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    loc = load(model)
    want = loc.predict_rssi(np.column_stack([visit.rssi[:, 1], visit.rssi[:, 4]]))
    got, info = loc.predict_table(read_csv(test_csv))
    assert info.matched == 2 and np.allclose(got, want)
    assert report["vs_labels"]["mean"] == pytest.approx(np.hypot(*(want - visit.xy).T).mean(), abs=1e-9)
    xy, matched = loc.predict_scan({RADIO[1]: float(visit.rssi[5, 1]), OTHER: float(visit.rssi[5, 4])})
    assert matched == 2 and np.allclose(xy, want[5])


@pytest.mark.parametrize("model", ["wknn", pytest.param("auto", marks=pytest.mark.slow)])
def test_hygiene_holdout_and_refit(model: str) -> None:
    from pipeline.trainrun import run_training

    cfg = TrainConfig(model=model, group_radios=True, drop_local_bssids=True, folds=3, epochs=3, patience=1)
    run = run_training(survey(seed=3), cfg, test_fraction=0.25)
    assert run.report["refit"]["rows"] == 48
    assert run.localizer.spec.member_names() == (tuple(RADIO), (OTHER,), (RARE,))  # the refit model
    assert run.experiments[0].localizer.spec.member_names()[0] == tuple(RADIO)  # the held-out one


def test_a_bad_min_ap_rows_is_one_line(tmp_path: Path, capsys) -> None:
    from tests.reliability.test_reliability_floors import one_line

    csv = write_csv(survey(), tmp_path / "t.csv")
    line = one_line(["train", str(csv), "-o", str(tmp_path / "m"), "--min-ap-rows", "0"], capsys)
    assert line.endswith("minimum AP rows (--min-ap-rows) must be in [1, 1000000], got 0")
