"""`wifi-survey locate MODEL`: the paper's online phase — a position estimate for every WiFi scan.

Scans come from a bag's /wifi/scan (`--bag`) or live from the configured scanner (`--live`, the
default): the built-in simulator unless the config names a real robot, where `iw` scans. In the
simulator the robot follows the coverage autopilot (so the estimates move), simulated time runs
as fast as the CPU allows unless `--realtime`, the simulator seed differs from the configured one
(another visit: same building and radio field, new scan noise), and each estimate is printed
with the true position and the error. APs the model never saw are ignored; a scan with no AP the model knows
is reported as such. `--json` prints one JSON object per scan (JSON lines).
"""

from __future__ import annotations

import argparse
import queue
import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.modeldir import Localizer
from tui.jsonout import print_json
from tui.options import positive_float, seed

NS_PER_S = 1_000_000_000


@dataclass
class Estimate:
    """One scan's estimate (what is printed)."""

    scan: int
    t_s: float  # seconds since the first scan
    aps_heard: int
    aps_known: int
    x: float | None
    y: float | None
    floor: int | None = None  # when the model knows several floors
    building: str | None = None  # when the model knows several buildings
    true_x: float | None = None
    true_y: float | None = None
    error_m: float | None = None


def estimate(localizer: Localizer, index: int, t_s: float, observations: dict[str, float],
             truth: tuple[float, float] | None = None) -> Estimate:
    """Locate one scan ({bssid: dBm}); None position when it holds no AP the model knows."""
    import numpy as np

    pred, known = localizer.predict_scan_full(observations)
    pos = None if pred is None else pred.xy[0]
    est = Estimate(index, round(t_s, 3), len(observations), known,
                   None if pos is None else float(pos[0]), None if pos is None else float(pos[1]))
    if pred is not None and pred.floor is not None:
        est.floor = int(pred.floor[0])
    if pred is not None and pred.building is not None:
        est.building = str(pred.building[0])
    if truth is not None and not any(np.isnan(truth)):
        est.true_x, est.true_y = float(truth[0]), float(truth[1])
        if pos is not None:
            est.error_m = float(np.hypot(pos[0] - truth[0], pos[1] - truth[1]))
    return est


def format_estimate(e: Estimate) -> str:
    head = f"scan {e.scan:4d}  t {e.t_s:8.2f} s  APs {e.aps_known:2d}/{e.aps_heard:2d} known"
    if e.x is None:
        return f"{head}  → no AP known to the model: no estimate"
    line = f"{head}  → x {e.x:7.2f}  y {e.y:7.2f} m"
    if e.building is not None:
        from pipeline.text import sanitize_for_terminal

        line += f"  building {sanitize_for_terminal(e.building, 40)}"
    if e.floor is not None:
        line += f"  floor {e.floor}"
    if e.true_x is not None:
        line += f"   true {e.true_x:7.2f} {e.true_y:7.2f}"
        if e.error_m is not None:
            line += f"   error {e.error_m:5.2f} m"
    return line


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("locate", help="estimate positions from WiFi scans with a trained model",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="model directory (from `wifi-survey train`)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--bag", help="locate every scan of this bag's /wifi/scan")
    src.add_argument("--live", action="store_true", help="scan live with the configured scanner (default)")
    p.add_argument("--count", type=int, default=None,
                   help="stop after N scans (default: all of a bag; 10 live)")
    p.add_argument("--realtime", action="store_true", help="simulator: pace simulated time to the wall clock")
    p.add_argument("--seed", type=seed, default=None,
                   help="simulator seed of this visit (default: [sim] seed + 1, so the scans' noise and "
                        "the robot's wheel slip differ from a survey recorded with the configured seed)")
    p.add_argument("--timeout", type=positive_float, default=10.0,
                   help="live: give up after this many seconds without a scan (default: 10)")
    p.add_argument("--json", action="store_true", help="one JSON object per scan (JSON lines)")
    p.set_defaults(run=run)


def _emit(e: Estimate, as_json: bool) -> None:
    if as_json:
        print_json(asdict(e), lines=True)
    else:
        print(format_estimate(e), flush=True)


def _summary(estimates: list[Estimate], as_json: bool) -> None:
    import numpy as np

    if as_json:
        return
    located = [e for e in estimates if e.x is not None]
    errs = [e.error_m for e in located if e.error_m is not None]
    line = f"{len(estimates)} scans, {len(located)} located"
    if errs:
        line += f"; error vs true pose: mean {np.mean(errs):.2f} m, median {np.median(errs):.2f} m"
    print(line)


def locate_bag(localizer: Localizer, bag_path: str, count: int | None, as_json: bool) -> list[Estimate]:
    """Every scan of a bag (or the first `count`), with the ground truth when the bag has it."""
    import numpy as np

    from pipeline.align import representative_times
    from pipeline.bagread import open_bag, read_ground_truth, read_wifi

    with open_bag(bag_path) as bag:
        scans = read_wifi(bag)
        truth_traj = read_ground_truth(bag)
    t_rep = representative_times(scans)
    truth = None
    if truth_traj is not None:
        p = truth_traj.interpolate(t_rep)
        truth = np.column_stack([p.x, p.y])
    frame = scans.frame()
    groups = {int(k): g for k, g in frame.groupby("scan")} if len(frame) else {}
    n = len(scans) if count is None else min(count, len(scans))
    out = []
    for i in range(n):
        g = groups.get(i)
        obs = {} if g is None else dict(zip(g["bssid"], g["rssi_dbm"].astype(float), strict=True))
        e = estimate(localizer, i, (t_rep[i] - t_rep[0]) / NS_PER_S, obs,
                     None if truth is None else (truth[i, 0], truth[i, 1]))
        _emit(e, as_json)
        out.append(e)
    return out


def locate_live(localizer: Localizer, config: Any, count: int, realtime: bool, timeout_s: float,
                as_json: bool) -> list[Estimate]:
    """Scan with the configured scanner; in the simulator drive the autopilot while scanning.

    On a real robot only the WiFi scanner is opened (the base and the lidar stay untouched, so
    `locate` can run beside a survey).
    """
    from robot.devices import Devices

    if config.uses_simulator:
        from robot.factory import build

        devices, sim = build(config)
    else:
        from robot.clock import WallClock
        from robot.drivers.build import build_scanner

        devices, sim = Devices(None, None, build_scanner(config, WallClock()), None), None  # type: ignore[arg-type]
    scans: queue.Queue = queue.Queue()
    truth_now: dict[str, tuple[float, float]] = {}
    if devices.ground_truth is not None:
        devices.ground_truth.subscribe(lambda gt: truth_now.__setitem__("p", (gt.pose.x, gt.pose.y)))
    devices.wifi.subscribe(lambda scan: scans.put((scan, truth_now.get("p"))))
    out: list[Estimate] = []
    t0: int | None = None
    session = None
    try:
        if sim is not None:
            session = _sim_session(devices, sim, config)
        else:
            devices.wifi.start()
        idle_s = 0.0  # simulated seconds since the last scan
        while len(out) < count:
            if sim is not None:
                _advance(sim, session, realtime)
                idle_s += 0.1
            try:
                scan, truth = scans.get(timeout=0 if sim is not None else timeout_s)
            except queue.Empty:
                if sim is None or idle_s > timeout_s:
                    link = devices.wifi.link()
                    why = f" ({link.detail})" if link.state.value in ("failed", "stale") else ""
                    raise InputError(
                        f"no WiFi scan within {timeout_s:g} s from {devices.wifi.name}{why}") from None
                continue
            idle_s = 0.0
            if t0 is None:
                t0 = scan.end_ns
            obs: dict[str, float] = {}
            for b in scan.bss:
                obs[b.bssid] = max(float(b.rssi_dbm), obs.get(b.bssid, -1e9))
            e = estimate(localizer, len(out), (scan.end_ns - t0) / NS_PER_S, obs, truth)
            _emit(e, as_json)
            out.append(e)
    finally:
        if session is not None:
            session.close()
        else:
            devices.wifi.close()
    return out


def _sim_session(devices: Any, sim: Any, config: Any) -> Any:
    from robot.autopilot import Autopilot
    from robot.session import SurveySession

    session = SurveySession(devices, sim.clock, config, initial_pose=sim.true_pose(),
                            survey_area=sim.world.survey_area)
    session.start()
    session.set_teleop(Autopilot(sim.world, config, lambda: session.stats().pose))
    return session


def _advance(sim: Any, session: Any, realtime: bool) -> None:
    """Run the simulator (and the control loop) for 0.1 s of simulated time."""
    from robot.runner import run_fast

    start = time.monotonic()
    run_fast(sim, session, 0.1)
    if realtime:
        time.sleep(max(0.0, 0.1 - (time.monotonic() - start)))


def run(args: argparse.Namespace) -> int:
    from pipeline.modeldir import load  # torch: only when locating

    if args.count is not None and args.count < 1:
        raise InputError(f"--count must be >= 1, got {args.count}")
    localizer = load(args.model)
    if args.bag:
        estimates = locate_bag(localizer, args.bag, args.count, args.json)
    else:
        from robot.config import load_config, replace_section

        config = load_config(args.config)
        if config.uses_simulator:
            seed = config.sim.seed + 1 if args.seed is None else args.seed
            config = replace_section(config, "sim", seed=seed)
        estimates = locate_live(localizer, config, args.count or 10, args.realtime, args.timeout, args.json)
    _summary(estimates, args.json)
    return 0
