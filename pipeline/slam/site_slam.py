"""A bag into a site's frame: global localization of its first scans on the floor map, then SLAM
from that pose against (and extending) the floor map.

`slam BAG --site DIR --floor F` runs this; the floor's first session defines the site frame (its
own SLAM map becomes the floor map), every later one is found on that map wherever it started
(`pipeline.slam.global_match`), so its trajectory, and every label of its export, is in the one
frame of the floor.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import numpy as np

from pipeline import bagread
from pipeline.errors import BagError, InputError
from pipeline.slam.frontend import SlamParams
from pipeline.slam.global_match import GlobalMatcher, GlobalParams, Localization, ScanMap
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.offline import (
    OfflineResult,
    Progress,
    _odometry_lookup,
    iter_scans,
    laser_mount_of,
    odometry_of,
    run_slam,
)
from pipeline.slam.scan import deskew
from pipeline.slam.se2 import compose, relative
from pipeline.trajectory import NS_PER_S

INITIAL_POSE_HINT = "give the start pose with --initial-pose X Y YAW_DEG (site frame, metres and degrees)"


@dataclass(frozen=True)
class StartPose:
    """Where a bag starts in the site frame.

    Attributes:
        pose: (3,) base_link in the site frame at the bag's first scan.
        method: "global" (found on the floor map) or "given" (--initial-pose).
        status: the localization's one line ("ok: (x, y, θ) score s", ...).
        score: mean likelihood of the scan on the map at `pose` (NaN when given).
        ambiguity: rival score / best score (0: no rival).
        scan_index: which of the first scans was localized.
        seconds: wall time of the search.
    """

    pose: np.ndarray
    method: str
    status: str
    score: float = math.nan
    ambiguity: float = 0.0
    scan_index: int = 0
    seconds: float = 0.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready (the session record's "localization")."""
        x, y, yaw = (float(v) for v in self.pose)
        return {"method": self.method, "pose": [round(x, 4), round(y, 4), round(math.degrees(yaw), 3)],
                "status": self.status, "score": None if math.isnan(self.score) else round(self.score, 4),
                "ambiguity": round(self.ambiguity, 4), "scan_index": self.scan_index,
                "seconds": round(self.seconds, 3)}


def given_start(x: float, y: float, yaw_deg: float) -> StartPose:
    """An operator's start pose (`--initial-pose X Y YAW_DEG`)."""
    values = (x, y, yaw_deg)
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"--initial-pose needs finite X Y YAW_DEG, got {values}")
    pose = np.array([x, y, math.radians(yaw_deg)])
    return StartPose(pose, "given", f"given: ({x:.2f}, {y:.2f}, {yaw_deg:.1f}°)")


def localize_start(bag_path: str, scan_map: ScanMap, topic: str = "/scan", tries: int = 3,
                   params: GlobalParams | None = None, use_odometry: bool = True) -> StartPose:
    """Find the bag's start pose on a floor map from its first scans (the first found and
    unambiguous of up to `tries`; later scans are carried back to the first by odometry).

    Raises:
        InputError: no scan was localized unambiguously (names --initial-pose), no scans.
    """
    matcher = GlobalMatcher(scan_map, params)
    tried: list[Localization] = []
    with bagread.open_bag(bag_path) as bag:
        if not bag.has(topic):
            raise BagError(f"bag {bag_path}: no LaserScan on {topic} (topics: {bag.info.topic_list()})")
        odom = odometry_of(bag)[0] if use_odometry else None
        first = next((m.msg.header.frame_id.lstrip("/") for m in bag.messages([topic])), "")
        mount, _ = laser_mount_of(bag, first)
        pose_at = _odometry_lookup(odom)  # None without odometry
        ref0: float | None = None
        for k, (stamp, _frame, sp) in enumerate(iter_scans(bag, topic, matcher.params.max_range)):
            if k >= (tries if pose_at is not None else 1):
                break
            ref = stamp / NS_PER_S + sp.duration
            ref0 = ref if ref0 is None else ref0
            points = deskew(sp.points, stamp / NS_PER_S + sp.times, ref, pose_at, mount)
            loc = matcher.match(points)
            tried.append(loc)
            if loc.ok:
                pose = loc.pose
                if k and pose_at is not None:  # back to the first scan by odometry
                    both = pose_at(np.array([ref0, ref]))
                    pose = compose(loc.pose, relative(both[1], both[0]))
                return StartPose(pose, "global", loc.status, loc.score, loc.ambiguity, k,
                                 sum(t.seconds for t in tried))
    if not tried:
        raise BagError(f"bag {bag_path}: {topic} has no scans")
    worst = max(tried, key=lambda t: t.score)
    raise InputError(f"could not place {bag_path} on the floor map from its first {len(tried)} scan(s) "
                     f"({worst.status}); {INITIAL_POSE_HINT}")


def slam_in_site(bag_path: str, start: StartPose, floor_grid: OccupancyGrid | None,
                 params: SlamParams | None = None, loop_closure: bool | None = None,
                 use_odometry: bool = True, topic: str = "/scan",
                 progress: Progress | None = None) -> OfflineResult:
    """SLAM over the bag from `start`, tracking against a copy of the floor map (None: the first
    session, whose own map will become the floor map). The result's trajectory is in the site
    frame; its grid holds the floor map plus what the session saw (or only the latter after a
    pose-graph rebuild), to be merged with `pipeline.site.extend_grid`."""
    params = params or SlamParams.offline()
    grid = None
    if floor_grid is not None:
        # Track at the floor map's resolution (a live-recorded floor map may be 5 cm, offline 4 cm).
        params = replace(params, resolution=floor_grid.resolution)
        grid = copy.deepcopy(floor_grid)  # run_slam extends the grid it tracks against
    return run_slam(bag_path, params, loop_closure=loop_closure, use_odometry=use_odometry, topic=topic,
                    progress=progress, initial_pose=start.pose, initial_grid=grid)
