"""A live session on one floor of a site (`drive --site DIR --floor F`).

`open_site_floor` opens the site and the floor's saved map: with a map, the session's pose
estimator is a `robot.features.sitelocalize.SitePoseEstimator` on it (global localization at start, the
operator's confirmation, tracking in the site frame); without one (the floor's first session)
the ordinary live estimator runs and its frame becomes the site frame. Each bag the session
closes is registered with the site (`register_bag`): copied into the floor's sessions/ with its
live trajectory (/survey/pose, already in the site frame) as the trajectory sidecar export
takes, and the floor map is extended with the cells this session saw that the map did not know.
"""

from __future__ import annotations

import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import BagError, InputError
from robot.config import Config
from robot.devices import Pose2D

__all__ = ["SiteFloor", "open_site_floor"]


@dataclass
class SiteFloor:
    """The site and floor a live session runs on.

    Attributes:
        site: the opened `pipeline.site.Site`.
        floor: the floor level.
        estimator: the site estimator when the floor has a map, else None (the first session).
        registered: names of the sessions this run registered.
        notes: one line per thing the operator should know (sessions that could not be read, ...).
    """

    site: Any
    floor: int
    estimator: Any = None
    registered: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    # closed bag → None (registered) or why not; the TUI's export waits for this session's bag
    _settled: dict[Path, str | None] = field(default_factory=dict, repr=False)
    _settle: threading.Condition = field(default_factory=threading.Condition, repr=False)

    @property
    def has_map(self) -> bool:
        return self.estimator is not None

    def history(self) -> Any:
        """The floor's earlier sessions as map layers (`pipeline.sitelayers.FloorHistory`)."""
        from pipeline.sitelayers import floor_history

        history, problems = floor_history(self.site, self.floor)
        self.notes.extend(p for p in problems if p not in self.notes)
        return history

    def listen(self, session: Any) -> None:
        """Register every bag `session` closes (and grow the floor map by its live map's new cells)."""

        def registered(bag: Path) -> None:
            grid_of = getattr(session.estimator, "map_grid", None)
            try:
                info = self.register_bag(bag, grid_of() if grid_of is not None else None)
            except Exception as exc:
                self._settled_as(bag, str(exc) or repr(exc))
                raise  # the session logs it; the bag stays where it was recorded
            self._settled_as(bag, None)
            session.note("recording", f"{bag.name} registered with site {self.site.name!r}, floor "
                         f"{self.floor}, as session {info.name}")

        session.bag_listeners.append(registered)

    def _settled_as(self, bag: Path, error: str | None) -> None:
        with self._settle:
            self._settled[Path(bag)] = error
            self._settle.notify_all()

    def wait_registered(self, bag: str | Path, timeout: float) -> tuple[bool, str | None]:
        """Wait up to `timeout` s for the listener to settle a bag this session closed.

        Returns:
            (settled, error): (True, None) registered; (True, why) it could not be; (False, None)
            not settled yet (a copy still running).
        """
        bag = Path(bag)
        with self._settle:
            self._settle.wait_for(lambda: bag in self._settled, timeout)
            return (True, self._settled[bag]) if bag in self._settled else (False, None)

    def register_bag(self, bag: str | Path, live_grid: Any = None) -> Any:
        """Register a closed bag of this session with the site floor → `pipeline.site.SessionInfo`.

        Args:
            bag: the rosbag2 directory (copied; the original stays where it was recorded).
            live_grid: the live estimator's occupancy grid (the floor map grows by its new cells;
                the floor's first session's grid becomes the floor map).
        """
        from pipeline import bagread
        from pipeline import site as sitemod
        from pipeline.slam import tum

        bag = Path(bag)
        try:
            with bagread.open_bag(bag) as b:
                traj = bagread.read_trajectory(b, "survey")
        except BagError as exc:
            raise InputError(f"{bag.name} not registered with the site: {exc}") from None
        est = self.estimator
        info = est.site_info() if est is not None else None
        localization = ({"method": "live", **info} if info is not None else
                        {"method": "first map", "pose": [0.0, 0.0, 0.0],
                         "status": "the floor's first session: its frame is the site frame"})
        session = sitemod.register_session(self.site, self.floor, bag,
                                           record={"localization": localization, "live": True})
        tum.save_refined(session.path, traj, {"source_frame": "site", "quality": "live",
                                              "site": str(self.site.root), "floor": self.floor})
        self.registered.append(session.name)
        if live_grid is not None:
            floor_grid = sitemod.load_floor_grid(self.site, self.floor)
            if floor_grid is None:
                floor_grid = live_grid
            else:
                sitemod.extend_grid(floor_grid, live_grid)
            paths = {n: t.xy for n, t in self.site.floor_trajectories(self.floor).items()}
            sitemod.save_floor_map(self.site, self.floor, floor_grid, paths)
        return session


def open_site_floor(site_dir: str | Path, floor: int | None, config: Config,
                    laser_mount: Pose2D | None = None, **estimator_options: Any) -> SiteFloor:
    """Open the site and floor for a live session.

    Raises:
        InputError: no floor given, not a site, a floor map that cannot be read, no lidar.
    """
    from pipeline import site as sitemod
    from pipeline.slam.mapio import read_map
    from pipeline.slam.prior_map import grid_from_pixels
    from robot.features.sitelocalize import SitePoseEstimator

    if floor is None:
        raise InputError("--site needs the floor: give --floor F (or set [survey] floor)")
    if config.lidar.backend == "none" or config.lidar.pose_estimator == "odom":
        why = "backend is 'none'" if config.lidar.backend == "none" else "pose_estimator is 'odom'"
        raise InputError(f"--site needs the lidar pose estimator (config [lidar] {why}): a site's map is "
                         "a lidar map")
    site = sitemod.open_site(site_dir)
    fp = site.floor_paths(floor)
    try:
        grid = sitemod.load_floor_grid(site, fp.floor)
    except (zipfile.BadZipFile, EOFError) as exc:  # a damaged npz is no zip at all
        raise InputError(f"{fp.map_npz}: cannot read the floor map (not a whole .npz: {exc})") from None
    if grid is None and fp.map_yaml.is_file():
        grid = grid_from_pixels(*read_map(fp.map_yaml))
    if grid is None:
        return SiteFloor(site, fp.floor)
    return SiteFloor(site, fp.floor, SitePoseEstimator(grid, laser_mount=laser_mount, **estimator_options))
