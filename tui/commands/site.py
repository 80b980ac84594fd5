"""`wifi-survey site init DIR` / `site show DIR`: a site folder holds a building's floor maps,
sessions, exports and models, every session of a floor in the floor's one frame (docs/sites.md).

A bag enters a site with `wifi-survey slam BAG --site DIR --floor F` (the floor's first bag
defines its map and frame; later ones are localized on that map wherever they started), and
`wifi-survey export --site DIR --floor F` merges every session of the floor into one dataset.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal
from tui.jsonout import print_json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("site", help="a building's site folder: floor maps, sessions, exports, models",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="site_verb", metavar="{init,show}", parser_class=type(p))
    sub.required = True
    init = sub.add_parser("init", help="create a site folder (new or empty directory)")
    init.add_argument("dir", help="the site folder to create")
    init.add_argument("--name", help="the site's name (default: the folder's name)")
    init.add_argument("--json", action="store_true", help="print the result as JSON")
    init.set_defaults(run=run_init)
    show = sub.add_parser("show", help="floors, maps, sessions (duration, scans, pose source), exports")
    show.add_argument("dir", help="the site folder")
    show.add_argument("--json", action="store_true", help="print the listing as JSON")
    show.set_defaults(run=run_show)


def run_init(args: argparse.Namespace) -> int:
    from pipeline.site import create_site

    site = create_site(args.dir, args.name)
    if args.json:
        print_json({"site": str(site.root), "name": site.name, "schema": site.schema,
                    "created": site.created})
    else:
        print(f"{site.root}: site {sanitize_for_terminal(site.name)!r} created (schema {site.schema}); "
              f"add a floor with `wifi-survey slam BAG --site {site.root} --floor F`")
    return 0


def describe_site(root: str | Path) -> dict[str, Any]:
    """The listing of `site show` (JSON-ready)."""
    from pipeline.site import load_floor_grid, open_site, session_summary

    site = open_site(root)
    floors = []
    for f in site.floors():
        fp = site.floor_paths(f)
        entry: dict[str, Any] = {"floor": f, "path": str(fp.root), "map": None}
        grid = load_floor_grid(site, f)
        if grid is not None:
            spec = grid.spec()
            entry["map"] = {"yaml": str(fp.map_yaml), "npz": str(fp.map_npz),
                            "size_m": [round(spec.nx * spec.cell, 2), round(spec.ny * spec.cell, 2)],
                            "resolution": spec.cell, "known_cells": int(grid.known().sum())}
        elif fp.map_yaml.is_file():
            entry["map"] = {"yaml": str(fp.map_yaml), "npz": None}
        entry["sessions"] = [session_summary(s) for s in site.sessions(f)]
        entry["exports"] = [str(p) for p in site.exports(f)]
        entry["models"] = sorted(str(p) for p in fp.models.iterdir()) if fp.models.is_dir() else []
        floors.append(entry)
    return {"site": str(site.root), "name": site.name, "schema": site.schema, "created": site.created,
            "floors": floors}


def run_show(args: argparse.Namespace) -> int:
    d = describe_site(args.dir)
    if args.json:
        print_json(d)
        return 0
    print(f"site {sanitize_for_terminal(d['name'])!r} ({d['site']}, schema {d['schema']}): "
          f"{len(d['floors'])} floor(s)")
    for f in d["floors"]:
        m = f["map"]
        where = ("no map yet" if m is None else f"map {m['yaml']}" + (
            f" ({m['size_m'][0]} × {m['size_m'][1]} m at {m['resolution']} m)" if m.get("npz") else
            " (map_server only: no map.npz to track against)"))
        print(f"floor {f['floor']}: {where}")
        for s in f["sessions"]:
            print("  " + _session_line(s))
        for e in f["exports"]:
            print(f"  export {e}")
        for e in f["models"]:
            print(f"  model {e}")
    return 0


def _session_line(s: dict[str, Any]) -> str:
    name = sanitize_for_terminal(s["name"])
    if "error" in s:
        return f"session {name}: {sanitize_for_terminal(s['error'])}"
    loc = s.get("localization") or {}
    how = loc.get("method", "?")
    if loc.get("pose"):
        x, y, yaw = loc["pose"]
        how += f" at ({x:.2f}, {y:.2f}, {yaw:.1f}°)"
    source = s["pose_source"] or "none (not in the site frame yet)"
    return (f"session {name}: {s['duration_s']:.1f} s, {s['wifi_scans']} WiFi scans, {s['lidar_scans']} "
            f"LiDAR scans, poses {source}, start {how}")


# ---------------------------------------------------------------------- slam --site
def add_site_options(p: argparse.ArgumentParser, *, slam: bool) -> None:
    """`--site DIR --floor F` (and for slam: --initial-pose, --session, --move)."""
    p.add_argument("--site", metavar="DIR", help="a site folder (`wifi-survey site init`); needs --floor")
    p.add_argument("--floor", metavar="F", help="the site floor (an integer level, as drive --floor)")
    if slam:
        p.add_argument("--initial-pose", nargs=3, type=float, metavar=("X", "Y", "YAW_DEG"),
                       help="with --site: the bag's start pose in the site frame (skips global localization)")
        p.add_argument("--session", metavar="NAME",
                       help="with --site: the session's name (default: the bag's)")
        p.add_argument("--move", action="store_true",
                       help="with --site: move the bag into the site (same filesystem) instead of copying it")


def check_site_options(args: argparse.Namespace, conflicts: dict[str, Any]) -> None:
    """--site needs --floor; --floor, --initial-pose... need --site; `conflicts` (option → value)
    cannot go with --site."""
    site_only = {"--floor": args.floor, "--initial-pose": getattr(args, "initial_pose", None),
                 "--session": getattr(args, "session", None), "--move": getattr(args, "move", False) or None}
    if args.site is None:
        given = [k for k, v in site_only.items() if v is not None]
        if given:
            raise InputError(f"{', '.join(given)} only with --site DIR")
        return
    if args.floor is None:
        raise InputError("--site needs --floor F (the floor's integer level)")
    from pipeline.floors import parse_floor

    args.floor = parse_floor(args.floor, "--floor")
    bad = [k for k, v in conflicts.items() if v]
    if bad:
        raise InputError(f"--site keeps its files in the site: not with {', '.join(bad)}")


def run_slam_site(args: argparse.Namespace) -> int:
    """`slam BAG --site DIR --floor F`: the bag into the floor's frame, registered, the map extended."""
    import time

    from pipeline import site as sitemod
    from pipeline.slam import tum
    from pipeline.slam.frontend import SlamParams
    from pipeline.slam.global_match import ScanMap
    from pipeline.slam.site_slam import given_start, localize_start, slam_in_site

    site = sitemod.open_site(args.site)
    fp = site.floor_paths(args.floor)
    bag, dest = sitemod.check_new_session(site, fp.floor, args.bag, args.session)
    name = dest.name
    floor_grid = sitemod.load_floor_grid(site, fp.floor)
    if floor_grid is None and fp.map_yaml.is_file():
        raise InputError(f"{fp.root}: a map_server map without map.npz cannot be tracked against or "
                         "extended; move it away to start the floor from this bag")
    t0 = time.process_time()
    if args.initial_pose is not None:
        start = given_start(*args.initial_pose)
    elif floor_grid is None:
        start = None  # the floor's first bag: its own frame becomes the site frame
    else:
        start = localize_start(str(bag), ScanMap.from_grid(floor_grid), args.scan_topic,
                               use_odometry=not args.no_odom)
    params = SlamParams.offline() if args.quality == "full" else SlamParams()
    if start is None:
        from pipeline.slam.offline import run_slam

        result = run_slam(bag, params, loop_closure=args.loop_closure, use_odometry=not args.no_odom,
                          topic=args.scan_topic)
        localization: dict[str, Any] = {"method": "first map", "pose": [0.0, 0.0, 0.0],
                                        "status": "the floor's first session: its frame is the site frame"}
    else:
        result = slam_in_site(str(bag), start, floor_grid, params, args.loop_closure, not args.no_odom,
                              args.scan_topic)
        localization = start.as_dict()
    summary: dict[str, Any] = {
        "bag": str(bag), "site": str(site.root), "floor": fp.floor, "session": name,
        "localization": localization, "scans": result.scans, "keyframes": result.keyframes,
        "degraded_scans": result.degraded, "statuses": dict(result.statuses),
        "loop_closures": result.loop_closures, "notes": result.notes,
    }
    session = sitemod.register_session(site, fp.floor, bag, name, move=args.move,
                                       record={"localization": localization})
    meta = {k: v for k, v in summary.items() if k not in ("bag", "notes")}
    tum.save_refined(session.path, result.trajectory,
                     {**meta, "source_frame": "site", "quality": args.quality})
    if floor_grid is None:
        floor_grid, added = result.grid, int(result.grid.known().sum())
    else:
        added = sitemod.extend_grid(floor_grid, result.grid).cells_added
    paths = {n: t.xy for n, t in site.floor_trajectories(fp.floor).items()}
    sitemod.save_floor_map(site, fp.floor, floor_grid, paths)
    summary.update(session_path=str(session.path), map=str(fp.map_yaml), map_cells_added=added,
                   cpu_s=round(time.process_time() - t0, 2))
    sitemod.write_session_record(session.path, {**session.record, "slam": {
        k: summary[k] for k in ("scans", "keyframes", "degraded_scans", "loop_closures", "map_cells_added")}})
    if args.json:
        print_json(summary)
        return 0
    loc = summary["localization"]
    print(f"slam --site: {name} on floor {fp.floor} of {sanitize_for_terminal(site.name)!r}: "
          f"{result.scans} scans, {result.degraded} degraded, {result.loop_closures} loop closures")
    print(f"  start: {loc['method']}: {sanitize_for_terminal(loc['status'])}")
    print(f"  session: {session.path} (trajectory in the site frame)")
    print(f"  map: {fp.map_yaml} (+{added} cells{', new floor' if loc['method'] == 'first map' else ''})")
    return 0


# ---------------------------------------------------------------------- export --site
def floor_dataset_path(exports: Path, floor: int) -> Path:
    """The floor's merged dataset that `export --site` writes by default (and the TUI's `e`)."""
    return Path(exports) / f"floor{floor}.csv"


def site_export_bags(site_dir: str, floor: int) -> tuple[list[str], Path]:
    """The session bags of a floor (each with its trajectory in the site frame) and the floor's
    exports folder.

    Raises:
        InputError: the floor has no sessions, or one has no site-frame trajectory (it would be
            exported in its own frame, silently wrong in a merged dataset).
    """
    from pipeline.site import open_site

    site = open_site(site_dir)
    fp = site.floor_paths(floor)
    sessions = site.sessions(fp.floor)
    if not sessions:
        raise InputError(f"site {site.root}: floor {fp.floor} has no sessions "
                         f"(add one with `wifi-survey slam BAG --site {site.root} --floor {fp.floor}`)")
    lost = [s.name for s in sessions if not s.has_trajectory()]
    if lost:
        raise InputError(f"site {site.root}: session(s) {', '.join(lost)} of floor {fp.floor} have no "
                         "trajectory in the site frame (run `wifi-survey slam BAG --site ...` for them)")
    return [str(s.path) for s in sessions], fp.exports
