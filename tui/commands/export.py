"""`wifi-survey export BAG… -o NAME.csv`: survey bag(s) → fingerprint CSV (+ NAME.aps.csv, NAME.survey.json,
NAME.rows.csv).

Each WiFi scan becomes one reference point: its position comes from the pose source (default
auto: the refined trajectory of `wifi-survey slam` if stored with the bag, else tf
map→odom→base_link, /survey/pose, AMCL/slam_toolbox/cartographer pose topics — a sparse one
(AMCL at 0.5 Hz) fused with the dense odometry beside it — else odometry; one line says which
and why) aligned
by --method (interp: pose interpolated at the scan's median seen time;
nearest: nearest pose stamp; dtw: the paper's dynamic time warping). docs/alignment.md compares
them. When the survey recorded the floor (`drive --floor`, the TUI's `f`), each row's floor and
building go to NAME.rows.csv (`floor`, `building`) and survey.json lists the floors' row counts.

Several bags (surveys of one floor in one frame) give one dataset: the union of their APs, each
row's bag in NAME.rows.csv's `session` column (the bag's name), survey.json's totals plus one
entry per session; `train --split session` / `--test-session NAME` then hold out whole surveys.
"""

from __future__ import annotations

import argparse

from pipeline.errors import InputError
from pipeline.options import DEFAULT_CELL_M, DEFAULT_MAX_GAP_S, DEFAULT_SCAN_TIME, METHODS, SCAN_TIME_RULES
from pipeline.text import sanitize_for_terminal
from tui.commands.site import add_site_options, check_site_options, floor_dataset_path, site_export_bags
from tui.jsonout import print_json
from tui.options import positive_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("export", help="bag(s) → fingerprint CSV (+NAME.aps.csv, NAME.survey.json)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", nargs="*",
                   help="survey bag (rosbag2 directory, or a .db3/.mcap file); several: one merged dataset")
    p.add_argument("-o", "--output",
                   help="fingerprint CSV to write (required; --site: default "
                   "SITE/floors/F/exports/floorF.csv)")
    p.add_argument("--method", choices=METHODS, default="interp", help="time alignment (default: interp)")
    p.add_argument("--pose-source", default="auto",
                   help="where poses come from: auto (default), a named source (docs/pipeline.md lists "
                   "them; an unknown name is refused with the list), topic:/NAME (any "
                   "Odometry/PoseStamped/PoseWithCovarianceStamped topic), or fused:/NAME (that topic's "
                   "sparse map-frame poses fused with the bag's odometry)")
    rules = "; ".join(f"{k}: {v}" for k, v in SCAN_TIME_RULES.items())
    p.add_argument("--scan-time", choices=SCAN_TIME_RULES, default=DEFAULT_SCAN_TIME,
                   help=f"the one time of a scan — {rules} (default: {DEFAULT_SCAN_TIME})")
    p.add_argument("--max-gap", type=positive_float, default=DEFAULT_MAX_GAP_S,
                   help=f"drop scans spanning a pose gap longer than this, s (default: {DEFAULT_MAX_GAP_S})")
    p.add_argument("--cell", type=positive_float, default=DEFAULT_CELL_M,
                   help=f"grid cell for the covered area, m (default: {DEFAULT_CELL_M})")
    p.add_argument("--hash-bssids", action="store_true",
                   help="privacy: replace BSSIDs by keyed hashes (stable for one --salt) in CSV + aps.csv")
    p.add_argument("--salt", default=None,
                   help="secret for --hash-bssids; the same salt gives the same names across exports "
                   "(default: a random salt, not stored)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print survey.json's content as JSON")
    add_site_options(p, slam=False)  # --site DIR --floor F: every session of the floor, one dataset
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.export import export_bags
    from pipeline.floors import describe_floors
    if args.salt is not None and not args.hash_bssids:
        raise InputError("--salt only makes sense with --hash-bssids")
    check_site_options(args, {"BAG": args.bag})
    if args.site is not None:
        args.bag, exports = site_export_bags(args.site, args.floor)
        if args.output is None:
            exports.mkdir(parents=True, exist_ok=True)
            args.output = str(floor_dataset_path(exports, args.floor))
    elif not args.bag:
        raise InputError("give the survey BAG(s), or --site DIR --floor F")
    if not args.output:
        raise InputError("-o/--output NAME.csv is required")
    result = export_bags(args.bag, args.output, args.method, args.pose_source, force=args.force,
                        max_gap_s=args.max_gap, cell=args.cell, scan_time=args.scan_time,
                        hash_bssids=args.hash_bssids, salt=args.salt,
                        floor=args.floor if args.site is not None else None)
    s = result.survey
    if args.json:
        print_json({**s, "files": {k: str(v) for k, v in result.paths.items()}})
        return 0
    dropped = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s["scans_dropped"].items() if v) or "none"
    excluded = sum(s["excluded_values"].values())
    dropped += f"; excluded: {excluded} impossible value(s) (see the note)" if excluded else ""
    rate = f"{s['rp_per_m2']:.1f} RP/m²" if s["rp_per_m2"] else "- RP/m²"
    print(f"{result.paths['csv']}: {s['rp_count']} reference points × {s['aps']} APs "
          f"({args.method}, poses from {s['pose_source']} in {s['pose_frame']}; dropped: {dropped})")
    print(f"  pose source: {sanitize_for_terminal(s['pose_source_choice'])}")
    print(f"  area covered {s['area_covered_m2']:.2f} m², {rate}, "
          f"{(s['rp_per_s'] or 0):.2f} RP/s over {s['duration_s']:.1f} s")
    dt = s["residual_dt_s"]
    if dt:
        print(f"  |Δt| to matched pose: median {dt['median'] * 1000:.1f} ms, max {dt['max'] * 1000:.1f} ms")
    if s["ground_truth"]:
        g = s["ground_truth"]
        print(f"  label error vs /sim/ground_truth: mean {g['err_mean_m']:.3f} m, "
              f"median {g['err_median_m']:.3f} m, p95 {g['err_p95_m']:.3f} m")
    if s.get("floors"):
        print(f"  floors: {describe_floors(s['floors'])}")
    for part in s.get("sessions", []):
        print(f"  session {sanitize_for_terminal(part['session'])}: {part['rp_count']} reference points, "
              f"poses from {part['pose_source']}")
    for note in s["notes"]:  # notes may quote the bag (frame names, a sidecar's text)
        print(f"  note: {sanitize_for_terminal(note)}")
    print(f"  also wrote {result.paths['aps'].name}, {result.paths['survey'].name}, "
          f"{result.paths['rows'].name}")
    return 0
