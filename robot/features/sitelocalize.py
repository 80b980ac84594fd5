"""Start a session in a site's saved floor map: global localization, the operator's word, tracking.

A robot on a floor that a site has mapped (issue 12) need not start where the map was started.
`SitePoseEstimator` is the live lidar estimator (`robot.core.pose.ScanMatchEstimator`) seeded with the
floor's map, with a start-up phase in front of it:

1. **localizing** — the first scan (the robot at rest) is matched against the whole map and every
   heading (`pipeline.slam.global_match.GlobalMatcher`, branch and bound), in a background thread;
2. **proposed** — the answer is a proposal: ok, ambiguous (with the rival as an alternative) or
   not found (the best guess, to be corrected). The operator sees the robot drawn at the proposed
   pose on the map and confirms it, moves it (`nudge`), picks the alternative (`choose_next`) or
   searches again on the newest scan (`relocalize`). Meanwhile `motion_hold()` says why the robot
   must not move: the session sends only zero velocity, and no recording starts, until the pose is
   confirmed (a survey labelled in a wrong frame is worse than none);
3. **tracking** — `confirm()` matches the newest scan in a small window around the operator's
   pose (so a rough nudge is enough), sets map→odom, and from then on every scan is tracked
   against the saved map, which grows only into cells it did not know (`PriorMapGrid`).

With `auto_confirm` (headless runs) an unambiguous answer scoring at least `CONFIDENT_SCORE` is
confirmed without asking.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.slam.frontend import SlamParams
from pipeline.slam.global_match import GlobalMatcher, GlobalParams, Localization, ScanMap
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.prior_map import PriorMapGrid
from pipeline.slam.scan import scan_points
from pipeline.slam.se2 import compose, inverse, transform_points, wrap
from robot.core.pose import ScanMatchEstimator
from robot.devices import LaserScanData, Pose2D

NUDGE_M = 0.10  # one arrow key moves the proposed pose this far (m) ...
NUDGE_RAD = math.radians(5.0)  # ... one [ / ] turns it this much
CONFIRM_WINDOW_M = 0.3  # confirm() searches this far around the operator's pose (a square) ...
CONFIRM_WINDOW_RAD = math.radians(10.0)  # ... and headings within this
MIN_SCAN_POINTS = 40
# A scan of the mapped scene scores ~0.9 at its true pose (0.93-0.98 in the simulator); a wrong
# "ok" answer was seen at 0.68 (a start whose cells the map had never seen free, so the true pose
# was no candidate). Auto-confirmation needs this much; the dialog warns below it.
CONFIDENT_SCORE = 0.8

WAITING, LOCALIZING, PROPOSED, TRACKING = "waiting", "localizing", "proposed", "tracking"


@dataclass(frozen=True)
class SiteProposal:
    """The pose offered to the operator.

    Attributes:
        pose: base_link in the site map, after the operator's nudges.
        kind: "ok" | "ambiguous" | "not found".
        text: the search's one line (`Localization.status`).
        candidates: the search's answers, best first (then its rival, if any).
        choice: the candidate the proposal started from.
        score: the chosen candidate's match score (0..1).
        nudges: how many times the operator moved or turned it.
    """

    pose: Pose2D
    kind: str
    text: str
    candidates: tuple[Pose2D, ...]
    choice: int
    score: float
    nudges: int = 0


def proposal_from(loc: Localization) -> SiteProposal:
    """What the operator is offered for a global search's answer."""
    kind = "ok" if loc.ok else "ambiguous" if loc.ambiguous else "not found"
    found = [loc.pose] + ([loc.rival] if loc.rival is not None else [])
    candidates = tuple(_pose2d(p) for p in found if np.all(np.isfinite(p)))
    if not candidates:  # nothing matched at all: start from the site's origin (where its map began)
        candidates = (Pose2D(0.0, 0.0, 0.0),)
    return SiteProposal(candidates[0], kind, loc.status, candidates, 0, float(loc.score))


class SitePoseEstimator(ScanMatchEstimator):
    """`ScanMatchEstimator` in a site's saved floor map, started by global localization.

    Args:
        prior: the floor's saved map (copied; extended only where it knew nothing).
        params: front-end tuning (default: live).
        laser_mount: base_link → laser.
        global_params: tuning of the global search.
        auto_confirm: confirm an unambiguous, confident answer without the operator (headless runs).
        background: run the global search in a thread (False: inline, deterministic for tests).
    """

    name = "lidar+site"

    def __init__(
        self,
        prior: OccupancyGrid,
        *,
        params: SlamParams | None = None,
        laser_mount: Pose2D | None = None,
        global_params: GlobalParams | None = None,
        auto_confirm: bool = False,
        background: bool = True,
    ) -> None:
        if not prior.known().any():
            raise InputError("the site's floor map is empty: nothing to localize in")
        super().__init__(params, laser_mount, prior_map=PriorMapGrid(prior))
        self.matcher = GlobalMatcher(ScanMap.from_grid(prior), global_params)
        self.auto_confirm = auto_confirm
        self.background = background
        self._site_lock = threading.Lock()
        self._phase = WAITING
        self._proposal: SiteProposal | None = None
        self._latest: tuple[np.ndarray, np.ndarray] | None = None  # (points in base_link, odom pose)
        self._odom_now: np.ndarray | None = None
        self._publish = False  # a new map→odom for the session at the next scan
        self._settling = False  # the session has the confirmed map→odom; its pose follows at the next odom
        self._confirmed: dict[str, Any] | None = None
        self._thread: threading.Thread | None = None
        self._proposal_odom = np.zeros(3)  # odom at the scan the proposal was found on

    # ------------------------------------------------------------------ PoseEstimator
    def update_odom(self, stamp_ns: int, odom_pose: Pose2D) -> None:
        super().update_odom(stamp_ns, odom_pose)
        with self._site_lock:
            self._odom_now = np.array([odom_pose.x, odom_pose.y, odom_pose.yaw])
            self._settling = False

    def update_scan(self, scan: LaserScanData) -> Pose2D | None:
        if self.phase == TRACKING:
            changed = super().update_scan(scan)
            with self._site_lock:
                publish, self._publish = self._publish, False
                self._settling = self._settling or publish
            return changed if changed is not None or not publish else self.map_to_odom()
        with self._site_lock:
            odom = self._odom_now
        if odom is None:
            with self._lock:
                self._status = "waiting for odometry"
            return None
        points = self._points(scan)
        start = False
        with self._site_lock:
            self._latest = (points, odom.copy())
            if self._phase == WAITING and len(points) >= MIN_SCAN_POINTS:
                self._phase, start = LOCALIZING, True
            publish, self._publish = self._publish, False
        if start:
            self._start_search(points, odom)
        return self.map_to_odom() if publish else None

    def status(self) -> str:
        phase = self.phase
        if phase == TRACKING:
            return super().status()
        if phase == PROPOSED:
            p = self.proposal()
            assert p is not None
            return f"site: {p.kind}, confirm the pose (robot held)"
        return "site: localizing in the floor map (robot held)"

    # ------------------------------------------------------------------ the operator's part
    @property
    def phase(self) -> str:
        """"waiting" | "localizing" | "proposed" | "tracking"."""
        with self._site_lock:
            return self._phase

    def motion_hold(self) -> str | None:
        """Why the robot must not move now (None once the pose is confirmed and the session's pose
        is in the site frame: the confirmed map→odom reaches it at the next scan, its pose at the
        odometry after that)."""
        with self._site_lock:
            if self._phase == TRACKING and not self._publish and not self._settling:
                return None
            return "the pose in the site map is not confirmed yet"

    def proposal(self) -> SiteProposal | None:
        """The pose offered to the operator (None before the first search has answered)."""
        with self._site_lock:
            return self._proposal

    def nudge(self, dx: float = 0.0, dy: float = 0.0, dyaw: float = 0.0) -> SiteProposal:
        """Move the proposed pose by (dx, dy) m in the map frame and turn it by dyaw rad."""
        with self._site_lock:
            p = self._require_proposal()
            pose = Pose2D(p.pose.x + dx, p.pose.y + dy, float(wrap(p.pose.yaw + dyaw)))
            return self._set_proposal(replace(p, pose=pose, nudges=p.nudges + 1))

    def choose_next(self) -> SiteProposal:
        """Start over from the search's next answer (the rival of an ambiguous match)."""
        with self._site_lock:
            p = self._require_proposal()
            k = (p.choice + 1) % len(p.candidates)
            return self._set_proposal(replace(p, pose=p.candidates[k], choice=k, nudges=0))

    def relocalize(self) -> None:
        """Search the whole map again on the newest scan (the robot was moved by hand)."""
        with self._site_lock:
            if self._phase in (LOCALIZING, TRACKING) or self._latest is None:
                return
            self._phase = LOCALIZING
            points, odom = self._latest
        self._start_search(points, odom)

    def confirm(self) -> Pose2D:
        """Take the proposed pose: refine it on the newest scan, then track from there.

        Returns the pose tracking starts from (base_link in the map, at the newest scan).

        Raises:
            InputError: nothing proposed yet, or already tracking.
        """
        with self._site_lock:
            if self._phase == TRACKING:
                raise InputError("the pose is confirmed already")
            p = self._require_proposal()
            assert self._latest is not None
            points, odom = self._latest
            ref = self._proposal_odom
        # The proposal is map→base at the scan it was found on; carry it to the newest scan.
        guess = compose(compose(_array(p.pose), inverse(ref)), odom)
        loc = self.matcher.match(points, center=guess, linear_window=CONFIRM_WINDOW_M,
                                 angular_window=CONFIRM_WINDOW_RAD)
        pose = loc.pose if loc.found else guess
        m2o = compose(pose, inverse(odom))
        self.set_map_to_odom(_pose2d(m2o))
        with self._site_lock:
            self._phase = TRACKING
            self._publish = True
            self._confirmed = {
                "localization": p.kind, "search": p.text, "nudges": p.nudges, "choice": p.choice,
                "proposed_pose": _listed(_array(p.pose)), "pose": _listed(pose),
                "refined": bool(loc.found), "refine_score": round(float(loc.score), 4),
                "map_to_odom": _listed(m2o),
            }
        return _pose2d(pose)

    def site_info(self) -> dict[str, Any] | None:
        """How the session was placed in the site (for the bag's start event), None before confirm."""
        with self._site_lock:
            return None if self._confirmed is None else dict(self._confirmed)

    def wait_for_proposal(self, timeout_s: float = 30.0) -> SiteProposal | None:
        """Block until the running search has answered (tests and headless runs)."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
        return self.proposal()

    # ------------------------------------------------------------------ internals
    def _points(self, scan: LaserScanData) -> np.ndarray:
        """The scan's valid returns in base_link (the robot stands still: no de-skew needed)."""
        sp = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                         scan.range_max, scan.time_increment, self.slam.params.max_range)
        return transform_points(self.laser_mount, sp.points)

    def _start_search(self, points: np.ndarray, odom: np.ndarray) -> None:
        if not self.background:
            self._search(points, odom)
            return
        self._thread = threading.Thread(target=self._search, args=(points, odom), daemon=True,
                                        name="site-localize")
        self._thread.start()

    def _search(self, points: np.ndarray, odom: np.ndarray) -> None:
        try:
            proposal = proposal_from(self.matcher.match(points))
        except Exception as exc:  # the operator places the robot by hand (nudges from the origin)
            origin = Pose2D(0.0, 0.0, 0.0)
            proposal = SiteProposal(origin, "not found", f"not found: the search failed ({exc!r})",
                                    (origin,), 0, 0.0)
        with self._site_lock:
            self._proposal_odom = odom.copy()
            self._set_proposal(proposal)
            self._phase = PROPOSED
        if self.auto_confirm and proposal.kind == "ok" and proposal.score >= CONFIDENT_SCORE:
            self.confirm()

    def _require_proposal(self) -> SiteProposal:
        if self._proposal is None:
            raise InputError("no pose proposed yet: the global localization is still running")
        return self._proposal

    def _set_proposal(self, proposal: SiteProposal) -> SiteProposal:
        """(under _site_lock) Show `proposal`: the session places the robot there at the next scan."""
        self._proposal = proposal
        m2o = compose(_array(proposal.pose), inverse(self._proposal_odom))
        with self._lock:
            self._map_to_odom = m2o
        self._publish = True
        return proposal




def _array(p: Pose2D) -> np.ndarray:
    return np.array([p.x, p.y, p.yaw])


def _pose2d(p: np.ndarray) -> Pose2D:
    return Pose2D(float(p[0]), float(p[1]), float(wrap(p[2])))


def _listed(p: np.ndarray) -> list[float]:
    return [round(float(v), 5) for v in p]
