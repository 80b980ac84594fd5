"""A prediction asks the floor/building vote once, however many per-building parts ask for it."""

from __future__ import annotations

import numpy as np

from pipeline.estimators import BlendPart, PerPlacePart
from pipeline.features import FeatureSpec
from pipeline.floors import Places
from pipeline.modeldir import Localizer
from pipeline.train import fit_knn_part, fit_place_model, per_building


def _two_buildings(n: int = 60, aps: int = 8, seed: int = 0) -> tuple[np.ndarray, np.ndarray, Places]:
    rng = np.random.default_rng(seed)
    building = np.array(["A"] * (n // 2) + ["B"] * (n - n // 2))
    xy = rng.uniform(0, 20, (n, 2)) + np.where(building == "A", 0.0, 100.0)[:, None]
    rssi = rng.uniform(-90, -40, (n, aps))
    rssi[building == "A", aps // 2:] = np.nan  # each building hears its own APs
    rssi[building == "B", : aps // 2] = np.nan
    floor = rng.integers(0, 2, n)
    return rssi, xy, Places(floor=floor, building=building)


def test_blend_of_per_building_parts_votes_once_with_the_same_answer() -> None:
    rssi, xy, places = _two_buildings()
    base = FeatureSpec(tuple(f"ap{i}" for i in range(rssi.shape[1])), -100.0, "none")
    vote_model = fit_place_model(base, rssi, places, norm="scale", metric="manhattan", k=3, weighted=True)
    assert vote_model is not None

    def knn(norm: str, metric: str) -> PerPlacePart:
        part = per_building(lambda r: fit_knn_part(base, rssi[r], xy[r], norm=norm, metric=metric, k=3,
                                                   weighted=True), places, vote_model, len(xy))
        assert isinstance(part, PerPlacePart)
        return part

    blend = BlendPart([(0.6, knn("scale", "braycurtis")), (0.4, knn("powed", "euclidean"))])
    loc = Localizer("auto", base, blend, vote_model, {})
    queries = rssi[::3] + np.random.default_rng(1).normal(0, 2, rssi[::3].shape)
    expected_xy = blend.predict_rssi(queries)  # outside `answering`: every part votes itself
    expected_floor, expected_building = vote_model.predict_rssi(queries)

    calls = []
    neighbours = vote_model.knn.neighbours
    vote_model.knn.neighbours = lambda q, *a, **kw: calls.append(len(q)) or neighbours(q, *a, **kw)  # type: ignore[method-assign]
    got = loc.predict_full(queries)
    assert calls == [len(queries)]  # two per-building parts and the localizer: one vote
    np.testing.assert_array_equal(got.xy, expected_xy)
    np.testing.assert_array_equal(got.floor, expected_floor)
    np.testing.assert_array_equal(got.building, expected_building)

    calls.clear()
    np.testing.assert_array_equal(loc.predict_rssi(queries), expected_xy)
    assert calls == [len(queries)]
    calls.clear()
    other = queries.copy()  # another array (even with equal values) is voted afresh, after the block too
    loc.predict_full(queries)
    vote_model.predict_rssi(other)
    assert calls == [len(queries), len(other)]
