"""Same seed → identical output; different seed → different; and the simulator is fast enough."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from robot.config import Config, replace_section
from robot.core.clock import NS_PER_S, SimClock
from robot.sim import SimRobot, default_world
from robot.sim.scripted import drive, lawnmower

PATH = [(9.0, 2.0, math.pi), *lawnmower(1.0, 9.0, [2.0, 1.7])]


def record(seed: int, seconds: float = 6.0, lidar: bool = True) -> dict[str, list]:
    config = replace_section(Config(), "sim", seed=seed)
    if not lidar:
        config = replace_section(config, "lidar", backend="none")
    sim = SimRobot(default_world(), config, SimClock())
    out: dict[str, list] = {"board": [], "wifi": [], "lidar": [], "gt": []}
    sim.board.subscribe(out["board"].append)
    sim.wifi.subscribe(out["wifi"].append)
    sim.ground_truth.subscribe(out["gt"].append)
    if sim.lidar:
        sim.lidar.subscribe(lambda s: out["lidar"].append((s.stamp_ns, s.ranges.tobytes())))
        sim.lidar.start()
    sim.wifi.start()
    drive(sim, PATH, seconds)
    return out


def test_same_seed_same_output() -> None:
    a, b = record(5), record(5)
    assert a["board"] == b["board"]
    assert a["wifi"] == b["wifi"]
    assert a["gt"] == b["gt"]
    assert a["lidar"] == b["lidar"]
    assert len(a["wifi"]) == 6 and len(a["lidar"]) == 60


def test_different_seed_different_output() -> None:
    a, b = record(5), record(6)
    assert a["board"] != b["board"]
    assert [s.bss for s in a["wifi"]] != [s.bss for s in b["wifi"]]
    assert a["lidar"] != b["lidar"]


def test_building_is_the_same_for_every_run_seed() -> None:
    """The static radio map belongs to the world: two runs see the same mean RSSI at a point."""
    from robot.sim.radio import RadioModel

    w = default_world()
    idx = np.arange(len(w.aps))
    xy = [np.array([a.x for a in w.aps]), np.array([a.y for a in w.aps])]
    m1 = RadioModel(w).mean_rssi(idx, *xy, np.full(len(idx), 3.0), np.full(len(idx), 2.0))
    m2 = RadioModel(w).mean_rssi(idx, *xy, np.full(len(idx), 3.0), np.full(len(idx), 2.0))
    assert np.array_equal(m1, m2)


def test_advance_granularity_does_not_change_samples() -> None:
    def run(chunk_ms: int) -> list:
        sim = SimRobot(default_world(), Config(), SimClock())
        got: list = []
        sim.board.subscribe(got.append)
        sim.wifi.subscribe(got.append)
        sim.wifi.start()
        t_end = sim.t0_ns + 3 * NS_PER_S
        t = sim.t0_ns
        while t < t_end:
            t = min(t + chunk_ms * 1_000_000, t_end)
            sim.advance_to(t)
        return got

    assert run(1) == run(97)


@pytest.mark.slow
def test_simulates_40x_faster_than_real_time() -> None:
    config = replace_section(Config(), "sim", seed=1)
    sim = SimRobot(default_world(), config, SimClock())
    sim.lidar.start()
    sim.wifi.start()
    cpu = time.process_time()
    drive(sim, PATH, 60.0)
    cpu = time.process_time() - cpu
    assert 60.0 / cpu >= 40.0
