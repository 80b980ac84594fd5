"""The floor's earlier sessions on the live map (a site): drawn apart from this session's data."""

from __future__ import annotations

import numpy as np

from pipeline.grid import GridSpec
from pipeline.sitelayers import FloorHistory, SessionSamples
from tui.render import EARLIER_DOT, EARLIER_GLYPH, MapRenderer, MapScene

SPEC = GridSpec(0.0, 0.0, 1.0, 4, 2)  # 4 × 2 cells of 1 m
W, H = 8, 2  # two characters per cell across, one row per metre (rows are two columns tall)


def _cell_chars(rows, ix: int, iy: int) -> list[tuple[str, object]]:
    """(character, style) of the characters over cell (ix, iy)."""
    row = rows[H - 1 - iy]
    chars = [(c, style) for text, style in row for c in text]
    return chars[2 * ix : 2 * ix + 2]


def _history() -> FloorHistory:
    xy = np.array([[2.5, 0.5], [2.5, 0.5], [3.5, 1.5], [3.5, 1.5], [3.5, 1.5]])
    return FloorHistory((SessionSamples(
        "run1", xy, xy.copy(), np.array(["aa:bb:cc:00:00:01"] * 5, dtype=object),
        np.array([-40.0, -40.0, -80.0, -80.0, -80.0]),
    ),))


def test_history_reduces_to_the_live_cells() -> None:
    h = _history()
    assert h.counts(SPEC).tolist() == [[0, 0, 1 * 2, 0], [0, 0, 0, 3]]
    heat = h.heatmap(SPEC, "AA:BB:CC:00:00:01")  # BSSIDs match whatever their case
    assert heat[0, 2] == -40.0 and heat[1, 3] == -80.0 and np.isnan(heat[0, 0])
    assert h.names == ("run1",) and len(h.samples()) == 5 and bool(h)
    assert not FloorHistory()


def test_coverage_draws_earlier_only_cells_in_their_own_colour() -> None:
    counts = np.zeros(SPEC.shape, dtype=int)
    counts[0, 0] = 1  # this session: one sample in cell (0, 0)
    counts[0, 2] = 4  # ... and enough where the earlier session was too
    h = _history()
    base = MapScene(bounds=(0.0, 0.0, 4.0, 2.0), grid=SPEC, counts=counts, target=3)
    with_earlier = MapScene(bounds=base.bounds, grid=SPEC, counts=counts, target=3,
                            earlier_counts=h.counts(SPEC))
    r = MapRenderer("truecolor")
    plain = r.render_rows(base, W, H, "coverage")
    rows = r.render_rows(with_earlier, W, H, "coverage")
    mine = _cell_chars(rows, 0, 0)
    assert mine == _cell_chars(plain, 0, 0)  # this session's cell unchanged
    assert _cell_chars(rows, 2, 0) == _cell_chars(plain, 2, 0)  # this session's own count wins
    old = _cell_chars(rows, 3, 1)  # only the earlier session: 3 samples (enough)
    empty = _cell_chars(plain, 3, 1)
    assert [c for c, _ in empty] == ["·", "·"] and [c for c, _ in old] == [" ", " "]
    old_bg = {s.bgcolor for _, s in old}
    assert len(old_bg) == 1 and None not in old_bg
    assert old_bg.isdisjoint({s.bgcolor for _, s in mine})  # not this session's colours


def test_heatmap_marks_values_known_only_from_earlier_sessions() -> None:
    h = _history()
    heat = np.full(SPEC.shape, np.nan)
    heat[0, 0] = -60.0
    scene = MapScene(bounds=(0.0, 0.0, 4.0, 2.0), grid=SPEC, heat=heat, heat_range=(-90.0, -30.0),
                     earlier_heat=h.heatmap(SPEC, "aa:bb:cc:00:00:01"))
    rows = MapRenderer("truecolor").render_rows(scene, W, H, "heatmap")
    assert {c for c, _ in _cell_chars(rows, 0, 0)} == {" "}  # this session's value: plain colour
    old = _cell_chars(rows, 2, 0)
    assert {c for c, _ in old} == {EARLIER_GLYPH} and all(s.bgcolor is not None for _, s in old)
    assert {c for c, _ in _cell_chars(rows, 1, 0)} == {"·"}  # nobody heard it there


def test_samples_layer_draws_earlier_scans_with_their_own_dot() -> None:
    scene = MapScene(bounds=(0.0, 0.0, 4.0, 2.0), grid=SPEC, samples=np.array([[0.5, 0.5]]),
                     earlier_samples=_history().samples())
    rows = MapRenderer("truecolor").render_rows(scene, W, H, "samples")
    text = "".join(t for row in rows for t, _ in row)
    assert text.count("•") == 1 and text.count(EARLIER_DOT) == 2  # two earlier places
