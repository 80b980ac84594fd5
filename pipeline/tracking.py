"""Tracking: positions along a path from a sequence of WiFi scans (`locate --track`).

A particle filter (Monte Carlo localisation, Thrun, Burgard & Fox, *Probabilistic Robotics* ch. 8)
whose particles live on the free space of an occupancy map:

* **Motion.** With odometry (a robot's wheel odometry or any pose in its own frame), every particle
  carries a heading and applies the odometry increment expressed in the robot's frame, with noise
  growing with the distance travelled; the unknown rotation between the odometry's frame and the
  map is what the headings resolve. Without odometry, a constant-velocity model: every particle
  keeps most of its velocity from one scan to the next (a robot or a walker moves smoothly),
  perturbed, with a speed limit; `velocity_keep=0` makes it a plain random walk.
  A particle whose move crosses a wall, or ends outside the free space, is dropped.
* **Observation.** The trained model's single-scan estimate, as a Gaussian of the model's own
  held-out error around it, mixed with a small uniform term (a scan that is metres off cannot veto
  the right place). Any model works, including blends and per-floor ones.
* **Initialisation and recovery.** Particles start around the first estimate; when the
  observations' likelihood drops against its long-run average (augmented MCL, ibid. §8.3.5), a
  share of the particles is redrawn around the current estimate, so a kidnapped device is found
  again.
* **Smoothing** (offline): forward filtering, backward smoothing over a subsample of each step's
  particles (Doucet & Johansen's FFBSm), the estimates of a whole bag with the future's evidence.

Everything here is pure (numpy, a seeded generator): the same scans and seed give the same track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.grid import GridSpec
from pipeline.options import NO_MAP_RADIUS_M, TRACK_PARTICLES
from pipeline.slam.se2 import relative, wrap

NO_MAP_CELL_M = 0.1
SMOOTH_PARTICLES = 300  # particles per step kept for the backward pass


@dataclass(frozen=True)
class TrackConfig:
    """Filter settings (defaults measured in benchmarks/tracking_bench.py, docs/tracking.md)."""

    particles: int = TRACK_PARTICLES
    sigma_m: float = 1.5  # observation: std of the single-scan estimate's error (per axis)
    outlier: float = 0.1  # observation: weight of the uniform term
    walk_mps: float = 0.1  # no odometry: random-walk std per √s (on top of the velocity)
    max_speed_mps: float = 1.5  # no odometry: no faster than this between scans
    velocity_keep: float = 0.95  # no odometry: share of a particle's velocity kept per second (0: a walk)
    velocity_noise_mps: float = 0.1  # no odometry, velocity_keep > 0: velocity std added per √s
    odom_noise: float = 0.1  # odometry: std per metre travelled
    odom_noise_m: float = 0.02  # odometry: std per step
    turn_noise_rad: float = 0.03  # odometry: heading std per step
    turn_noise_per_rad: float = 0.1  # odometry: heading std per radian turned
    alpha_slow: float = 0.02  # augmented MCL: long-run likelihood average
    alpha_fast: float = 0.3  # augmented MCL: short-run likelihood average
    seed: int = 0

    def validate(self) -> None:
        if self.particles < 10:
            raise ValueError(f"particles must be >= 10, got {self.particles}")
        for name in ("sigma_m", "walk_mps", "max_speed_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")
        if not 0 <= self.outlier < 1:
            raise ValueError(f"outlier must be in [0, 1), got {self.outlier}")


@dataclass
class FreeSpace:
    """Where a device can be: the free cells of an occupancy grid (y-up rows)."""

    spec: GridSpec
    free: np.ndarray  # (ny, nx) bool
    occupied: np.ndarray  # (ny, nx) bool: walls (never an estimate)
    _cells: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._cells = np.flatnonzero(self.free.reshape(-1))
        if len(self._cells) == 0:
            raise ValueError("the map has no free cell")

    @classmethod
    def from_map(cls, spec: GridSpec, pixels: np.ndarray) -> FreeSpace:
        """From map_server pixels (`pipeline.slam.mapio.read_map`): occupancy (255 − p) / 255 at or
        above the occupied threshold is a wall, at or below the free threshold free, the unknown
        pixel (205, which that threshold would call free) neither — so a foreign map saved in
        scale mode works too."""
        from pipeline.slam.mapio import FREE_THRESH, OCCUPIED_THRESH, PIX_UNKNOWN

        pixels = np.asarray(pixels)
        occupancy = (255.0 - pixels.astype(float)) / 255.0
        return cls(spec, (occupancy <= FREE_THRESH) & (pixels != PIX_UNKNOWN), occupancy >= OCCUPIED_THRESH)

    @classmethod
    def around(cls, points: np.ndarray, radius_m: float = NO_MAP_RADIUS_M,
               cell: float = NO_MAP_CELL_M) -> FreeSpace:
        """No map: every cell within `radius_m` of a surveyed position (no walls known)."""
        from scipy.spatial import cKDTree

        points = np.asarray(points, float)
        spec = GridSpec.covering(points, cell, margin=radius_m + cell)
        xs, ys = spec.centres()
        centres = np.column_stack([np.tile(xs, spec.ny), np.repeat(ys, spec.nx)])
        d, _ = cKDTree(points).query(centres, distance_upper_bound=radius_m)
        free = np.isfinite(d).reshape(spec.ny, spec.nx)
        return cls(spec, free, np.zeros_like(free))

    def coarsened(self, cell: float) -> FreeSpace:
        """The same space on cells of about `cell` metres: a coarse cell is a wall if any of its
        cells is, free if any is free and none is a wall (walls thicken, never open)."""
        f = max(1, round(cell / self.spec.cell))
        if f == 1:
            return self
        ny, nx = -(-self.spec.ny // f), -(-self.spec.nx // f)

        def blocks(mask: np.ndarray) -> np.ndarray:
            padded = np.zeros((ny * f, nx * f), bool)
            padded[: mask.shape[0], : mask.shape[1]] = mask
            return padded.reshape(ny, f, nx, f).any(axis=(1, 3))

        occupied = blocks(self.occupied)
        spec = GridSpec(self.spec.x0, self.spec.y0, self.spec.cell * f, nx, ny)
        return FreeSpace(spec, blocks(self.free) & ~occupied, occupied)

    @property
    def area_m2(self) -> float:
        return float(len(self._cells)) * self.spec.cell**2

    def _index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ix, iy, inside = self.spec.index(xy[..., 0], xy[..., 1])
        return np.where(inside, ix, 0), np.where(inside, iy, 0), inside  # outside: any cell, masked

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(…,) bool: the positions lie in free cells."""
        ix, iy, inside = self._index(np.asarray(xy, float))
        return inside & self.free[iy, ix]

    def in_wall(self, xy: np.ndarray) -> np.ndarray:
        """(…,) bool: the positions lie in occupied cells."""
        ix, iy, inside = self._index(np.asarray(xy, float))
        return inside & self.occupied[iy, ix]

    def passable(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(n,) bool: the straight moves a → b stay in free cells (sampled every half cell)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        steps = int(np.ceil(np.max(np.hypot(*(b - a).T), initial=0.0) / (0.5 * self.spec.cell))) + 1
        ok = self.contains(b)
        for s in range(1, steps):
            ok &= self.contains(a + (b - a) * (s / steps))
        return ok

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) positions uniform over the free space."""
        cells = rng.choice(self._cells, n)
        iy, ix = np.divmod(cells, self.spec.nx)
        jitter = rng.random((n, 2))
        return np.column_stack([self.spec.x0 + (ix + jitter[:, 0]) * self.spec.cell,
                                self.spec.y0 + (iy + jitter[:, 1]) * self.spec.cell])


@dataclass(frozen=True)
class Observation:
    """What one scan says about the position: a mixture of isotropic Gaussians (centres, weights
    summing to 1, per-axis stds). The single-scan estimate alone is one component."""

    centres: np.ndarray  # (m, 2)
    weights: np.ndarray  # (m,)
    sigmas: np.ndarray  # (m,) metres

    @classmethod
    def point(cls, xy: np.ndarray, sigma_m: float) -> Observation:
        return cls(np.asarray(xy, float).reshape(1, 2), np.ones(1), np.full(1, float(sigma_m)))

    @classmethod
    def mix(cls, parts: list[tuple[float, Observation]]) -> Observation:
        """The parts' components in one mixture, each part's weights scaled by its share."""
        total = sum(w for w, _ in parts)
        return cls(np.vstack([o.centres for _, o in parts]),
                   np.concatenate([w / total * o.weights for w, o in parts]),
                   np.concatenate([o.sigmas for _, o in parts]))

    def density(self, xy: np.ndarray) -> np.ndarray:
        """(n,) mixture density at (n, 2) positions."""
        d2 = _squared_distances(xy, self.centres)
        var = self.sigmas**2
        return np.exp(-0.5 * d2 / var) @ (self.weights / (2 * math.pi * var))

    def sample(self, n: int, rng: np.random.Generator, widen: float = 1.0) -> np.ndarray:
        """(n, 2) positions drawn from the mixture (stds × widen)."""
        k = rng.choice(len(self.weights), n, p=self.weights)
        return self.centres[k] + rng.normal(0.0, 1.0, (n, 2)) * (self.sigmas[k] * widen)[:, None]


@dataclass(frozen=True)
class TrackPoint:
    """The filter's answer after one scan."""

    xy: np.ndarray  # (2,) filtered position (always in free space)
    cov: np.ndarray  # (2, 2) particle covariance
    single: np.ndarray | None  # (2,) the single-scan estimate it used (None: no estimate)
    effective: float  # effective sample size before resampling (of `particles`)
    redrawn: int  # particles redrawn around the estimate (recovery)

    @property
    def spread_m(self) -> float:
        """√(trace of the covariance): a one-number uncertainty."""
        return float(math.sqrt(max(float(np.trace(self.cov)), 0.0)))


@dataclass
class _Step:  # what the backward pass needs of a forward step
    particles: np.ndarray  # (m, 2)
    heading: np.ndarray | None  # (m,)
    velocity: np.ndarray | None  # (m, 2)
    move: tuple[float, float, float] | None  # odometry increment into this step (robot frame)
    dt: float


class ParticleTracker:
    """The filter. `step` once per scan, in time order; `smoothed` after the last one."""

    def __init__(self, space: FreeSpace, config: TrackConfig | None = None) -> None:
        self.config = config or TrackConfig()
        self.config.validate()
        self.space = space
        self.rng = np.random.default_rng(self.config.seed)
        self.xy: np.ndarray | None = None  # (n, 2)
        self.heading: np.ndarray | None = None  # (n,) map-frame heading (with odometry)
        self.velocity: np.ndarray | None = None  # (n, 2) (no odometry, velocity_keep > 0)
        self.weights = np.full(self.config.particles, 1.0 / self.config.particles)
        self._last_t: float | None = None
        self._last_odom: tuple[float, float, float] | None = None
        self._w_slow = self._w_fast = 0.0
        self.history: list[_Step] = []

    # -- the filter ------------------------------------------------------------------------
    def step(self, t_s: float, single: np.ndarray | None,
             odom: tuple[float, float, float] | None = None,
             observation: Observation | None = None) -> TrackPoint:
        """Advance to time `t_s` (seconds) with the scan's single-scan estimate (None when the scan
        gave none), the odometry pose (x, y, yaw in its own frame) at that time if any, and what
        the scan says about the position (default: a Gaussian of `sigma_m` around `single`)."""
        cfg, n = self.config, self.config.particles
        single = None if single is None or not np.all(np.isfinite(single)) else np.asarray(single, float)
        if observation is None and single is not None:
            observation = Observation.point(single, cfg.sigma_m)
        dt = 0.0 if self._last_t is None else max(float(t_s) - self._last_t, 0.0)
        move = None
        if odom is not None and self._last_odom is not None:  # (forward, left, turn) in the robot's frame
            fwd, left, turn = relative(np.asarray(self._last_odom), np.asarray(odom)).tolist()
            move = (fwd, left, turn)
        if self.xy is None:
            self._initialise(observation, with_heading=odom is not None)
        else:
            self._move(move, dt)
        self._last_t, self._last_odom = float(t_s), odom
        redrawn, effective = 0, float(n)
        if observation is not None:
            like = self._likelihood(observation)
            w = self.weights * like
            total = float(w.sum())
            mean_like = total  # the observation's likelihood under the prediction
            if self._w_slow == 0.0:
                self._w_slow = self._w_fast = mean_like
            self._w_slow += cfg.alpha_slow * (mean_like - self._w_slow)
            self._w_fast += cfg.alpha_fast * (mean_like - self._w_fast)
            if total <= 0 or not np.isfinite(total):
                self._initialise(observation, with_heading=self.heading is not None)
            else:
                self.weights = w / total
                effective = float(1.0 / np.sum(self.weights**2))
                share = max(0.0, 1.0 - self._w_fast / self._w_slow) if self._w_slow > 0 else 0.0
                redrawn = self._resample(observation, share)
        point = self._estimate(single, effective, redrawn)
        keep = self.rng.choice(n, min(SMOOTH_PARTICLES, n), p=self.weights)
        assert self.xy is not None
        self.history.append(_Step(self.xy[keep].copy(),
                                  None if self.heading is None else self.heading[keep].copy(),
                                  None if self.velocity is None else self.velocity[keep].copy(), move, dt))
        return point

    def _initialise(self, observation: Observation | None, with_heading: bool) -> None:
        n = self.config.particles
        if observation is not None:
            self.xy = self._around(observation, 2.0, n)
        else:
            self.xy = self.space.sample(n, self.rng)
        self.heading = self.rng.uniform(-math.pi, math.pi, n) if with_heading else None
        self.velocity = np.zeros((n, 2)) if not with_heading and self.config.velocity_keep > 0 else None
        self.weights = np.full(n, 1.0 / n)

    def _around(self, observation: Observation, widen: float, n: int) -> np.ndarray:
        """(n, 2) free positions drawn from the observation (uniform free space if it misses)."""
        out = np.empty((0, 2))
        for _ in range(20):
            draw = observation.sample(4 * n, self.rng, widen)
            out = np.vstack([out, draw[self.space.contains(draw)]])
            if len(out) >= n:
                return out[:n]
        return np.vstack([out, self.space.sample(n - len(out), self.rng)])

    def _move(self, move: tuple[float, float, float] | None, dt: float) -> None:
        cfg, n = self.config, self.config.particles
        assert self.xy is not None
        old = self.xy
        if move is not None and self.heading is not None:
            fwd, side, turn = move
            dist = math.hypot(fwd, side)
            s = cfg.odom_noise * dist + cfg.odom_noise_m
            f = fwd + self.rng.normal(0, s, n)
            sd = side + self.rng.normal(0, s, n)
            c, si = np.cos(self.heading), np.sin(self.heading)
            new = old + np.column_stack([c * f - si * sd, si * f + c * sd])
            turn_sd = cfg.turn_noise_rad + cfg.turn_noise_per_rad * abs(turn)
            self.heading = wrap(self.heading + turn + self.rng.normal(0, turn_sd, n))
        else:
            step = self.rng.normal(0.0, cfg.walk_mps * math.sqrt(max(dt, 1e-3)), (n, 2))
            length = np.hypot(step[:, 0], step[:, 1])
            limit = cfg.max_speed_mps * max(dt, 1e-3)
            step *= np.minimum(1.0, limit / np.maximum(length, 1e-12))[:, None]
            if self.velocity is not None:  # a smooth path: the velocity persists, perturbed
                keep = cfg.velocity_keep ** max(dt, 1e-3)
                kick = cfg.velocity_noise_mps * math.sqrt(max(dt, 1e-3))
                v = keep * self.velocity + self.rng.normal(0, kick, (n, 2))
                speed = np.hypot(v[:, 0], v[:, 1])
                self.velocity = v * np.minimum(1.0, cfg.max_speed_mps / np.maximum(speed, 1e-12))[:, None]
                step = step + self.velocity * dt
            new = old + step
        ok = self.space.passable(old, new)
        self.xy = np.where(ok[:, None], new, old)
        self.weights = np.where(ok, self.weights, 0.0)
        total = self.weights.sum()
        self.weights = self.weights / total if total > 0 else np.full(n, 1.0 / n)

    def _likelihood(self, observation: Observation) -> np.ndarray:
        assert self.xy is not None
        outlier = self.config.outlier
        return (1.0 - outlier) * observation.density(self.xy) + outlier / max(self.space.area_m2, 1e-6)

    def _resample(self, observation: Observation, redraw_share: float) -> int:
        """Systematic resampling; `redraw_share` of the particles redrawn around the estimate."""
        n = self.config.particles
        assert self.xy is not None
        positions = (self.rng.random() + np.arange(n)) / n
        idx = np.minimum(np.searchsorted(np.cumsum(self.weights), positions), n - 1)
        self.xy = self.xy[idx]
        if self.heading is not None:
            self.heading = self.heading[idx]
        if self.velocity is not None:
            self.velocity = self.velocity[idx]
        redrawn = round(min(redraw_share, 0.5) * n)
        if redrawn:
            slots = self.rng.choice(n, redrawn, replace=False)
            self.xy[slots] = self._around(observation, 1.0, redrawn)
            if self.heading is not None:
                self.heading[slots] = self.rng.uniform(-math.pi, math.pi, redrawn)
            if self.velocity is not None:
                self.velocity[slots] = 0.0
        self.weights = np.full(n, 1.0 / n)
        return redrawn

    def _estimate(self, single: np.ndarray | None, effective: float, redrawn: int) -> TrackPoint:
        assert self.xy is not None
        mean = self.weights @ self.xy
        d = self.xy - mean
        cov = (self.weights[:, None] * d).T @ d
        return TrackPoint(self._in_free_space(mean, self.xy), cov, single, effective, redrawn)

    def _in_free_space(self, point: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """`point` if it is free, else the nearest of `candidates` (free particles)."""
        if bool(self.space.contains(point)):
            return point
        return candidates[int(np.argmin(np.sum((candidates - point) ** 2, axis=1)))].copy()

    # -- the smoother ----------------------------------------------------------------------
    def smoothed(self) -> np.ndarray:
        """(steps, 2) positions given every scan (forward filtering, backward smoothing)."""
        steps = self.history
        if not steps:
            return np.zeros((0, 2))
        out = np.zeros((len(steps), 2))
        w_next = np.full(len(steps[-1].particles), 1.0 / len(steps[-1].particles))
        out[-1] = self._in_free_space(w_next @ steps[-1].particles, steps[-1].particles)
        for t in range(len(steps) - 2, -1, -1):
            cur, nxt = steps[t], steps[t + 1]
            trans = self._transition(cur, nxt)  # (m_t, m_t+1)
            w_cur = np.full(len(cur.particles), 1.0 / len(cur.particles))  # resampled: equal weights
            denom = w_cur @ trans
            ratio = np.divide(w_next, denom, out=np.zeros_like(w_next), where=denom > 1e-200)
            w = w_cur * (trans @ ratio)
            w = w / w.sum() if w.sum() > 0 else w_cur
            out[t] = self._in_free_space(w @ cur.particles, cur.particles)
            w_next = w
        return out

    def _transition(self, cur: _Step, nxt: _Step) -> np.ndarray:
        """(m_t, m_t+1) motion density of each next particle from each current one."""
        cfg = self.config
        if nxt.move is not None and cur.heading is not None:
            fwd, side, _ = nxt.move
            c, s = np.cos(cur.heading), np.sin(cur.heading)
            mean = cur.particles + np.column_stack([c * fwd - s * side, s * fwd + c * side])
            sigma = cfg.odom_noise * math.hypot(fwd, side) + cfg.odom_noise_m
        else:
            mean = cur.particles
            if cur.velocity is not None:
                mean = mean + self.config.velocity_keep ** max(nxt.dt, 1e-3) * cur.velocity * nxt.dt
            sigma = min(cfg.walk_mps * math.sqrt(max(nxt.dt, 1e-3)), cfg.max_speed_mps * max(nxt.dt, 1e-3))
        # a kernel no narrower than the particles' own spacing (Silverman's rule in 2-D: spread ×
        # m^(-1/6)), or a few hundred particles leave most successors with no likely predecessor
        spacing = float(np.sqrt(cur.particles.var(axis=0).mean())) * len(cur.particles) ** (-1 / 6)
        sigma = max(sigma, spacing, 0.5 * self.space.spec.cell)
        return np.exp(-0.5 * _squared_distances(mean, nxt.particles) / sigma**2)


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) squared distances between 2-D points (by the product, not (n, m, 2) arrays)."""
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T, 0.0)
