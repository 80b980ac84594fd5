"""`wifi-survey locate MODEL`: the paper's online phase — a position estimate for every WiFi scan.

Scans come from a bag's /wifi/scan (`--bag`) or live from the configured scanner (`--live`, the
default): the built-in simulator unless the config names a real robot, where `iw` scans. In the
simulator the robot follows the coverage autopilot (so the estimates move), simulated time runs
as fast as the CPU allows unless `--realtime`, the simulator seed differs from the configured one
(another visit: same building and radio field, new scan noise), and each estimate is printed
with the true position and the error. APs the model never saw are ignored; a scan with no AP the model knows
is reported as such. `--json` prints one JSON object per scan (JSON lines).

`--track` filters the scans over time (pipeline/tracking.py: a particle filter on the free space
of `--map`, with the bag's or the robot's odometry when there is some, else a constant-velocity model): each
line gives the tracked position and its spread beside the single-scan estimate, a bag also the
smoothed track (the whole bag's evidence), and the summary scores all three against the ground
truth (simulator) or the bag's own poses. `--png` draws the track on the map.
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
from pipeline.options import NO_MAP_RADIUS_M, TRACK_PARTICLES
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


@dataclass
class TrackedEstimate(Estimate):
    """One scan's estimate with the track's (`--track`)."""

    track_x: float | None = None
    track_y: float | None = None
    track_spread_m: float | None = None
    smoothed_x: float | None = None  # a bag: given every scan
    smoothed_y: float | None = None
    track_error_m: float | None = None
    smoothed_error_m: float | None = None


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
    trk = p.add_argument_group("tracking (--track)")
    trk.add_argument("--track", action="store_true",
                     help="filter the scans over time (particle filter on the map's free space)")
    trk.add_argument("--map", metavar="MAP.yaml",
                     help="occupancy map (map_server YAML, e.g. from `wifi-survey slam`); default: no walls, "
                          f"within {NO_MAP_RADIUS_M:g} m of the survey's positions")
    trk.add_argument("--no-odometry", action="store_true",
                     help="ignore odometry: constant-velocity motion (what a phone would give)")
    trk.add_argument("--particles", type=int, default=TRACK_PARTICLES,
                     help=f"particles (default: {TRACK_PARTICLES})")
    trk.add_argument("--png", metavar="FILE", help="a PNG of the track on the map")
    p.set_defaults(run=run)


def _emit(e: Estimate, as_json: bool) -> None:
    if as_json:
        print_json(asdict(e), lines=True)
    else:
        print(format_tracked(e) if isinstance(e, TrackedEstimate) else format_estimate(e), flush=True)


def _summary(estimates: list[Estimate], as_json: bool) -> None:
    import numpy as np

    if as_json:
        return
    located = [e for e in estimates if e.x is not None]
    errs = [e.error_m for e in located if e.error_m is not None]
    line = f"{len(estimates)} scans, {len(located)} located"
    if errs:
        line += f"; error vs true pose: mean {np.mean(errs):.2f} m, median {np.median(errs):.2f} m"
    tracked = [e.track_error_m for e in estimates
               if isinstance(e, TrackedEstimate) and e.track_error_m is not None]
    if tracked:
        line += f"; tracked: mean {np.mean(tracked):.2f} m, median {np.median(tracked):.2f} m"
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
    heard = scans.observations()
    n = len(scans) if count is None else min(count, len(scans))
    out = []
    for i in range(n):
        e = estimate(localizer, i, (t_rep[i] - t_rep[0]) / NS_PER_S, heard[i],
                     None if truth is None else (truth[i, 0], truth[i, 1]))
        _emit(e, as_json)
        out.append(e)
    return out


def _track_config(localizer: Localizer, particles: int) -> Any:
    from pipeline.tracking import TrackConfig
    from pipeline.trackrun import observation_sigma

    if not 10 <= particles <= 1_000_000:
        raise InputError(f"--particles must be in [10, 1000000], got {particles}")
    return TrackConfig(particles=particles, sigma_m=observation_sigma(localizer))


def track_bag(localizer: Localizer, args: argparse.Namespace) -> tuple[list[TrackedEstimate], dict[str, Any]]:
    """Every scan of a bag filtered (and smoothed) over time; the errors of all three."""
    import numpy as np

    from pipeline.trackrun import free_space, run_track, track_errors, track_inputs

    space = free_space(localizer, args.map)
    inputs = track_inputs(localizer, args.bag, args.count)
    track = run_track(inputs, space, _track_config(localizer, args.particles),
                      use_odometry=not args.no_odometry)
    out = []
    for i, point in enumerate(track.points):
        single = inputs.single[i]
        xy = (None, None) if not np.all(np.isfinite(single)) else (float(single[0]), float(single[1]))
        e = TrackedEstimate(i, round(float(inputs.t_s[i]), 3), int(inputs.aps_heard[i]),
                            int(inputs.aps_known[i]), *xy)
        e.track_x, e.track_y = float(point.xy[0]), float(point.xy[1])
        e.track_spread_m = round(point.spread_m, 3)
        if track.smoothed is not None:
            e.smoothed_x, e.smoothed_y = (float(v) for v in track.smoothed[i])
        ref = None if inputs.reference is None else inputs.reference[i]
        if ref is not None and np.all(np.isfinite(ref)):
            e.true_x, e.true_y = float(ref[0]), float(ref[1])
            if e.x is not None:
                e.error_m = float(np.hypot(*(single - ref)))
            e.track_error_m = float(np.hypot(*(point.xy - ref)))
            if track.smoothed is not None:
                e.smoothed_error_m = float(np.hypot(*(track.smoothed[i] - ref)))
        out.append(e)
    report = {"odometry": track.used_odometry, "map": args.map, "particles": args.particles,
              "errors": track_errors(inputs, track),
              "in_wall": {name: int(space.in_wall(xy).sum()) for name, xy in
                          (("tracked", track.filtered), ("smoothed", track.smoothed)) if xy is not None}}
    if args.png:
        from pipeline.slam.mapio import write_png

        prob = np.where(space.occupied, 1.0, np.where(space.free, 0.0, 0.5))
        lines = {"single scan": inputs.single[np.all(np.isfinite(inputs.single), axis=1)],
                 "tracked": track.filtered}
        if track.smoothed is not None:
            lines["smoothed"] = track.smoothed
        if inputs.reference is not None:
            lines[f"truth ({inputs.reference_name})"] = inputs.reference
        write_png(args.png, space.spec, prob, lines, title=f"track of {args.bag}")
        report["png"] = args.png
    return out, report


def format_tracked(e: TrackedEstimate) -> str:
    line = format_estimate(e)
    if e.track_x is not None:
        line += f"  | track {e.track_x:7.2f} {e.track_y:7.2f} ±{e.track_spread_m:4.2f}"
        if e.track_error_m is not None:
            line += f" error {e.track_error_m:5.2f}"
    if e.smoothed_x is not None:
        line += f"  | smoothed {e.smoothed_x:7.2f} {e.smoothed_y:7.2f}"
        if e.smoothed_error_m is not None:
            line += f" error {e.smoothed_error_m:5.2f}"
    return line


def track_summary(report: dict[str, Any]) -> str:
    """Tracked, smoothed and single-scan errors side by side, one line each."""
    errors = report["errors"]
    motion = "odometry" if report["odometry"] else "no odometry (constant-velocity motion)"
    head = f"track: {motion}, {report['particles']} particles, map {report['map'] or 'none'}"
    if not errors:
        return head + "; no reference poses in the bag: no errors"
    lines = [head, f"errors vs {errors['reference']} over {errors['scans']} scans:"]
    base = errors["single_scan"]["mean_m"] if errors.get("single_scan") else None
    for name in ("single_scan", "tracked", "smoothed"):
        m = errors.get(name)
        if not m:
            continue
        gain = f"  ({100 * (m['mean_m'] / base - 1):+.0f} %)" if base and name != "single_scan" else ""
        lines.append(f"  {name.replace('_', '-'):12s} mean {m['mean_m']:.2f} m  median {m['median_m']:.2f}  "
                     f"P95 {m['p95_m']:.2f}{gain}")
    lines.append("  estimates inside a wall: " + ", ".join(f"{k} {v}" for k, v in report["in_wall"].items()))
    return "\n".join(lines)


class LiveTracker:
    """`--live --track`: the filter stepped on every scan as it comes, with the robot's pose
    (the simulator's survey session) as odometry, else constant-velocity motion."""

    def __init__(self, localizer: Localizer, args: argparse.Namespace) -> None:
        from pipeline.tracking import ParticleTracker
        from pipeline.trackrun import ScanObservations, free_space, observation_sigma

        self.localizer, self.use_odometry = localizer, not args.no_odometry
        config = _track_config(localizer, args.particles)
        self.tracker = ParticleTracker(free_space(localizer, args.map), config)
        self.observe = ScanObservations(localizer, observation_sigma(localizer))

    def __call__(self, e: Estimate, observations: dict[str, float], odom: Any) -> TrackedEstimate:
        import numpy as np

        from pipeline.features import scan_row

        single = np.array([np.nan, np.nan]) if e.x is None else np.array([e.x, e.y])
        row, _ = scan_row(self.localizer.spec, observations)
        pose = None if odom is None or not self.use_odometry else (odom.x, odom.y, odom.yaw)
        point = self.tracker.step(e.t_s, single, pose, self.observe(row, single))
        out = TrackedEstimate(**asdict(e))
        out.track_x, out.track_y = float(point.xy[0]), float(point.xy[1])
        out.track_spread_m = round(point.spread_m, 3)
        if e.true_x is not None:
            out.track_error_m = float(np.hypot(point.xy[0] - e.true_x, point.xy[1] - e.true_y))
        return out


def locate_live(localizer: Localizer, config: Any, count: int, realtime: bool, timeout_s: float,
                as_json: bool, track: LiveTracker | None = None) -> list[Estimate]:
    """Scan with the configured scanner; in the simulator drive the autopilot while scanning.

    On a real robot only the WiFi scanner is opened (the base and the lidar stay untouched, so
    `locate` can run beside a survey).
    """
    from robot.devices import Devices

    if config.uses_simulator:
        from robot.factory import build

        devices, sim = build(config)
    else:
        from robot.core.clock import WallClock
        from robot.devices.drivers.build import build_scanner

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
            if track is not None:
                e = track(e, obs, None if session is None else session.stats().pose)
            _emit(e, as_json)
            out.append(e)
    finally:
        if session is not None:
            session.close()
        else:
            devices.wifi.close()
    return out


def _sim_session(devices: Any, sim: Any, config: Any) -> Any:
    from robot.core.session import SurveySession
    from robot.features.autopilot import Autopilot

    session = SurveySession(devices, sim.clock, config, initial_pose=sim.true_pose(),
                            survey_area=sim.world.survey_area)
    session.start()
    session.set_teleop(Autopilot.for_session(session))
    return session


def _advance(sim: Any, session: Any, realtime: bool) -> None:
    """Run the simulator (and the control loop) for 0.1 s of simulated time."""
    from robot.runner import run_fast

    start = time.monotonic()
    run_fast(sim, session, 0.1)
    if realtime:
        time.sleep(max(0.0, 0.1 - (time.monotonic() - start)))


def check_png(png: str | None, model: str, map_yaml: str | None, bag: str | None) -> None:
    """A track's PNG may not be the model's, the map's or the bag's files (one line, exit 2)."""
    if png is None:
        return
    from pathlib import Path

    from pipeline.outputs import guard_outputs

    model_dir = Path(model)
    model_files = sorted(model_dir.iterdir()) if model_dir.is_dir() else []
    guard_outputs([png], inputs=[map_yaml, *model_files], bags=[bag])


def run(args: argparse.Namespace) -> int:
    from pipeline.modeldir import load  # torch: only when locating

    if args.count is not None and args.count < 1:
        raise InputError(f"--count must be >= 1, got {args.count}")
    if args.png is not None and not args.track:
        raise InputError("--png draws a track: it needs --track")
    check_png(args.png, args.model, args.map, args.bag)
    localizer = load(args.model)
    if args.track and args.bag:
        tracked, report = track_bag(localizer, args)
        for e in tracked:
            _emit(e, args.json)
        if args.json:
            print_json({"summary": report}, lines=True)
        else:
            print(track_summary(report))
        return 0
    if args.bag:
        estimates = locate_bag(localizer, args.bag, args.count, args.json)
    else:
        from robot.config import load_config, replace_section

        config = load_config(args.config)
        if config.uses_simulator:
            seed = config.sim.seed + 1 if args.seed is None else args.seed
            config = replace_section(config, "sim", seed=seed)
        track = LiveTracker(localizer, args) if args.track else None
        estimates = locate_live(localizer, config, args.count or 10, args.realtime, args.timeout, args.json,
                                track)
    _summary(estimates, args.json)
    return 0
