"""A track of a bag's scans: the inputs a tracker needs, running it, and scoring it.

`track_inputs` reads a bag once: every scan's time, its single-scan estimate by the model, the
odometry pose at the scan (wheel odometry `/odom`, else tf odom→base_link; none: constant-velocity motion),
and the true pose (the simulator's `/sim/ground_truth`) or, failing that, the bag's own map-frame
poses as the reference. `run_track` filters (and smooths) them; `track_errors` scores a track
beside the single-scan estimates it was made from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.errors import InputError
from pipeline.estimators import GPPart, leaf_parts, place_key, survey_positions
from pipeline.features import scan_row, transform
from pipeline.radiomap import GPRadioMap
from pipeline.tracking import FreeSpace, Observation, ParticleTracker, TrackConfig, TrackPoint

if TYPE_CHECKING:
    from pipeline.modeldir import Localizer

NS_PER_S = 1_000_000_000
TRACK_CELL_M = 0.1  # the map's free space for the filter (walls kept: pipeline.tracking.FreeSpace.coarsened)
ODOMETRY_SOURCES = ("odom", "tf-odom")
MIN_SIGMA_M, MAX_SIGMA_M = 0.3, 15.0
GP_SHARE = 1.0  # of the observation: the radio map's posterior (the rest: the single-scan estimate)
GP_COMPONENTS = 64
RADIAL_PER_SIGMA = math.sqrt(math.pi / 2)  # mean radial error of a 2-D Gaussian of per-axis std σ


@dataclass
class TrackInput:
    """Per scan, in time order."""

    t_s: np.ndarray  # (n,) seconds since the first scan
    single: np.ndarray  # (n, 2) single-scan estimates (NaN: the scan had no AP the model knows)
    aps_heard: np.ndarray  # (n,) int
    aps_known: np.ndarray  # (n,) int: of them, APs the model knows
    odom: np.ndarray | None  # (n, 3) odometry x, y, yaw in its own frame (NaN outside it)
    reference: np.ndarray | None  # (n, 2) true / reference positions (NaN where unknown)
    reference_name: str = ""  # "ground truth" or the pose source
    observations: list[Observation | None] | None = None  # default: Gaussians around `single`


@dataclass
class Track:
    """A tracker's output over a TrackInput."""

    points: list[TrackPoint]
    smoothed: np.ndarray | None  # (n, 2)
    used_odometry: bool

    @property
    def filtered(self) -> np.ndarray:
        return np.array([p.xy for p in self.points]).reshape(-1, 2)

    @property
    def spread(self) -> np.ndarray:
        return np.array([p.spread_m for p in self.points])


def free_space(localizer: Localizer, map_yaml: str | Path | None) -> FreeSpace:
    """Where the tracked device can be: the map's free space (on TRACK_CELL_M cells), or without a
    map the surroundings of the survey's positions (no walls).

    Raises:
        InputError: no map and a model that stores no survey positions (a DNN alone).
    """
    if map_yaml is not None:
        from pipeline.slam.mapio import read_map

        spec, pixels = read_map(map_yaml)
        try:
            return FreeSpace.from_map(spec, pixels).coarsened(TRACK_CELL_M)
        except ValueError as exc:
            raise InputError(f"{map_yaml}: {exc}") from None
    positions = survey_positions(localizer.regressor)
    if positions is None:
        raise InputError("tracking without a map needs a model that stores its survey's positions "
                         "(auto, knn, wknn): give --map MAP.yaml (`wifi-survey slam` writes one)")
    return FreeSpace.around(positions)


def observation_sigma(localizer: Localizer) -> float:
    """The per-axis error of the model's single-scan estimates: from its held-out mean error
    (model.json metrics), else the default of `TrackConfig`."""
    holdout = (localizer.meta.get("metrics") or {}).get("holdout") or {}
    mean = (holdout.get("vs_truth") or holdout.get("vs_labels") or {}).get("mean")
    if mean is None or not math.isfinite(float(mean)):
        return TrackConfig().sigma_m
    return float(np.clip(float(mean) / RADIAL_PER_SIGMA, MIN_SIGMA_M, MAX_SIGMA_M))


class ScanObservations:
    """Per scan, what it says about the position (`pipeline.tracking.Observation`): the model's
    single-scan estimate as a Gaussian of its held-out error, mixed — when the model has a
    Gaussian-process radio map — with that map's posterior over its grid (the GP_COMPONENTS most
    likely grid points): per-AP signal fields, the observation model of robot WiFi localisation
    (Ferris, Hähnel & Fox 2006), which keeps a second candidate place alive where the point
    estimate averages two."""

    def __init__(self, localizer: Localizer, sigma_m: float, gp_share: float = GP_SHARE) -> None:
        self.localizer, self.sigma_m = localizer, sigma_m
        self.gp = next((p for p in leaf_parts(localizer.regressor) if isinstance(p, GPPart)), None)
        self.gp_share = gp_share if self.gp is not None else 0.0
        self._steps: dict[int, float] = {}

    def __call__(self, row: np.ndarray, single: np.ndarray) -> Observation | None:
        """`row`: (1, m) RSSI in the model's AP order; `single`: its (2,) estimate (NaN: none)."""
        if not np.all(np.isfinite(single)):
            return None
        point = Observation.point(single, self.sigma_m)
        if self.gp is None or self.gp_share <= 0:
            return point
        radio = self._map_of(row)
        loglik = radio.loglik(transform(self.gp.spec, row))[0] / radio.temperature
        top = np.argsort(loglik)[-GP_COMPONENTS:]
        w = np.exp(loglik[top] - loglik[top].max())
        gp = Observation(radio.grid[top], w / w.sum(), np.full(len(top), self._step(radio)))
        if self.gp_share >= 1.0:
            return gp
        return Observation.mix([(1.0 - self.gp_share, point), (self.gp_share, gp)])

    def _map_of(self, row: np.ndarray) -> GPRadioMap:
        assert self.gp is not None
        maps = self.gp.maps
        if len(maps) == 1 or self.gp.places is None:
            return next(iter(maps.values()))
        floor, building = self.gp.places.predict_rssi(row)
        key = place_key(None if floor is None else floor[0], None if building is None else building[0])
        return maps.get(key, next(iter(maps.values())))

    def _step(self, radio: GPRadioMap) -> float:
        """The map's grid step (the spacing of its candidate positions)."""
        if id(radio) not in self._steps:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(radio.grid).query(radio.grid, k=2)
            self._steps[id(radio)] = float(max(np.median(d[:, 1]), 0.05))
        return self._steps[id(radio)]


def track_inputs(localizer: Localizer, bag_path: str | Path, count: int | None = None,
                 gp_share: float = GP_SHARE) -> TrackInput:
    """Everything a track of the bag's scans needs, read once (see the module doc)."""
    from pipeline.align import representative_times
    from pipeline.bagread import open_bag, read_ground_truth, read_trajectory, read_wifi

    with open_bag(bag_path) as bag:
        scans = read_wifi(bag)
        truth = read_ground_truth(bag)
        odom = None
        for source in ODOMETRY_SOURCES:
            try:
                odom = read_trajectory(bag, source)
                break
            except InputError:
                continue
        reference_name = "ground truth"
        if truth is None:
            try:
                truth = read_trajectory(bag, "auto")
                reference_name = f"the bag's poses ({truth.source})"
            except InputError:
                truth = None
    if len(scans) == 0:
        raise InputError(f"{bag_path}: no WiFi scans to track")
    t_ns = representative_times(scans)
    n = len(scans) if count is None else min(count, len(scans))
    t_ns = t_ns[:n]
    heard_per_scan = scans.observations()
    single = np.full((n, 2), np.nan)
    heard, known = np.zeros(n, np.int64), np.zeros(n, np.int64)
    observe = ScanObservations(localizer, observation_sigma(localizer), gp_share)
    observations: list[Observation | None] = [None] * n
    for i in range(n):
        obs = heard_per_scan[i]
        heard[i] = len(obs)
        row, known[i] = scan_row(localizer.spec, obs)
        if known[i]:
            single[i] = localizer.predict_full(row).xy[0]
            observations[i] = observe(row, single[i])
    return TrackInput((t_ns - t_ns[0]) / NS_PER_S, single, heard, known, _poses_at(odom, t_ns, yaw=True),
                      _poses_at(truth, t_ns, yaw=False), reference_name if truth is not None else "",
                      observations)


def _poses_at(traj: Any, t_ns: np.ndarray, *, yaw: bool) -> np.ndarray | None:
    if traj is None:
        return None
    p = traj.interpolate(t_ns)
    cols = [p.x, p.y, p.yaw] if yaw else [p.x, p.y]
    out = np.column_stack(cols).astype(float)
    out[~p.valid] = np.nan
    return out


def run_track(inputs: TrackInput, space: FreeSpace, config: TrackConfig, *, use_odometry: bool = True,
              smooth: bool = True) -> Track:
    """Filter the scans in time order (and smooth the whole track)."""
    tracker = ParticleTracker(space, config)
    odom = inputs.odom if use_odometry else None
    points = []
    for i in range(len(inputs.t_s)):
        pose = None
        if odom is not None and np.all(np.isfinite(odom[i])):
            pose = (float(odom[i, 0]), float(odom[i, 1]), float(odom[i, 2]))
        observation = None if inputs.observations is None else inputs.observations[i]
        points.append(tracker.step(float(inputs.t_s[i]), inputs.single[i], pose, observation))
    return Track(points, tracker.smoothed() if smooth else None, odom is not None)


def track_errors(inputs: TrackInput, track: Track) -> dict[str, Any]:
    """Mean/median/P95 error against the reference of the single-scan estimates, the filtered and
    the smoothed track (rows with a reference and a single-scan estimate only)."""
    if inputs.reference is None:
        return {}
    ok = np.all(np.isfinite(inputs.reference), axis=1) & np.all(np.isfinite(inputs.single), axis=1)
    out: dict[str, Any] = {"reference": inputs.reference_name, "scans": int(ok.sum())}
    series = {"single_scan": inputs.single, "tracked": track.filtered}
    if track.smoothed is not None:
        series["smoothed"] = track.smoothed
    for name, xy in series.items():
        e = np.hypot(*(xy[ok] - inputs.reference[ok]).T)
        out[name] = None if not len(e) else {
            "mean_m": _r(e.mean()), "median_m": _r(np.median(e)), "p95_m": _r(np.percentile(e, 95))}
    return out


def _r(v: float) -> float:
    return round(float(v), 4)
