"""The autopilot plans from what the robot senses only: the simulator's world is out of its reach.

Two proofs: (1) importing the autopilot (and its planner) loads no simulator module, so it cannot
call into one; (2) in a running simulated session, the world object is not reachable from
anything the autopilot holds (its Sensing: the pose, the lidar scan, the estimator's map, the
scan counts) — while the same search from the session does find it (the search works).
"""

from __future__ import annotations

import gc
import subprocess
import sys
import types
from pathlib import Path

import numpy as np

from robot.config import Config, replace_section
from robot.devices import Pose2D
from robot.factory import build_session
from robot.features.autopilot import Autopilot, Sensing
from robot.runner import run_fast
from robot.sim.world import World

ROOT = Path(__file__).resolve().parents[2]


def _loads(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_the_autopilot_imports_no_simulator_module() -> None:
    for module in ("robot.features.autopilot", "robot.features.exploration"):
        loaded = _loads(module)
        assert module in loaded
        assert not {m for m in loaded if m == "robot.sim" or m.startswith("robot.sim.")}, module
        assert not {"robot.factory", "robot.runner", "robot.core.session"} & loaded, module


def reaches(root: object, kind: type) -> bool:
    """Whether an instance of `kind` is reachable from `root` through object references.

    Modules, classes and module globals are not followed: they are the program, shared by
    everything; a world would have to be stored in one by the simulator for this to miss it
    (and `robot.sim` is not imported by the autopilot at all, see above)."""
    module_dicts = {id(m.__dict__) for m in list(sys.modules.values()) if m is not None}
    seen: set[int] = set()
    todo = [root]
    while todo:
        obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, kind):
            return True
        if isinstance(obj, (types.ModuleType, type)) or id(obj) in module_dicts:
            continue
        if isinstance(obj, types.FunctionType):
            todo.extend(c.cell_contents for c in (obj.__closure__ or ()) if _filled(c))
            todo.extend(obj.__defaults__ or ())
            continue
        todo.extend(gc.get_referents(obj))
    return False


def _filled(cell: types.CellType) -> bool:
    try:
        cell.cell_contents  # noqa: B018
    except ValueError:
        return False
    return True


def test_the_world_is_not_reachable_from_what_the_autopilot_is_given() -> None:
    config = replace_section(Config(), "lidar", pose_estimator="lidar")
    parts = build_session(config)
    try:
        session = parts.session
        session.start()
        pilot = Autopilot.for_session(session)
        session.set_teleop(pilot)
        run_fast(parts.sim, session, 4.0)
        assert pilot.view is not None and pilot.phase in ("explore", "cover")  # it planned on the live map
        assert session.stats().distance_m > 0.1  # and drove
        assert reaches(session, World)  # the search finds the world from the session ...
        assert not reaches(pilot, World)  # ... and not from the autopilot
        assert not reaches(session.sensing(), World)
    finally:
        parts.close()


def test_it_drives_on_a_map_given_to_it_with_no_session_at_all() -> None:
    """A saved map and a pose are enough: the autopilot plans a route and commands a move."""
    spec_cells = np.full((40, 60), 0.1)
    spec_cells[0, :] = spec_cells[-1, :] = spec_cells[:, 0] = spec_cells[:, -1] = 0.9
    from pipeline.grid import GridSpec

    site = (GridSpec(0.0, 0.0, 0.05, 60, 40), spec_cells)
    counts_spec = GridSpec(0.0, 0.0, 0.33, 9, 6)
    sensing = Sensing(pose=lambda: Pose2D(0.5, 0.5, 0.0), counts=lambda: (counts_spec, np.zeros((6, 9))))
    pilot = Autopilot(sensing, Config(), bounds=[[0, 0], [3, 2]], site_map=site)
    state, _ = pilot.poll(0)
    assert pilot.phase == "cover" and len(pilot.route) > 2
    assert state.deadman and (state.x, state.y) != (0.0, 0.0)


def test_a_goal_that_becomes_unreachable_is_dropped_and_reported() -> None:
    from pipeline.grid import GridSpec

    spec = GridSpec(0.0, 0.0, 0.05, 80, 40)
    known = np.full(spec.shape, 0.5)
    known[1:39, 1:50] = 0.1  # explored: the west part; unknown beyond x = 2.5 m
    known[0, :] = known[-1, :] = known[:, 0] = 0.9
    current = [known]
    sensing = Sensing(pose=lambda: Pose2D(0.5, 1.0, 0.0), occupancy=lambda: (spec, current[0]))
    pilot = Autopilot(sensing, Config(), bounds=None)
    pilot.poll(0)
    assert pilot.phase == "explore" and pilot.route[-1][0] > 2.0  # heading for the east frontier
    walled = known.copy()
    walled[:, 30] = 0.9  # a wall across the room appears at x = 1.5 m
    current[0] = walled
    pilot.poll(1_000_000_000)
    texts = [n.text for n in pilot.drain_notices()]
    assert any("dropped: no longer reachable" in t for t in texts), texts
    assert pilot.phase != "explore" and not any(p[0] > 1.5 for p in pilot.route)
