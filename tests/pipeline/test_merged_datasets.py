"""Several surveys as one dataset (issue 12, item 2): session names, the union of the APs, the
merged export of several bags, and the sidecars named after the CSV (with the old names still read)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.dataset import find_sidecar, merge_datasets, read_dataset, read_datasets, session_names
from pipeline.errors import InputError
from pipeline.export import export_bag, export_bags
from pipeline.fingerprints import FingerprintTable, concat_tables, read_csv
from tests.pipeline import bagfactory as bf

NS = 1_000_000_000


def table(bssids: list[str], rssi: list[list[float]], t0: float = 100.0, **extras: list) -> FingerprintTable:
    n = len(rssi)
    xy = np.column_stack([np.arange(n), np.zeros(n)]).astype(float)
    values = np.array(rssi, float).reshape(n, len(bssids))
    return FingerprintTable(t0 + np.arange(n, dtype=float), xy, bssids, values, pd.DataFrame(extras))


def test_session_names_tell_files_of_one_name_apart(tmp_path: Path) -> None:
    names = session_names([tmp_path / "run1.csv", tmp_path / "run2.CSV", tmp_path / "bag"])
    assert names == ["run1", "run2", "bag"]
    assert session_names([tmp_path / "a" / "run2.csv", tmp_path / "b" / "run2.csv", tmp_path / "c.csv"]) == [
        "a/run2", "b/run2", "c"]
    names = session_names([tmp_path / "x" / "a" / "s.db3", tmp_path / "y" / "a" / "s.db3"])
    assert names == ["x/a/s", "y/a/s"]
    # one folder, one name, two suffixes: only the full paths differ
    assert session_names([tmp_path / "run.csv", tmp_path / "run.db3"]) == [
        str((tmp_path / "run.csv").resolve()), str((tmp_path / "run.db3").resolve())]
    with pytest.raises(InputError, match=r"run1\.csv is given twice"):
        session_names([tmp_path / "run1.csv", tmp_path / "." / "run1.csv"])


def test_concat_tables_is_the_union_of_the_aps_in_first_heard_order() -> None:
    a = table(["ap1", "ap2"], [[-50, -60], [-51, np.nan]], floor_like=[1, 2])
    b = table(["ap3", "ap1"], [[-70, -40]], t0=500.0)
    merged = concat_tables([a, b])
    assert merged.bssids == ["ap1", "ap2", "ap3"]
    nan = np.nan
    np.testing.assert_array_equal(merged.rssi, [[-50, -60, nan], [-51, nan, nan], [-40, nan, -70]])
    assert merged.timestamp.tolist() == [100.0, 101.0, 500.0]
    assert merged.extras["floor_like"].tolist()[:2] == [1, 2] and np.isnan(merged.extras["floor_like"][2])


def test_merge_datasets_names_every_row_and_keeps_a_merged_csvs_own_sessions() -> None:
    one = table(["ap1"], [[-50], [-52]], session=["bag", "bag"])  # an export of one bag
    several = table(["ap2"], [[-60], [-61], [-62]], session=["s1", "s2", "s2"])  # of two bags
    plain = table(["ap1"], [[-70]])  # no sidecar
    merged = merge_datasets([one, several, plain], ["run1", "all", "imported"])
    assert merged.extras["session"].tolist() == ["run1", "run1", "all:s1", "all:s2", "all:s2", "imported"]
    assert merged.extras.columns[0] == "session"
    with pytest.raises(InputError, match=r"^a label\(s\) each row's floor but b do\(es\) not"):
        merge_datasets([table(["ap1"], [[-50]], floor=["1"]), table(["ap1"], [[-50]])], ["a", "b"])


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two surveys of the room in one frame: 4 and 6 APs (the first 4 shared), a day apart."""
    d = tmp_path_factory.mktemp("bags")
    return [bf.write_bag(d / "mon" / "bag", bf.make_survey(12.0, seed=1, n_aps=4)),
            bf.write_bag(d / "tue" / "bag",
                         bf.make_survey(10.0, seed=2, n_aps=6, t0_ns=bf.T0_NS + 86_400 * NS))]


def test_export_of_two_bags_is_their_two_exports_merged(bags: list[Path], tmp_path: Path) -> None:
    singles = [export_bag(b, tmp_path / "single" / f"{i}" / "fp.csv") for i, b in enumerate(bags)]
    res = export_bags(bags, tmp_path / "all" / "floor0.csv")
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == [
        "floor0.aps.csv", "floor0.csv", "floor0.rows.csv", "floor0.survey.json"]
    merged = read_dataset(res.paths["csv"])
    n1, n2 = (len(s.table) for s in singles)
    assert len(merged) == n1 + n2 and merged.bssids[:4] == singles[0].table.bssids  # the first survey's order
    assert set(merged.bssids) == {f"aa:bb:cc:00:00:{k:02x}" for k in range(6)}
    for rows, single in ((slice(0, n1), singles[0]), (slice(n1, n1 + n2), singles[1])):
        back = read_csv(single.paths["csv"])
        cols = [merged.bssids.index(b) for b in back.bssids]
        np.testing.assert_array_equal(merged.rssi[rows][:, cols], back.rssi)
        others = np.setdiff1d(np.arange(len(merged.bssids)), cols)
        assert np.isnan(merged.rssi[rows][:, others]).all()  # an AP of the other survey: not heard
        np.testing.assert_allclose(merged.xy[rows], back.xy, atol=5e-5)
        np.testing.assert_allclose(merged.timestamp[rows], back.timestamp, atol=5e-5)
    assert merged.extras["session"].tolist() == ["mon/bag"] * n1 + ["tue/bag"] * n2
    # aps.csv over both surveys: times_seen is the rows each AP was heard in
    aps = pd.read_csv(res.paths["aps"])
    assert aps["bssid"].tolist() == merged.bssids
    assert aps["times_seen"].tolist() == (~np.isnan(merged.rssi)).sum(axis=0).tolist()
    s = json.loads(res.paths["survey"].read_text())
    one = [json.loads(x.paths["survey"].read_text()) for x in singles]
    assert (s["csv"], s["rp_count"], s["aps"]) == ("floor0.csv", n1 + n2, 6)
    assert [x["session"] for x in s["sessions"]] == ["mon/bag", "tue/bag"]
    assert s["source_bags"] == [str(b.resolve()) for b in bags] and s["source_bag"] is None
    assert s["duration_s"] == pytest.approx(one[0]["duration_s"] + one[1]["duration_s"])
    assert s["scans_total"] == one[0]["scans_total"] + one[1]["scans_total"]
    assert s["pose_source"] == "tf" and s["sessions"][1]["rp_count"] == n2
    errs = pd.read_csv(res.paths["rows"])["err_m"]
    assert s["ground_truth"]["err_mean_m"] == pytest.approx(errs.mean())


def test_export_of_several_bags_refuses_one_twice_and_names_the_bad_one(bags: list[Path], tmp_path: Path
                                                                        ) -> None:
    with pytest.raises(InputError, match="is given twice"):
        export_bags([bags[0], bags[0]], tmp_path / "x.csv")
    with pytest.raises(InputError, match=r"^no such bag: \S*missing$"):  # it names the bag already
        export_bags([bags[0], tmp_path / "missing"], tmp_path / "x.csv")
    noposes = bf.write_bag(tmp_path / "noposes", bf.make_survey(3.0), topics=["/wifi/scan"])
    with pytest.raises(InputError, match=r"noposes has no usable pose source"):  # which of the bags
        export_bags([bags[0], noposes], tmp_path / "x.csv")
    with pytest.raises(InputError, match=r"^\S*mon/bag: no WiFi scan"):  # an alignment's error: prefixed
        export_bags(bags, tmp_path / "x.csv", max_gap_s=1e-9)
    assert not (tmp_path / "x.csv").exists()


def test_read_datasets_of_two_csvs_of_one_name(bags: list[Path], tmp_path: Path) -> None:
    csvs = [export_bag(b, tmp_path / d / "run.csv").paths["csv"]
            for b, d in zip(bags, ("a", "b"), strict=True)]
    merged = read_datasets(csvs)
    n1 = len(read_csv(csvs[0]))
    assert merged.extras["session"].tolist() == ["a/run"] * n1 + ["b/run"] * (len(merged) - n1)
    assert {"true_x", "err_m", "dt_s"} <= set(merged.extras.columns)
    assert read_datasets(csvs[:1]).extras["session"].tolist() == ["bag"] * n1  # one CSV: as it is


def test_old_fixed_name_sidecars_are_still_found(bags: list[Path], tmp_path: Path) -> None:
    res = export_bag(bags[0], tmp_path / "old" / "fp.csv")
    for kind, legacy in (("aps", "aps.csv"), ("survey", "survey.json")):  # what older exports wrote
        res.paths[kind].rename(tmp_path / "old" / legacy)
    assert find_sidecar(res.paths["csv"], "aps") == tmp_path / "old" / "aps.csv"
    assert find_sidecar(res.paths["csv"], "survey") == tmp_path / "old" / "survey.json"
    other = tmp_path / "old" / "other.csv"  # the folder's old sidecars are fp.csv's, not other.csv's
    assert find_sidecar(other, "aps") is None
    export_bag(bags[1], other)
    assert find_sidecar(other, "aps") == tmp_path / "old" / "other.aps.csv"
    assert find_sidecar(res.paths["csv"], "aps") == tmp_path / "old" / "aps.csv"
