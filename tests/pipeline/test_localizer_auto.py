"""The wave-2 localizer: honest splits, tuned KNN, floors/buildings, `--model auto`, model format v2."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest

from pipeline.auto import TURNOVER_APS, turnover
from pipeline.errors import InputError
from pipeline.evaluate import evaluate, holdout_experiment
from pipeline.fingerprints import FingerprintTable
from pipeline.floors import places_of
from pipeline.knn import KNNRegressor, vote
from pipeline.metrics import competition_errors, place_metrics
from pipeline.modeldir import CANDIDATES_CSV, load, save
from pipeline.splits import grouped_folds, location_labels, make_split
from pipeline.train import TrainConfig, train_localizer
from tests.pipeline.test_model_synth import synthetic_table

QUICK_AUTO = TrainConfig(model="auto", epochs=4, patience=2, folds=3)


def repeated_scans(n_points: int = 30, scans: int = 20, seed: int = 0) -> FingerprintTable:
    """A public-dataset-like survey: `scans` noisy scans at each of `n_points` reference points."""
    rng = np.random.default_rng(seed)
    base = synthetic_table(n_points, 12, seed=seed, noise_db=0.0)
    rows = np.repeat(np.arange(n_points), scans)
    rssi = base.rssi[rows] + rng.normal(0, 2.0, (len(rows), 12))
    stamps = np.arange(len(rows), dtype=float)
    return FingerprintTable(stamps, base.xy[rows].copy(), base.bssids, np.round(rssi))


def two_buildings(n: int = 160, seed: int = 1) -> FingerprintTable:
    """Two buildings 300 m apart, two floors each; each floor hears its own APs loudest."""
    rng = np.random.default_rng(seed)
    parts = []
    for b, (ox, oy) in enumerate(((0.0, 0.0), (300.0, 0.0))):
        for floor in (0, 1):
            t = synthetic_table(n // 4, 6, seed=seed + 10 * b + floor)
            rssi = np.full((len(t), 24), np.nan)
            col = 12 * b + 6 * floor
            rssi[:, col:col + 6] = t.rssi
            other = 12 * b + 6 * (1 - floor)  # the other floor's APs, 15 dB weaker through the slab
            rssi[:, other:other + 6] = t.rssi - 15 + rng.normal(0, 2, t.rssi.shape)
            extras = pd.DataFrame({"floor": floor, "building": f"B{b}"}, index=range(len(t)))
            parts.append((t.xy + np.array([ox, oy]), rssi, extras))
    xy = np.vstack([p[0] for p in parts])
    rssi = np.vstack([p[1] for p in parts])
    rssi[rssi < -92] = np.nan
    extras = pd.concat([p[2] for p in parts], ignore_index=True)
    bssids = [f"02:00:00:00:01:{j:02x}" for j in range(24)]
    return FingerprintTable(np.arange(len(xy), dtype=float), xy, bssids, rssi, extras)


def test_distances_are_the_textbook_definitions() -> None:
    train = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 0.0], [0.5, 0.5, 0.5]])
    q = np.array([[1.0, 1.0, 1.0]])
    pos = np.zeros((3, 2))
    for metric, expect in (
        ("euclidean", np.sqrt(((train - q) ** 2).sum(1))),
        ("manhattan", np.abs(train - q).sum(1)),
        ("braycurtis", np.abs(train - q).sum(1) / np.abs(train + q).sum(1)),
    ):
        d = KNNRegressor(k=3, metric=metric).fit(train, pos).distances(q)[0]
        np.testing.assert_allclose(d, expect, rtol=1e-6)
    with pytest.raises(ValueError, match="unknown distance"):
        KNNRegressor(metric="cosine").fit(train, pos)


def test_vote_is_weighted_and_breaks_ties_towards_the_nearest() -> None:
    labels = np.array([[3, 5, 5], [7, 9, 9]])
    dist = np.array([[0.1, 1.0, 1.0], [1.0, 1.0, 1.0]])
    assert vote(labels, dist, weighted=True).tolist() == [3, 9]  # 10 > 2; 2 of 3 equal weights
    assert vote(labels, dist, weighted=False).tolist() == [5, 9]
    assert vote(np.array([[4, 2]]), np.array([[1.0, 1.0]]), weighted=False).tolist() == [4]


def test_grouped_folds_never_split_a_group() -> None:
    labels = np.repeat(np.arange(23), 7)
    folds = grouped_folds(labels, 5, seed=3)
    assert len(folds) == 5
    seen = np.concatenate([va for _, va in folds])
    assert sorted(seen.tolist()) == list(range(len(labels)))  # every row validated exactly once
    for tr, va in folds:
        assert not set(labels[tr]) & set(labels[va])
    assert [va.tolist() for _, va in folds] == [va.tolist() for _, va in grouped_folds(labels, 5, seed=3)]
    assert [va.tolist() for _, va in folds] != [va.tolist() for _, va in grouped_folds(labels, 5, seed=4)]


def test_random_split_flatters_repeated_scans_and_says_so() -> None:
    table = repeated_scans()
    knn = TrainConfig(model="knn", k=3)
    rnd = holdout_experiment(table, knn, "random", split_seed=1)
    loc = holdout_experiment(table, knn, "location", split_seed=1)
    assert rnd.split.describe()["optimistic"] and not loc.split.describe()["optimistic"]
    groups = location_labels(table.xy)
    assert not set(groups[loc.split.train]) & set(groups[loc.split.test])
    # near-duplicates on both sides: the random split's error is a fraction of the honest one
    assert rnd.evaluation.metrics.mean < 0.35 * loc.evaluation.metrics.mean


def test_competition_error_and_place_metrics_by_hand() -> None:
    e2d = np.array([1.0, 2.0, 3.0, 4.0])
    floor_t, floor_p = np.array([0, 1, 2, 0]), np.array([0, 2, 0, 0])
    bld_t, bld_p = np.array(["A", "A", "B", "B"]), np.array(["A", "B", "B", "B"])
    np.testing.assert_allclose(competition_errors(e2d, floor_t, floor_p, bld_t, bld_p), [1, 56, 11, 4])
    m = place_metrics(e2d, floor_t, floor_p, bld_t, bld_p)
    assert m.floor_hit_rate == 0.5 and m.building_hit_rate == 0.75 and m.competition_mean == 18.0


def test_turnover_removes_whole_aps_and_some_detections() -> None:
    rssi = np.full((400, 50), -60.0)
    out = turnover(rssi, seed=2)
    gone = np.isnan(out).all(axis=0)
    assert 0.05 < gone.mean() < 2 * TURNOVER_APS
    kept = out[:, ~gone]
    assert 0.05 < np.isnan(kept).mean() < 0.2
    np.testing.assert_array_equal(np.isnan(out), np.isnan(turnover(rssi, seed=2)))


def test_floor_labels_must_be_integers() -> None:
    t = synthetic_table(20, 4, seed=2)
    t.extras = pd.DataFrame({"floor": ["1"] * 10 + ["ground"] + ["2"] * 9})
    with pytest.raises(InputError, match=r"line 12 floor: 'ground' is not a floor number"):
        places_of(t)
    t.extras = pd.DataFrame({"FLOOR": [1.0] * 20, "BUILDINGID": [0] * 19 + [1.0]})
    p = places_of(t)
    assert p.floor.tolist() == [1] * 20 and p.building.tolist() == ["0"] * 19 + ["1"]


def test_buildings_are_never_averaged_and_floors_are_found(tmp_path) -> None:
    table = two_buildings()
    split = make_split("block", table.xy, 0.25, 3, place_keys=places_of(table).keys(len(table)))
    loc = train_localizer(table.subset(split.train), TrainConfig(model="wknn", k=4))
    test = table.subset(split.test)
    ev = evaluate(loc, test)
    assert ev.metrics.max < 30  # one (x, y) regression over both buildings would land ~150 m off
    assert ev.metrics_places.building_hit_rate == 1.0 and ev.metrics_places.floor_hit_rate >= 0.95
    save(loc, tmp_path / "m")
    again = load(tmp_path / "m")
    a, b = loc.predict_table_full(test)[0], again.predict_table_full(test)[0]
    np.testing.assert_array_equal(a.xy, b.xy)
    assert a.floor.tolist() == b.floor.tolist() and a.building.tolist() == b.building.tolist()
    other = test.subset(np.arange(10))
    other.extras = pd.DataFrame({"floor": [0] * 10, "building": ["C"] * 10})
    with pytest.raises(InputError, match="another building"):
        evaluate(again, other)


def test_auto_is_deterministic_stores_its_candidates_and_round_trips(tmp_path) -> None:
    table = synthetic_table(120, 10, seed=9, path="lawnmower")
    a = train_localizer(table, QUICK_AUTO)
    b = train_localizer(table, QUICK_AUTO)
    pa, _ = a.predict_table(table)
    np.testing.assert_array_equal(pa, b.predict_table(table)[0])
    sel = a.meta["selection"]
    scores = [c["score_m"] for c in sel["candidates"]]
    assert scores == sorted(scores) and sum(c["chosen"] for c in sel["candidates"]) == 1
    assert sel["candidates"][0]["chosen"] and sel["chosen"] == sel["candidates"][0]["candidate"]
    families = {c["family"] for c in sel["candidates"]}
    assert {"knn", "dnn", "gp", "blend"} <= families
    assert sel["cv"]["groups"] == "block + pass"  # a continuous survey: its passes are folds too
    save(a, tmp_path / "m")
    frame = pd.read_csv(tmp_path / "m" / CANDIDATES_CSV)
    assert list(frame.columns[:4]) == ["candidate", "family", "score_m", "cv_mean_m"]
    assert len(frame) == len(sel["candidates"]) and frame["chosen"].sum() == 1
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    assert meta["kind"] == "auto" and meta["version"] == 2 and "_selection" not in meta
    json.loads(io.StringIO((tmp_path / "m" / "model.json").read_text()).read(), parse_constant=_no_nan)
    np.testing.assert_array_equal(pa, load(tmp_path / "m").predict_table(table)[0])


def _no_nan(token: str) -> float:
    raise AssertionError(f"model.json holds {token}")


def test_gp_radio_map_interpolates_a_smooth_field_and_round_trips() -> None:
    from pipeline.estimators import GPPart, Store, part_from_json
    from pipeline.features import fit_spec, match_columns, with_norm
    from pipeline.radiomap import GPRadioMap, candidate_grid

    table = synthetic_table(200, 12, seed=11, noise_db=1.0)
    base = fit_spec(table, norm="none")
    rssi, _ = match_columns(base, table)
    spec = with_norm(base, "scale", rssi)
    from pipeline.features import transform

    feats = transform(spec, rssi)
    radio = GPRadioMap.fit(feats[:150], table.xy[:150], ell=2.0, lam=0.3, temperature=3.0)
    grid = candidate_grid(table.xy[:150])
    assert len(grid) == len(radio.grid) and (radio.var > 0).all()
    err = np.hypot(*(radio.predict(feats[150:]) - table.xy[150:]).T).mean()
    centroid = np.hypot(*(table.xy[150:] - table.xy[:150].mean(axis=0)).T).mean()
    assert err < 0.5 * centroid
    part = GPPart(spec, {"|": radio}, None, {"ell": 2.0, "lam": 0.3})
    store = Store()
    again = part_from_json(part.to_json(store), base, store)
    np.testing.assert_array_equal(part.predict_rssi(rssi[150:]), again.predict_rssi(rssi[150:]))


def test_continuous_surveys_are_told_from_repeated_scans() -> None:
    from pipeline.auto import is_continuous_survey, pass_labels

    survey = synthetic_table(120, 6, seed=3, path="lawnmower")
    public = repeated_scans(10, 12)
    assert is_continuous_survey(survey.timestamp, survey.xy)
    assert not is_continuous_survey(public.timestamp, public.xy)
    passes = pass_labels(survey.timestamp)
    assert passes[0] == 0 and passes[-1] == 3 and np.all(np.diff(passes) >= 0)  # 120 s in 30 s stretches
