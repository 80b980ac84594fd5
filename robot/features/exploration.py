"""Exploration and coverage planning on an occupancy grid: pure functions, no simulator.

Everything here works on what the robot has sensed — an occupancy probability grid (0.5 =
unknown, as `pipeline.slam.occupancy` makes it) — and on the operator's bounds (a polygon in
`map`, or None for "everything reachable"):

* `plan_map` classifies the grid (free / occupied / unknown), treats everything outside the
  bounds as a wall, and inflates the walls by the clearance (robot radius + margin): the
  `PlanGrid` of cells the robot's centre may occupy;
* `frontier_mask` / `frontier_clusters`: known-free cells next to unknown cells inside the bounds;
  exploration drives to the nearest reachable one until none is left (the area is closed);
* `reachable_mask`, `astar`, `shortcut`: where the robot can get to, and how;
* `cell_targets` / `cover_route`: the coverage cells that still need scans, visited in a
  travelling-salesman order (nearest neighbour, then 2-opt) on the graph of the reachable
  coverage cells, so cells that have their scans are crossed only on the shortest way between
  two that do not; `sweep_route` (a greedy boustrophedon) is the offline benchmark's plan.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from pipeline.grid import GridSpec
from robot.core.aggregates import polygon_mask

Point = tuple[float, float]
Cell = tuple[int, int]  # (ix, iy)
UNKNOWN_BAND = 0.01  # |p − 0.5| below this: never observed (or exactly as often free as hit)
OCCUPIED_P = 0.8  # ≈ two hits net (log-odds 0.9 each)
# A diagonal step between coverage cells crosses two cells' corners for a few centimetres each (a
# scan or two lost to them): the cover route takes one only where the two straight steps round the
# corner are blocked.
DIAGONAL_PENALTY = 1.5
# 2-opt work bound (tour positions tried, each against all later ones): the office's 229 cells
# converge within it (≈ 50 ms of one core here); the hall's 771 stop at it (≈ 140 ms, a tour 1.3 %
# longer than converged). It replaced a 50 ms CPU budget, which made the route depend on the load.
COVER_ORDER_STEPS = 2000
DETOUR_CELLS = 3.0  # two neighbouring cells' points that do not see each other: joined by A* up to this
_CELL_STEPS = ((1, 0, 1.0), (0, 1, 1.0), (1, 1, DIAGONAL_PENALTY), (1, -1, DIAGONAL_PENALTY))
FRONTIER_MIN_CELLS = 7  # a frontier narrower than the robot (0.35 m on the 5 cm map) leads nowhere
_SQRT2 = math.sqrt(2.0)
_STEPS = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
          (1, 1, _SQRT2), (1, -1, _SQRT2), (-1, 1, _SQRT2), (-1, -1, _SQRT2))


@dataclass(frozen=True)
class PlanGrid:
    """Cells the robot's centre may occupy: cell (ix, iy) centre = (x0 + (ix+.5)·res, y0 + (iy+.5)·res)."""

    x0: float
    y0: float
    res: float
    free: np.ndarray  # (ny, nx) bool

    @property
    def spec(self) -> GridSpec:
        ny, nx = self.free.shape
        return GridSpec(self.x0, self.y0, self.res, nx, ny)

    def cell(self, x: float, y: float) -> Cell:
        return math.floor((x - self.x0) / self.res), math.floor((y - self.y0) / self.res)

    def centre(self, ix: int, iy: int) -> Point:
        return self.x0 + (ix + 0.5) * self.res, self.y0 + (iy + 0.5) * self.res

    def cell_free(self, c: Cell) -> bool:
        ny, nx = self.free.shape
        return 0 <= c[0] < nx and 0 <= c[1] < ny and bool(self.free[c[1], c[0]])

    def is_free(self, x: float, y: float) -> bool:
        return self.cell_free(self.cell(x, y))

    def line_free(self, a: Point, b: Point) -> bool:
        """Every point of segment a–b (sampled at half a cell) lies in a free cell."""
        n = max(1, int(math.hypot(b[0] - a[0], b[1] - a[1]) / (self.res * 0.5)))
        t = np.linspace(0.0, 1.0, n + 1)
        ix = np.floor((a[0] + (b[0] - a[0]) * t - self.x0) / self.res).astype(int)
        iy = np.floor((a[1] + (b[1] - a[1]) * t - self.y0) / self.res).astype(int)
        ny, nx = self.free.shape
        if ix.min() < 0 or iy.min() < 0 or ix.max() >= nx or iy.max() >= ny:
            return False
        return bool(self.free[iy, ix].all())

    def nearest_free(self, x: float, y: float, max_m: float = 1.0) -> Point | None:
        """(x, y) when free, else the centre of the nearest free cell within `max_m`, else None."""
        if self.is_free(x, y):
            return x, y
        ix, iy = self.cell(x, y)
        r = int(max_m / self.res)
        ny, nx = self.free.shape
        x0, x1, y0, y1 = max(0, ix - r), min(nx, ix + r + 1), max(0, iy - r), min(ny, iy + r + 1)
        if x0 >= x1 or y0 >= y1:
            return None
        fy, fx = np.nonzero(self.free[y0:y1, x0:x1])
        if len(fx) == 0:
            return None
        k = int(np.argmin((fx + x0 - ix) ** 2 + (fy + y0 - iy) ** 2))
        return self.centre(int(fx[k] + x0), int(fy[k] + y0))


@dataclass(frozen=True)
class MapView:
    """One classified occupancy map: what is free, occupied, unknown, and where the robot may go."""

    spec: GridSpec
    free: np.ndarray  # known free (not yet inflated)
    occupied: np.ndarray
    unknown: np.ndarray
    inside: np.ndarray  # within the operator's bounds (all True without bounds)
    grid: PlanGrid  # free, inside, and `clearance` from anything occupied or outside the bounds
    clearance: float  # metres
    touching: np.ndarray  # where the robot's body (radius `body`) would touch an occupied cell


def disk_offsets(radius_cells: float) -> list[Cell]:
    """(dx, dy) offsets of the cells whose centre lies within `radius_cells` of the origin cell's."""
    r = math.floor(radius_cells)
    return [(dx, dy) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
            if math.hypot(dx, dy) <= radius_cells]


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre) of a True cell (a disc structuring element)."""
    out = mask.copy()
    ny, nx = mask.shape
    for dx, dy in disk_offsets(radius_cells):
        if dx == 0 and dy == 0:
            continue
        dst = out[max(0, dy):ny + min(0, dy), max(0, dx):nx + min(0, dx)]
        dst |= mask[max(0, -dy):ny + min(0, -dy), max(0, -dx):nx + min(0, -dx)]
    return out


def plan_map(spec: GridSpec, prob: np.ndarray, clearance: float,
             bounds: Sequence[Point] | np.ndarray | None = None, body: float | None = None) -> MapView:
    """Classify `prob` (occupancy probability, 0.5 = unknown) and inflate it by `clearance` (m).

    A cell is traversable when it is known free, inside the bounds, and no occupied cell and no
    cell outside the bounds has its centre within `clearance` + half a cell of its centre (the
    extra half cell: a point anywhere in the cell keeps at least ≈ `clearance` − ½ cell from the
    obstacle cell's centre). Unknown cells are not traversable but are not inflated either, so the
    robot may drive up to a frontier. `touching` marks the cells within `body` (default: half the
    clearance) of an obstacle: a route through one is blocked, not merely tight.
    """
    prob = np.asarray(prob, dtype=float)
    # A cell a ray crossed more often than it was hit is free (the map's own 0.196 threshold needs
    # 4 crossings: far cells between diverging rays would stay unknown, frontiers everywhere); an
    # obstacle needs about two hits more than crossings (one stray return in front of a wall, in
    # the band the rays never clear, must not push the wall into the room).
    free = prob < 0.5 - UNKNOWN_BAND
    occupied = prob > OCCUPIED_P
    unknown = ~(free | occupied)
    inside = polygon_mask(spec, bounds) if bounds is not None else np.ones(spec.shape, dtype=bool)
    blocked = dilate(occupied | ~inside, clearance / spec.cell + 0.5)
    grid = PlanGrid(spec.x0, spec.y0, spec.cell, free & inside & ~blocked)
    touching = dilate(occupied, (clearance / 2 if body is None else body) / spec.cell)
    return MapView(spec, free, occupied, unknown, inside, grid, float(clearance), touching)


def open_mask(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Morphological opening with a disc: the True cells a disc of `radius_cells` fits over
    (True regions narrower than the disc — slivers between lidar rays, the shadow between a
    desk and the wall — are dropped, the rest keeps its exact shape)."""
    eroded = ~dilate(~mask, radius_cells)
    return dilate(eroded, radius_cells) & mask


def frontier_mask(free: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """Known-free cells with at least one unknown 4-neighbour (cells off the grid are not unknown)."""
    near = np.zeros_like(unknown, dtype=bool)
    near[1:, :] |= unknown[:-1, :]
    near[:-1, :] |= unknown[1:, :]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return free & near


def frontier_clusters(frontier: np.ndarray, min_cells: int = 1) -> list[list[Cell]]:
    """8-connected groups of frontier cells (each a list of (ix, iy)), largest first."""
    todo = {(int(x), int(y)) for y, x in zip(*np.nonzero(frontier), strict=True)}
    out: list[list[Cell]] = []
    while todo:
        seed = todo.pop()
        group, stack = [seed], [seed]
        while stack:
            cx, cy = stack.pop()
            for dx, dy, _w in _STEPS:
                n = (cx + dx, cy + dy)
                if n in todo:
                    todo.remove(n)
                    group.append(n)
                    stack.append(n)
        if len(group) >= min_cells:
            out.append(sorted(group))
    return sorted(out, key=lambda g: (-len(g), g[0]))


def reachable_mask(grid: PlanGrid, start: Point, previous: np.ndarray | None = None) -> np.ndarray:
    """Free cells 8-connected to the cell of `start` (nothing when that cell is not free).

    `previous`: the answer of an earlier call on a grid of the same shape. When every cell of it
    is still free (the map only grew) it is still reachable, and the flood starts from it
    (a few rings instead of the whole floor); otherwise the flood starts afresh.
    """
    free = grid.free
    seen = np.zeros_like(free, dtype=bool)
    c = grid.cell(*start)
    if not grid.cell_free(c):
        return seen
    seen[c[1], c[0]] = True
    if previous is not None and previous.shape == free.shape and previous[c[1], c[0]] \
            and not (previous & ~free).any():
        seen |= previous
    # Flood by whole runs: fill every row run of free cells that holds a reached cell, then every
    # column run, then one 8-neighbour ring (diagonal steps); a few passes reach a whole floor.
    rows, cols = _run_ids(free), _run_ids(free.T).T
    count = int(seen.sum())
    while True:
        for ids in (rows, cols):
            hit = np.zeros(int(ids.max()) + 2, dtype=bool)
            hit[ids[seen]] = True
            seen = free & hit[ids]
        ring = seen.copy()
        ring[1:, :] |= seen[:-1, :]
        ring[:-1, :] |= seen[1:, :]
        ring[:, 1:] |= ring[:, :-1].copy()
        ring[:, :-1] |= ring[:, 1:].copy()
        seen = ring & free
        new = int(seen.sum())
        if new == count:
            return seen
        count = new


def _run_ids(free: np.ndarray) -> np.ndarray:
    """(ny, nx) int: the index of the row run of True cells each cell belongs to (−1 elsewhere)."""
    start = free.copy()
    start[:, 1:] &= ~free[:, :-1]
    ids = np.cumsum(start.ravel()).reshape(free.shape) - 1
    return np.where(free, ids, -1)


def astar(grid: PlanGrid, a: Point, b: Point) -> list[Point] | None:
    """8-connected A* between two free points (no corner cutting); world waypoints a … b, or None."""
    start, goal = grid.cell(*a), grid.cell(*b)
    if not (grid.cell_free(start) and grid.cell_free(goal)):
        return None
    free = grid.free
    ny, nx = free.shape

    def h(c: Cell) -> float:
        return math.hypot(c[0] - goal[0], c[1] - goal[1])

    came: dict[Cell, Cell] = {}
    cost = {start: 0.0}
    heap = [(h(start), 0.0, start)]
    while heap:
        _f, g, cur = heapq.heappop(heap)
        if cur == goal:
            cells = [cur]
            while cur in came:
                cur = came[cur]
                cells.append(cur)
            cells.reverse()
            pts = [grid.centre(*c) for c in cells]
            pts[0], pts[-1] = a, b
            return shortcut(grid, pts)
        if g > cost.get(cur, math.inf):
            continue
        for dx, dy, w in _STEPS:
            nxt = (cur[0] + dx, cur[1] + dy)
            if not (0 <= nxt[0] < nx and 0 <= nxt[1] < ny) or not free[nxt[1], nxt[0]]:
                continue
            if dx and dy and not (free[cur[1], nxt[0]] and free[nxt[1], cur[0]]):
                continue
            ng = g + w
            if ng < cost.get(nxt, math.inf):
                cost[nxt] = ng
                came[nxt] = cur
                heapq.heappush(heap, (ng + h(nxt), ng, nxt))
    return None


def shortcut(grid: PlanGrid, pts: list[Point]) -> list[Point]:
    """Greedy line-of-sight simplification of a grid path."""
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not grid.line_free(pts[i], pts[j]):
            j -= 1
        out.append(pts[j])
        i = j
    return out


def path_length(path: Sequence[Point]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(path))


def frontier_goal(view: MapView, start: Point, reach: np.ndarray, dropped: set[Cell], body_m: float,
                  min_cells: int = FRONTIER_MIN_CELLS) -> Point | None:
    """The reachable standpoint nearest `start` from which a frontier inside the bounds is seen.

    Only unknown space the robot's body (radius `body_m`) would fit in counts: what hides behind
    a gap narrower than the robot cannot be driven, so it need not be explored.

    Standpoints are traversable, reachable cells within the inflation radius + 2 cells of a
    frontier cell (the frontier itself lies where the clearance forbids the robot). `dropped` holds
    plan cells given up before (unreachable or explored without result).
    """
    body_cells = body_m / view.spec.cell
    frontier = frontier_mask(view.free & view.inside, open_mask(view.unknown & view.inside, body_cells))
    if not frontier.any():
        return None
    keep = np.zeros_like(frontier)
    for group in frontier_clusters(frontier, min_cells):
        for ix, iy in group:
            keep[iy, ix] = True
    if not keep.any():
        return None
    # standpoints: a disc around the frontier cells (exact radius: the inflation + 2 cells)
    grid = view.grid
    radius = view.clearance / grid.res + 2.5
    stand = dilate(keep, radius) & reach
    for ix, iy in dropped:
        if 0 <= iy < stand.shape[0] and 0 <= ix < stand.shape[1]:
            stand[iy, ix] = False
    fy, fx = np.nonzero(stand)
    if len(fx) == 0:
        return None
    sx, sy = grid.cell(*start)
    k = int(np.argmin((fx - sx) ** 2 + (fy - sy) ** 2))
    return grid.centre(int(fx[k]), int(fy[k]))


def cell_targets(grid: PlanGrid, spec: GridSpec, wanted: np.ndarray) -> dict[Cell, Point]:
    """Coverage cell (ix, iy) of `wanted` (spec-shaped bool) → a reachable point in it: its centre
    when free, else the free plan point nearest the centre; cells with no free point are left out."""
    fy, fx = np.nonzero(grid.free)
    px = grid.x0 + (fx + 0.5) * grid.res
    py = grid.y0 + (fy + 0.5) * grid.res
    cx = np.floor((px - spec.x0) / spec.cell).astype(int)
    cy = np.floor((py - spec.y0) / spec.cell).astype(int)
    ok = (cx >= 0) & (cx < spec.nx) & (cy >= 0) & (cy < spec.ny)
    px, py, cx, cy = px[ok], py[ok], cx[ok], cy[ok]
    ok = wanted[cy, cx]
    px, py, cx, cy = px[ok], py[ok], cx[ok], cy[ok]
    d = (px - (spec.x0 + (cx + 0.5) * spec.cell)) ** 2 + (py - (spec.y0 + (cy + 0.5) * spec.cell)) ** 2
    order = np.lexsort((d, cy * spec.nx + cx))  # per cell, nearest first
    out: dict[Cell, Point] = {}
    for k in order:
        key = (int(cx[k]), int(cy[k]))
        if key not in out:
            out[key] = (float(px[k]), float(py[k]))
    return out


def coverage_cells(grid: PlanGrid, spec: GridSpec, reach: np.ndarray) -> np.ndarray:
    """(ny, nx) of `spec`: coverage cells holding at least one reachable plan cell."""
    fy, fx = np.nonzero(reach)
    out = np.zeros(spec.shape, dtype=bool)
    ix, iy, inside = spec.index(grid.x0 + (fx + 0.5) * grid.res, grid.y0 + (fy + 0.5) * grid.res)
    out[iy[inside], ix[inside]] = True
    return out


def _along(cell: Cell, d: int, along_x: bool) -> Cell:
    return (cell[0] + d, cell[1]) if along_x else (cell[0], cell[1] + d)


def sweep_route(grid: PlanGrid, spec: GridSpec, targets: dict[Cell, Point], start: Point,
                max_jumps: int = 400) -> list[Point]:
    """A greedy boustrophedon over `targets`: continue along the row (the grid's long axis) while
    the next cell is a target in line of sight, else step to the next row and reverse, else go
    (A*) to the nearest target by path. Every target the path crosses counts as visited; targets
    with no path are left out."""
    if not targets:
        return [start]
    along_x = spec.nx >= spec.ny
    unvisited = set(targets)

    def cell_of(p: Point) -> Cell:
        return math.floor((p[0] - spec.x0) / spec.cell), math.floor((p[1] - spec.y0) / spec.cell)

    def mark(a: Point, b: Point) -> None:
        n = max(1, int(math.dist(a, b) / (spec.cell * 0.25)))
        for t in np.linspace(0.0, 1.0, n + 1):
            unvisited.discard(cell_of((a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)))

    route = [start]
    pos = start
    mark(pos, pos)
    direction, side = 1, 1
    jumps = 0
    while unvisited and jumps < max_jumps:
        here = cell_of(pos)
        nxt: list[Point] | None = None
        for cand, new_dir, new_side in ((_along(here, direction, along_x), direction, side),
                                        (_along(here, side, not along_x), -direction, side),
                                        (_along(here, -side, not along_x), -direction, -side),
                                        (_along(here, -direction, along_x), -direction, side)):
            if cand in unvisited and grid.line_free(pos, targets[cand]):
                nxt, direction, side = [targets[cand]], new_dir, new_side
                break
        if nxt is None:
            jumps += 1
            cands = sorted(unvisited, key=lambda c: math.dist(pos, targets[c]))[:6]
            best: tuple[float, list[Point]] | None = None
            for c in cands:
                if best is not None and math.dist(pos, targets[c]) >= best[0]:
                    break
                path = [pos, targets[c]] if grid.line_free(pos, targets[c]) else astar(grid, pos, targets[c])
                if path is None:
                    unvisited.discard(c)
                    continue
                length = path_length(path)
                if best is None or length < best[0]:
                    best = (length, path)
            if best is None:
                continue
            nxt = best[1][1:]
        for p in nxt:
            mark(pos, p)
            route.append(p)
            pos = p
    return dedupe(route)


def cover_order(dist: np.ndarray, max_steps: int = COVER_ORDER_STEPS) -> list[int]:
    """An open travelling-salesman order over the nodes of `dist` ((n, n) path lengths, finite),
    starting at node 0 and ending anywhere: nearest neighbour, then 2-opt moves (reverse a stretch
    of the tour when that shortens it) until none helps or `max_steps` tour positions were tried
    (each against every later one, vectorised). A bound in work, not in CPU time, so the order —
    and a seeded simulation — is the same on every machine and under any load."""
    n = len(dist)
    if n <= 2:
        return list(range(n))
    seen = np.zeros(n, dtype=bool)
    tour = [0]
    seen[0] = True
    for _ in range(n - 1):
        row = np.where(seen, np.inf, dist[tour[-1]])
        nxt = int(np.argmin(row))
        tour.append(nxt)
        seen[nxt] = True
    t = np.array(tour)
    steps = 0
    improved = True
    while improved and steps < max_steps:
        improved = False
        for i in range(1, n - 1):
            if steps >= max_steps:
                break
            steps += 1
            # reverse t[i..j]: edges (t[i-1], t[i]) and (t[j], t[j+1]) become (t[i-1], t[j]), (t[i], t[j+1])
            a, b = t[i - 1], t[i]
            js = np.arange(i + 1, n)
            after = np.append(t[i + 2:], -1)  # t[j+1]; -1: j is the open end (no edge after it)
            has_next = after >= 0
            nxt = np.where(has_next, after, 0)
            old = dist[a, b] + np.where(has_next, dist[t[js], nxt], 0.0)
            new = dist[a, t[js]] + np.where(has_next, dist[b, nxt], 0.0)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-9:
                j = int(js[k])
                t[i:j + 1] = t[i:j + 1][::-1].copy()
                improved = True
    return [int(v) for v in t]


def cover_route(grid: PlanGrid, spec: GridSpec, reach: np.ndarray, wanted: np.ndarray, start: Point,
                max_steps: int = COVER_ORDER_STEPS) -> tuple[list[Point], set[Cell]]:
    """A route from `start` through one reachable point of every `wanted` coverage cell (spec-shaped
    bool), in a short order, and the cells it is planned to visit.

    The graph: one node per coverage cell holding reachable plan cells (`reach`), placed at the
    reachable point nearest the cell's centre (near a wall: in the reachable strip, not at the
    centre); edges between 4-neighbouring cells whose points see each other on the plan grid (and
    diagonal ones at `DIAGONAL_PENALTY` × their length: a lane crosses each cell edge to edge). The
    order over the wanted cells is `cover_order` on their graph distances; between two of them the
    route follows the graph's shortest path (through cells that have their scans, at speed).
    Wanted cells the graph does not connect to the robot are left for a later plan.
    """
    nodes = cell_targets(PlanGrid(grid.x0, grid.y0, grid.res, reach), spec, coverage_cells(grid, spec, reach))
    if not nodes:
        return [start], set()
    keys = list(nodes)
    index = {c: i for i, c in enumerate(keys)}
    pts = [nodes[c] for c in keys]
    here = math.floor((start[0] - spec.x0) / spec.cell), math.floor((start[1] - spec.y0) / spec.cell)
    # node n = the robot's position, joined to its own cell's point and the neighbours it sees
    n = len(keys)
    rows: list[int] = []
    cols: list[int] = []
    weights: list[float] = []
    detours: dict[tuple[int, int], list[Point]] = {}  # (i, j) → the A* waypoints between them
    rgrid = PlanGrid(grid.x0, grid.y0, grid.res, reach)
    for c, i in index.items():
        for dx, dy, penalty in _CELL_STEPS:
            j = index.get((c[0] + dx, c[1] + dy))
            if j is None:
                continue
            if grid.line_free(pts[i], pts[j]):
                length = math.dist(pts[i], pts[j])
            elif penalty == 1.0:  # neighbours round a corner of furniture: a short detour will do
                path = astar(rgrid, pts[i], pts[j])
                if path is None or path_length(path) > DETOUR_CELLS * spec.cell:
                    continue
                length = path_length(path)
                detours[(i, j)] = path[1:-1]
                detours[(j, i)] = path[-2:0:-1]
            else:
                continue
            rows.append(i)
            cols.append(j)
            weights.append(max(1e-6, penalty * length))
    for dx, dy in itertools.product((-1, 0, 1), repeat=2):
        j = index.get((here[0] + dx, here[1] + dy))
        if j is not None and grid.line_free(start, pts[j]):
            rows.append(n)
            cols.append(j)
            weights.append(max(1e-6, math.dist(start, pts[j])))
    graph = coo_matrix((weights, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    goals = [index[c] for c in keys if wanted[c[1], c[0]]]
    if not goals:
        return [start], set()
    sources = [n, *goals]
    dist, pred = dijkstra(graph, directed=False, indices=sources, return_predecessors=True)
    sub = dist[:, sources]
    ok = np.isfinite(sub[0])
    ok[0] = True
    keep = np.flatnonzero(ok)
    if len(keep) <= 1:
        return [start], set()
    order = cover_order(sub[np.ix_(keep, keep)], max_steps)
    seq = [int(keep[k]) for k in order]  # indices into `sources`
    def point(v: int) -> Point:
        return pts[v] if v < n else start

    route = [start]
    for a, b in itertools.pairwise(seq):
        hops = [sources[b]]
        while hops[-1] != sources[a] and hops[-1] >= 0:
            hops.append(int(pred[a, hops[-1]]))
        hops.reverse()
        leg = [point(hops[0])]
        for u, v in itertools.pairwise(hops):
            leg.extend(detours.get((u, v), ()))
            leg.append(point(v))
        route.extend(shortcut(grid, leg)[1:])  # the transit between two wanted cells: straightened
    visited = {keys[sources[k]] for k in seq[1:]}
    return dedupe(route), visited


def dedupe(pts: Sequence[Point]) -> list[Point]:
    """Drop repeated points and merge collinear runs (a lane becomes one segment)."""
    out: list[Point] = []
    for p in pts:
        if out and math.dist(out[-1], p) <= 1e-6:
            continue
        if len(out) >= 2:
            (ax, ay), (bx, by) = out[-2], out[-1]
            cross = (bx - ax) * (p[1] - by) - (by - ay) * (p[0] - bx)
            dot = (bx - ax) * (p[0] - bx) + (by - ay) * (p[1] - by)
            if abs(cross) < 1e-9 and dot > 0:
                out[-1] = p
                continue
        out.append(p)
    return out


__all__ = [
    "MapView", "PlanGrid", "astar", "cell_targets", "cover_order", "cover_route", "coverage_cells",
    "dedupe", "dilate", "disk_offsets", "frontier_clusters", "frontier_goal", "frontier_mask", "open_mask",
    "path_length",
    "plan_map", "reachable_mask", "shortcut", "sweep_route",
]
