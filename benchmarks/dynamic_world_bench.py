"""What the dynamic world costs: the simulator's CPU seconds per simulated second, static vs moving.

    nice -n 10 .venv/bin/python -m benchmarks.dynamic_world_bench [--duration S]

For each packaged world: the SimRobot at full sensor rates (lidar 10 Hz × 3200 beams, board,
ground truth), the robot turning on the spot at its start (so every scan sees the room all round
and nothing depends on a planner): the baseline with the world's doors and people removed, with
its doors (people off, the default), and with doors and people; then the furniture
rearrangement's cost per call. CPU seconds (time.process_time) per simulated second, ratios
against the baseline run of the same world in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from robot.config import Config, replace_section
from robot.core.clock import NS_PER_S, SimClock
from robot.devices import Twist
from robot.sim import SimRobot, World, load_world
from robot.sim.rearrange import Rearrangement, rearrange

WORLDS = Path(__file__).resolve().parents[1] / "robot" / "sim" / "worlds"


def cpu_per_sim_s(world: World, people: bool, duration_s: float) -> float:
    """CPU seconds per simulated second of a spin on the spot."""
    sim = SimRobot(world, replace_section(Config(), "sim", people=people), SimClock())
    sim.lidar.start()
    sim.base.send_velocity(Twist(0.0, 0.0, 0.5))
    t0 = time.process_time()
    sim.advance_to(sim.t0_ns + int(duration_s * NS_PER_S))
    return (time.process_time() - t0) / duration_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default 20)")
    args = ap.parse_args()
    print(f"{'world':<9} {'doors':>5} {'people':>6} {'baseline':>9} {'doors':>9} {'ratio':>6} {'+people':>9}"
          f" {'ratio':>6} {'rearrange ms':>13}")
    for path in sorted(WORLDS.glob("*.toml")):
        world = load_world(path)
        base = cpu_per_sim_s(dataclasses.replace(world, doors=(), people=()), False, args.duration)
        doors = cpu_per_sim_s(world, False, args.duration)
        people = cpu_per_sim_s(world, True, args.duration)
        t0 = time.process_time()
        for seed in range(5):
            rearrange(world, Rearrangement(0.3, seed=seed))
        rearr_ms = (time.process_time() - t0) / 5 * 1000
        print(f"{world.name:<9} {len(world.doors):>5} {len(world.people):>6} {base:>9.4f} {doors:>9.4f}"
              f" {doors / base:>6.2f} {people:>9.4f} {people / base:>6.2f} {rearr_ms:>13.1f}")

if __name__ == "__main__":
    main()
