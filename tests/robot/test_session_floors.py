"""Floors in a survey: the operator's floor recorded as /survey/event, exported per row, live per floor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag2 import Reader

from pipeline.errors import InputError
from pipeline.export import export_bag
from pipeline.schema import typestore
from robot.config import Config, replace_section
from robot.core.clock import SimClock
from robot.factory import build_session
from robot.features.autopilot import Autopilot
from robot.runner import run_fast
from tests.pipeline import bagfactory as bf

S = 1_000_000_000
# No lidar (odometry poses): the floor logic does not need it, and the tests run 3x faster.
FAST = replace_section(Config(), "lidar", backend="none", pose_estimator="odom")


def events_of(bag: Path) -> list:
    """The bag's /survey/event messages, read with rosbags' own reader."""
    store = typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/survey/event"]
        return [store.deserialize_cdr(d, c.msgtype) for c, _t, d in reader.messages(connections=conns)]


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * S + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def two_floor_survey(tmp_path_factory) -> tuple[Path, list[str]]:
    """6 s on floor 2 of building B (the config), then the operator sets floor 3, then 5 s more."""
    out = tmp_path_factory.mktemp("floors") / "survey"
    config = replace_section(FAST, "survey", floor=2, building="B")
    seen: list[str] = []
    parts = build_session(config, SimClock(), lambda e: seen.append(f"{e.kind}:{e.text}"))
    session, sim = parts.session, parts.sim
    try:
        session.start()
        session.set_teleop(Autopilot.for_session(session))
        session.start_recording(out)
        run_fast(sim, session, 6.0)
        assert session.stats().floor == 2 and session.stats().scans_total >= 5
        assert session.set_floor(3, "B") is True
        assert session.set_floor("3", "B") is False  # unchanged: nothing recorded
        stats = session.stats()
        assert (stats.floor, stats.building, stats.scans_total) == (3, "B", 0)  # floor 3's own counts
        assert stats.floors_surveyed == 2 and stats.scans_all_floors >= 5
        run_fast(sim, session, 5.0)
    finally:
        parts.close()
    return out, seen


def test_floor_events_at_start_and_on_change(two_floor_survey) -> None:
    bag, seen = two_floor_survey
    ev = events_of(bag)
    assert [e.kind for e in ev] == ["start", "floor", "floor", "stop"]
    first, change = ev[1], ev[2]
    assert (first.label, json.loads(first.data)) == ("2", {"floor": 2, "building": "B"})
    assert (change.label, json.loads(change.data)) == ("3", {"floor": 3, "building": "B"})
    assert stamp_ns(first) == stamp_ns(ev[0])  # recorded with the start
    assert stamp_ns(change) - stamp_ns(ev[0]) == pytest.approx(6 * S, abs=S // 20)
    assert "floor:set to 3, building B (recorded)" in seen


def test_export_switches_floor_at_the_first_scan_after_the_event(two_floor_survey, tmp_path: Path) -> None:
    bag, _ = two_floor_survey
    change = stamp_ns(events_of(bag)[2])
    result = export_bag(bag, tmp_path / "fp.csv")
    rows = pd.read_csv(tmp_path / "fp.rows.csv", dtype={"building": str})
    t = rows["t_ns"].to_numpy(np.int64)
    assert (t < change).sum() >= 4 and (t >= change).sum() >= 4  # rows on both sides of the change
    assert rows["floor"].tolist() == np.where(t >= change, 3, 2).tolist()
    switch = int(np.argmax(rows["floor"].to_numpy() == 3))
    assert t[switch - 1] < change <= t[switch]  # exactly at the first scan after the event
    assert set(rows["building"]) == {"B"}
    # The CSV itself stays the paper's format.
    assert pd.read_csv(tmp_path / "fp.csv", nrows=0).columns[:3].tolist() == ["Timestamp", "X_Pos", "Y_Pos"]
    assert "floor" not in pd.read_csv(tmp_path / "fp.csv", nrows=0).columns
    survey = json.loads((tmp_path / "fp.survey.json").read_text())
    assert survey["floors"] == [{"floor": 2, "building": "B", "rows": int((t < change).sum())},
                                {"floor": 3, "building": "B", "rows": int((t >= change).sum())}]
    assert any("own map frame" in n for n in survey["notes"])
    assert result.survey["floors"] == survey["floors"]


def test_set_floor_before_recording_and_bad_values(tmp_path: Path) -> None:
    parts = build_session(FAST, SimClock())
    session, sim = parts.session, parts.sim
    try:
        session.start()
        assert session.floor is None and session.stats().floor is None
        run_fast(sim, session, 3.0)
        before = session.stats().scans_total
        assert before >= 2
        assert session.set_floor(-1) is True  # not recording: nothing to record yet
        stats = session.stats()
        # The first floor set takes over the scans counted before it (as the export does).
        assert (stats.floor, stats.building, stats.scans_total) == (-1, None, before)
        assert stats.floors_surveyed == 1
        for bad, match in (("abc", "'abc' is not a floor number"), (10**9, "is not a floor number"),
                           (True, "True is not a floor number")):
            with pytest.raises(InputError, match=match):
                session.set_floor(bad)
        with pytest.raises(InputError, match="not a building label"):
            session.set_floor(1, "x" * 40)
        assert session.floor == -1
        session.start_recording(tmp_path / "bag")
        run_fast(sim, session, 2.0)
    finally:
        parts.close()
    ev = events_of(tmp_path / "bag")
    assert [(e.kind, e.label) for e in ev] == [("start", "bag"), ("floor", "-1"), ("stop", "")]
    assert json.loads(ev[1].data) == {"floor": -1, "building": None}
    export_bag(tmp_path / "bag", tmp_path / "x" / "fp.csv")
    rows = pd.read_csv(tmp_path / "x" / "fp.rows.csv")
    assert set(rows["floor"]) == {-1} and "building" not in rows.columns  # no building was set


def test_bad_config_floor_refused_before_anything_runs() -> None:
    with pytest.raises(InputError, match=r"config \[survey\] floor: 1000 is not a floor number"):
        build_session(replace_section(Config(), "survey", floor=1000), SimClock())


def test_no_floor_event_exports_as_before(tmp_path: Path) -> None:
    """A survey that never set a floor, and a foreign bag (no /survey/event): no floor columns."""
    ours = tmp_path / "ours"
    parts = build_session(FAST, SimClock())
    try:
        parts.session.start()
        parts.session.start_recording(ours)
        run_fast(parts.sim, parts.session, 3.0)
    finally:
        parts.close()
    foreign = bf.write_bag(tmp_path / "foreign", bf.make_survey(8.0, seed=3))
    for bag in (ours, foreign):
        out = tmp_path / f"{bag.name}-x" / "fp.csv"
        result = export_bag(bag, out)
        columns = pd.read_csv(out.with_name("fp.rows.csv"), nrows=0).columns
        assert "floor" not in columns and "building" not in columns
        assert result.survey["floors"] is None
