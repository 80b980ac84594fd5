"""A session on a site's saved floor map: global localization at start, the operator's confirm or
nudge, motion held until then, tracking in the site frame, the map extended only where new."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.slam.mapio import read_map, write_map
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.prior_map import PriorMapGrid, grid_from_pixels
from pipeline.slam.se2 import wrap
from robot.devices import ZERO_TWIST, Pose2D
from robot.features.sitelocalize import NUDGE_M, PROPOSED, TRACKING
from robot.runner import run_fast
from robot.sim import default_world
from tests.robot._site_fixtures import office_map, site_session

S = 1_000_000_000
START = Pose2D(6.3, 2.2, 2.4)  # far from the map's origin (the world frame's), turned 137°


@pytest.fixture(scope="module")
def world():
    return default_world()


@pytest.fixture(scope="module")
def prior(world) -> OccupancyGrid:
    return office_map(world)


def _session(world, prior, start: Pose2D = START, seed: int = 2, **options):
    return site_session(world, prior, start, seed, **options)


def _err(pose: Pose2D, truth: Pose2D) -> tuple[float, float]:
    return math.hypot(pose.x - truth.x, pose.y - truth.y), abs(math.degrees(wrap(pose.yaw - truth.yaw)))


def test_start_away_from_the_origin_localizes_holds_then_tracks_in_the_site_frame(world, prior) -> None:
    sim, session, est, teleop = _session(world, prior)
    try:
        run_fast(sim, session, 0.3)
        assert est.phase == PROPOSED
        p = est.proposal()
        assert p is not None and p.kind == "ok"
        d, a = _err(p.pose, sim.true_pose())
        assert d < 0.05 and a < 1.0
        # The robot is drawn at the proposal (the session's pose is in the site frame already) ...
        run_fast(sim, session, 0.2)
        d, a = _err(session.current_pose(), sim.true_pose())
        assert d < 0.05 and a < 1.0
        # ... but it must not move, and nothing is recorded, until the operator confirms.
        assert session.motion_hold() is not None
        teleop.set(session.clock.now_ns(), x=1.0)
        sent = []
        base = sim.base
        original = base.send_velocity
        base.send_velocity = lambda t: (sent.append(t), original(t))[1]
        for _ in range(5):
            teleop.set(session.clock.now_ns(), x=1.0)
            run_fast(sim, session, 0.05)
        assert sent and all(t == ZERO_TWIST for t in sent)
        assert session.stats().safety_reason == "hold"
        assert _err(sim.true_pose(), START)[0] < 0.005
        with pytest.raises(InputError, match="not recording"):
            session.start_recording()
        # Confirmed: tracking against the saved map while the robot drives and turns.
        est.confirm()
        assert est.phase == TRACKING and session.motion_hold() is not None  # until the session has it
        run_fast(sim, session, 0.1)  # the next scan hands the confirmed map→odom to the session
        assert session.motion_hold() is None
        d, a = _err(session.current_pose(), sim.true_pose())
        assert d < 0.03 and a < 0.5
        sent.clear()
        worst = (0.0, 0.0)
        for k in range(40):
            teleop.set(session.clock.now_ns(), x=0.8, yaw=0.5 if k < 20 else -0.4)
            run_fast(sim, session, 0.1)
            d, a = _err(session.current_pose(), sim.true_pose())
            worst = (max(worst[0], d), max(worst[1], a))
        moved = math.hypot(sim.true_pose().x - START.x, sim.true_pose().y - START.y)
        assert moved > 0.6 and any(t != ZERO_TWIST for t in sent)
        assert worst[0] < 0.05 and worst[1] < 1.0, worst
        assert est.status() == "ok" or est.status().startswith("degraded")
        info = est.site_info()
        assert info is not None and info["localization"] == "ok" and info["refined"]
    finally:
        session.close()


def test_nudges_alternatives_and_confirm_refine(world, prior) -> None:
    sim, session, est, _ = _session(world, prior, seed=4)
    try:
        run_fast(sim, session, 0.3)
        p0 = est.proposal()
        assert p0 is not None
        p1 = est.nudge(dx=NUDGE_M)
        p2 = est.nudge(dy=-NUDGE_M, dyaw=math.radians(5))
        assert p1.pose.x == pytest.approx(p0.pose.x + NUDGE_M, abs=1e-12)
        assert p2.pose.y == pytest.approx(p0.pose.y - NUDGE_M, abs=1e-12)
        assert math.degrees(wrap(p2.pose.yaw - p0.pose.yaw)) == pytest.approx(5.0, abs=1e-9)
        assert p2.nudges == 2
        # The session places the robot at the nudged pose at the next scan.
        run_fast(sim, session, 0.15)
        now = session.current_pose()
        assert math.hypot(now.x - p2.pose.x, now.y - p2.pose.y) < 0.01
        # Enter: the windowed match on the newest scan brings 14 cm / 5° of nudging back to the truth.
        pose = est.confirm()
        d, a = _err(pose, sim.true_pose())
        assert d < 0.03 and a < 0.5
        assert est.site_info()["nudges"] == 2
        with pytest.raises(InputError, match="confirmed already"):
            est.confirm()
    finally:
        session.close()


def test_auto_confirm_and_map_extended_only_where_new(world, prior) -> None:
    sim, session, est, teleop = _session(world, prior, seed=6, auto_confirm=True)
    try:
        run_fast(sim, session, 0.3)
        assert est.phase == TRACKING and est.site_info()["localization"] == "ok"
        grid = est.slam.grid
        assert isinstance(grid, PriorMapGrid)
        for _ in range(20):
            teleop.set(session.clock.now_ns(), x=0.8, yaw=0.6)
            run_fast(sim, session, 0.1)
        ix0 = round((prior.x0 - grid.x0) / grid.resolution)
        iy0 = round((prior.y0 - grid.y0) / grid.resolution)
        inner = grid.log[iy0 : iy0 + prior.ny, ix0 : ix0 + prior.nx]
        saved = prior.known()
        assert np.array_equal(inner[saved], prior.log[saved])  # every saved cell exactly as saved
    finally:
        session.close()


def test_prior_map_grid_keeps_known_cells_and_grows() -> None:
    prior = OccupancyGrid(0.05)
    prior.insert(np.array([0.0, 0.0]), np.array([[1.0, 0.0], [1.0, 0.05], [1.0, -0.05]]))
    grid = PriorMapGrid(prior)
    saved = prior.log.copy()
    # A scan far outside the prior grows the grid, marks new cells and leaves the saved ones alone.
    grid.insert(np.array([0.0, 0.0]), np.array([[0.5, 0.0], [9.0, 9.0]]))
    ix0 = round((prior.x0 - grid.x0) / 0.05)
    iy0 = round((prior.y0 - grid.y0) / 0.05)
    inner = grid.log[iy0 : iy0 + prior.ny, ix0 : ix0 + prior.nx]
    known = prior.known()
    assert np.array_equal(inner[known], saved[known])
    assert grid.new_cells().any() and not (grid.new_cells() & grid.prior_known()).any()
    far = grid.spec().index(np.array([9.0]), np.array([9.0]))
    assert grid.occupied()[far[1][0], far[0][0]]
    assert np.array_equal(prior.log, saved)  # the saved map itself is untouched


def test_grid_from_pixels_round_trips_a_map_server_map(tmp_path, prior) -> None:
    spec, log = prior.cropped()
    prob = 1.0 / (1.0 + np.exp(-log.astype(float)))
    _, yml = write_map(tmp_path, spec, prob)
    grid = grid_from_pixels(*read_map(yml))
    assert (grid.nx, grid.ny) == (spec.nx, spec.ny)
    assert (grid.x0, grid.y0) == pytest.approx((spec.x0, spec.y0), abs=1e-6)  # the YAML's 6 decimals
    assert np.array_equal(grid.occupied(), prob >= 0.65)


@pytest.mark.parametrize(("score", "phase"), [(0.68, PROPOSED), (0.93, TRACKING)])
def test_auto_confirm_only_takes_a_confident_answer(world, prior, score, phase) -> None:
    """An "ok" at a low score was a wrong answer once (3.7 m off): it waits for the operator."""
    from pipeline.slam.global_match import Localization

    sim, session, est, _ = _session(world, prior, seed=8, auto_confirm=True)
    truth = sim.true_pose()
    answer = Localization(np.array([truth.x, truth.y, truth.yaw]), score, 0.0, None, True, False,
                          f"ok: score {score}", False, 1, 1, 0.0)
    est.matcher.match = lambda points, **window: answer  # the search's answer, and the confirm's
    try:
        run_fast(sim, session, 0.3)
        assert est.phase == phase and est.proposal().score == score
        if phase == PROPOSED:
            assert session.motion_hold() is not None
    finally:
        session.close()
