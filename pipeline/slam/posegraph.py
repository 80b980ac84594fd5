"""Loop closure and pose-graph optimisation over the front end's keyframes (offline).

Nodes are keyframes (all of them: the solve is sparse, there is no node cap); consecutive nodes
are tied by the relative pose the front end found; a loop closure ties a node to an earlier one it
revisits, found by matching its scan against a local submap of that earlier place, accepted only
with a high score and a well-posed landscape. Two searches: a narrow correlative one (±0.5 m,
±10°, the front end's matcher) when an earlier node is within 1.5 m of the estimate, and, when
that failed on score (not on a degenerate landscape) or had no candidate in reach, a wide one by
branch and bound (`pipeline.slam.global_match`: ±5 m, ±30°) against an earlier node within 5 m —
so a drift of metres still closes. A wide match is used only when it is unambiguous in its window
and a second wide match a few nodes later implies the same correction (two independent scans
agreeing); it then makes no edge itself: it corrects the estimate of the node and of all later
ones, and the narrow search, now within its window, makes the edges (wide matches were measured
less precise: corridor 1.74 → 1.96 cm ATE when they were edges). A third, the view search, ties a
place the robot only saw from afar (the far end of a corridor leg it never drove: no earlier node
within 1.5 m) to the submap of the nearest node ≥ 40 m of travel back within 11 m, scored on the
part of the scan that overlaps it (corridor benchmark 3.85 → 1.78 cm ATE). After the solve, loop edges that
the solution cannot satisfy (residual above 10 cm or 3°: a wrong match the rest of the graph
contradicts) are dropped and the graph solved again.

The graph is solved by Gauss-Newton on SE(2) (the g2o/Karto formulation, as slam_toolbox's Ceres
back end): every edge (i, j, z) has the error e = z⁻¹ ∘ (xᵢ⁻¹ ∘ xⱼ) weighted by its information;
node 0 is fixed; the normal equations are assembled sparse (scipy.sparse) and solved by sparse
LU. Information is fixed per edge kind (the match's own Gauss-Newton JᵀJ reads a wall's ragged
texture as a constraint, see docs/slam.md): sequential σ = 1 cm + 2 % of the step and 0.3° + 2 %,
loop σ = 2 cm and 0.5°. Then every scan's pose is moved with its keyframe and the map is rebuilt
at the new poses.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.slam.frontend import SlamParams
from pipeline.slam.global_match import GlobalMatcher, GlobalParams, ScanMap
from pipeline.slam.matcher import LikelihoodField, Match, correlative_search, refine
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.scan import subsample
from pipeline.slam.se2 import compose, relative, transform_points, wrap


@dataclass
class Node:
    """A keyframe: the scan's row in the trajectory, its pose, its map points (robot frame)."""

    index: int
    pose: np.ndarray
    points: np.ndarray
    origin: np.ndarray  # laser position in the robot frame (ray origin)


@dataclass(frozen=True)
class Edge:
    """Constraint xᵢ⁻¹ ∘ xⱼ ≈ z with information matrix `info` (3, 3)."""

    i: int
    j: int
    z: np.ndarray
    info: np.ndarray
    loop: bool = False


@dataclass(frozen=True)
class LoopParams:
    """Loop-closure search tuning."""

    max_distance: float = 1.5  # candidate: an earlier node this close (current estimate) ...
    min_travel: float = 6.0  # ... reached after at least this much travel since
    submap_nodes: int = 6  # earlier nodes on each side that form the submap
    linear_window: float = 0.5
    angular_window: float = math.radians(10.0)
    min_score: float = 0.55
    search_points: int = 400  # points of the narrow correlative search (evenly spread)
    skip: int = 5  # nodes skipped after an accepted closure
    # The wide search (branch and bound), when the narrow one finds nothing; 0 turns it off.
    wide_distance: float = 5.0  # an earlier node this close (estimate), searched ± this far
    wide_angular_window: float = math.radians(30.0)
    wide_min_score: float = 0.6
    wide_stride: int = 3  # at most one wide search per this many nodes (it costs ~0.1-0.5 s)
    wide_after: int = 20  # ... and only this many nodes after the last narrow closure (small drift then)
    confirm_nodes: int = 15  # a wide match needs a consistent second one within this many nodes
    confirm_distance: float = 0.1  # consistent: the two matches' relative pose within this (m) ...
    confirm_angle: float = math.radians(2.0)  # ... and this
    max_residual: float = 0.1  # after the solve, loop edges off by more than this (m) ...
    max_residual_angle: float = math.radians(3.0)  # ... or this are dropped
    # The view search: a place the robot sees but never drove back to (the far end of a corridor
    # leg it only looked down). When no earlier node is within max_distance, every view_stride-th
    # node is matched against the submap of the nearest node ≥ view_min_travel back along the path
    # and within view_distance; accepted when ≥ view_min_overlap of its points (and ≥ 100) land on
    # the submap's walls with a mean score there ≥ min_score and a well-posed landscape.
    view_distance: float = 11.0  # 0 turns it off
    view_min_travel: float = 40.0
    view_stride: int = 10
    view_min_overlap: float = 0.15


def edge_error(xi: np.ndarray, xj: np.ndarray, z: np.ndarray) -> np.ndarray:
    """e = z⁻¹ ∘ (xᵢ⁻¹ ∘ xⱼ), batched over rows."""
    return relative(z, relative(xi, xj))


def optimise(poses: np.ndarray, edges: list[Edge], iterations: int = 15, dense: bool = False) -> np.ndarray:
    """Gauss-Newton pose-graph solution (node 0 fixed); returns the new (n, 3) poses.

    The normal equations are sparse (a 3×3 block per node and per edge): assembled as a
    scipy.sparse matrix and solved by sparse LU, so every keyframe of a long survey is a node.
    `dense=True` solves the same equations with numpy (the reference the tests compare with).
    """
    x = np.asarray(poses, dtype=float).copy()
    n = len(x)
    if n < 2 or not edges:
        return x
    ei = np.array([e.i for e in edges])
    ej = np.array([e.j for e in edges])
    z = np.array([e.z for e in edges])
    info = np.array([e.info for e in edges])
    for _ in range(iterations):
        rows, cols, vals, g = _normal_equations(x, ei, ej, z, info)
        # Anchor node 0; the tiny diagonal keeps a node without edges solvable.
        anchor = np.concatenate([np.full(3, 1e9), np.zeros(3 * n - 3)]) + 1e-9
        diag = np.arange(3 * n)
        rows, cols = np.concatenate([rows, diag]), np.concatenate([cols, diag])
        vals = np.concatenate([vals, anchor])
        try:
            step = -_solve(rows, cols, vals, g, dense)
        except (np.linalg.LinAlgError, RuntimeError):
            break
        if not np.all(np.isfinite(step)):
            break
        x += step.reshape(n, 3)
        x[:, 2] = wrap(x[:, 2])
        if np.abs(step).max() < 1e-6:
            break
    return x


def _normal_equations(
    x: np.ndarray, ei: np.ndarray, ej: np.ndarray, z: np.ndarray, info: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linearised system H·δ = −g at x, H as coordinate triplets (rows, cols, values; duplicates
    add up) and g dense."""
    n = len(x)
    xi, xj = x[ei], x[ej]
    err = edge_error(xi, xj, z)
    ci, si = np.cos(xi[:, 2]), np.sin(xi[:, 2])
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    rz_t = np.stack([np.stack([cz, sz], -1), np.stack([-sz, cz], -1)], 1)  # R_zᵀ
    ri_t = np.stack([np.stack([ci, si], -1), np.stack([-si, ci], -1)], 1)  # R_iᵀ
    dri_t = np.stack([np.stack([-si, ci], -1), np.stack([-ci, -si], -1)], 1)  # d R_iᵀ / dθ
    dt = (xj[:, :2] - xi[:, :2])[:, :, None]
    m = len(ei)
    a = np.zeros((m, 3, 3))
    b = np.zeros((m, 3, 3))
    a[:, :2, :2] = -rz_t @ ri_t
    a[:, :2, 2] = (rz_t @ dri_t @ dt)[:, :, 0]
    a[:, 2, 2] = -1.0
    b[:, :2, :2] = rz_t @ ri_t
    b[:, 2, 2] = 1.0
    at_o = np.transpose(a, (0, 2, 1)) @ info
    bt_o = np.transpose(b, (0, 2, 1)) @ info
    idx = (ei, ej)
    r3 = np.arange(3)
    rows, cols, vals = [], [], []
    for (p, q), blk in {(0, 0): at_o @ a, (0, 1): at_o @ b, (1, 0): bt_o @ a, (1, 1): bt_o @ b}.items():
        r = (3 * idx[p])[:, None, None] + r3[None, :, None]
        c = (3 * idx[q])[:, None, None] + r3[None, None, :]
        rows.append(np.broadcast_to(r, blk.shape).ravel())
        cols.append(np.broadcast_to(c, blk.shape).ravel())
        vals.append(blk.ravel())
    g = np.zeros(3 * n)
    for p, mat in ((0, at_o), (1, bt_o)):
        np.add.at(g, (3 * idx[p])[:, None] + r3[None, :], (mat @ err[:, :, None])[:, :, 0])
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), g


def _solve(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, g: np.ndarray, dense: bool) -> np.ndarray:
    """Solve H·s = g for H given as coordinate triplets."""
    size = len(g)
    if dense:
        h = np.zeros((size, size))
        np.add.at(h, (rows, cols), vals)
        return np.linalg.solve(h, g)
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    h = coo_matrix((vals, (rows, cols)), shape=(size, size)).tocsc()  # sums the duplicates
    return np.asarray(spsolve(h, g, permc_spec="MMD_AT_PLUS_A"))


def sequential_edges(poses: np.ndarray) -> list[Edge]:
    """Edges between consecutive nodes from their estimated relative poses.

    The front end's scan-to-map drift is small per step: σ = 1 cm + 2 % of the step, 0.3° + 2 %.
    """
    out = []
    for k in range(len(poses) - 1):
        z = relative(poses[k], poses[k + 1])
        dist = float(np.hypot(z[0], z[1]))
        s_xy = 0.01 + 0.02 * dist
        s_th = math.radians(0.3) + 0.02 * abs(float(z[2]))
        out.append(Edge(k, k + 1, z, np.diag([1 / s_xy**2, 1 / s_xy**2, 1 / s_th**2])))
    return out


@dataclass(frozen=True)
class LoopStats:
    """What the loop search did: closures kept, and the wide search's part."""

    closures: int = 0
    wide: int = 0  # estimates corrected by a confirmed pair of wide matches
    wide_searches: int = 0
    unconfirmed: int = 0  # wide matches no second match agreed with
    rejected: int = 0  # loop edges dropped after the solve (inconsistent with the graph)
    view: int = 0  # loop edges found by the view search (places seen, not revisited)
    view_searches: int = 0


@dataclass
class _Pending:
    k: int
    pose: np.ndarray  # node k's wide-matched pose


_LOOP_INFO = np.diag([1 / 0.02**2, 1 / 0.02**2, 1 / math.radians(0.5) ** 2])


def find_loop_closures(
    nodes: list[Node], poses: np.ndarray, params: SlamParams, loop: LoopParams | None = None
) -> list[Edge]:
    """Loop-closure edges between graph nodes (indices into `nodes`), see the module docstring."""
    return search_loops(nodes, poses, params, loop)[0]


def search_loops(
    nodes: list[Node],
    poses: np.ndarray,
    params: SlamParams,
    loop: LoopParams | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> tuple[list[Edge], LoopStats]:
    """`find_loop_closures` and what the search did.

    A confirmed pair of wide matches makes no edge itself: it corrects the estimate of this node
    and of every later one (the drift the wide search found), and the narrow search, now within
    its window, makes the edge, as precise as any other narrow closure. `progress` is called
    with (nodes searched, nodes, closures so far).
    """
    lp = loop or LoopParams()
    est = np.asarray(poses, dtype=float).copy()  # the estimates, corrected by confirmed wide matches
    travel = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(est[:, :2], axis=0).T))])
    out: list[Edge] = []
    pending: list[_Pending] = []
    wide = searches = matches = views = view_searches = 0
    last_wide = -lp.wide_stride
    last_view = -lp.view_stride
    last_narrow = -lp.wide_after
    k = 0
    while k < len(nodes):
        if progress is not None:
            progress(k, len(nodes), len(out))
        reachable = np.flatnonzero(travel[k] - travel[: k + 1] >= lp.min_travel)
        if len(reachable) == 0:
            k += 1
            continue
        d = np.hypot(*(est[reachable, :2] - est[k, :2]).T)
        j = int(reachable[np.argmin(d)])
        narrow_failed_on_score = d.min() > lp.max_distance  # no candidate in reach counts as "try wide"
        if d.min() > lp.max_distance and lp.view_distance > 0 and k - last_view >= lp.view_stride:
            far = np.flatnonzero(travel[k] - travel[: k + 1] >= lp.view_min_travel)
            if len(far):
                df = np.hypot(*(est[far, :2] - est[k, :2]).T)
                if df.min() <= lp.view_distance:
                    last_view = k
                    view_searches += 1
                    edge = _view_match(nodes, est, k, int(far[np.argmin(df)]), params, lp)
                    if edge is not None:
                        out.append(edge)
                        views += 1
        if d.min() <= lp.max_distance:
            edge, why = _match_to_submap(nodes, est, k, j, params, lp)
            if edge is not None:
                out.append(edge)
                last_narrow = k
                k += lp.skip
                continue
            narrow_failed_on_score = why == "score"
        # Wide only where the narrow search saw a place it could not match (or none in reach): a
        # degenerate narrow landscape (a featureless corridor) is degenerate for the wide one too.
        if (narrow_failed_on_score and d.min() <= lp.wide_distance and k - last_wide >= lp.wide_stride
                and k - last_narrow >= lp.wide_after):
            last_wide = k
            searches += 1
            matched = _wide_match(nodes, est, k, j, params, lp)
            if matched is not None:
                matches += 1
                pending = [q for q in pending if k - q.k <= lp.confirm_nodes]
                if any(_consistent(q, k, matched, est, lp) for q in pending):
                    # Correct this node's estimate and all later ones, then retry k narrowly.
                    est[k:] = compose(matched[None, :], relative(est[k][None, :], est[k:]))
                    pending = []
                    wide += 1
                    last_narrow = k
                    continue
                pending.append(_Pending(k, matched))
        k += 1
    if progress is not None:
        progress(len(nodes), len(nodes), len(out))
    return out, LoopStats(len(out), wide, searches, matches - 2 * wide, 0, views, view_searches)


def _consistent(q: _Pending, k: int, matched: np.ndarray, poses: np.ndarray, lp: LoopParams) -> bool:
    """Two wide matches agree: the motion between the two matched poses is the motion the front end
    measured between the nodes (its drift over a few nodes is small; a false match's is not)."""
    d = relative(relative(q.pose, matched), relative(poses[q.k], poses[k]))
    return bool(math.hypot(d[0], d[1]) <= lp.confirm_distance and abs(float(d[2])) <= lp.confirm_angle)


def _submap(
    nodes: list[Node], poses: np.ndarray, j: int, params: SlamParams, lp: LoopParams, free_stride: int = 0
) -> tuple[OccupancyGrid, np.ndarray | None]:
    """The earlier place's local map: nodes j ± submap_nodes at their current estimates, hits only
    (rays clearing walls seen at a slant would move them), and with `free_stride` > 0 the cells
    the rays of every free_stride-th point cross (where the robot can have been), else None."""
    lo, hi = max(0, j - lp.submap_nodes), min(len(nodes), j + lp.submap_nodes + 1)
    grid = params.new_grid()
    rays = []
    for n in range(lo, hi):
        world = transform_points(poses[n], nodes[n].points.astype(float))
        origin = transform_points(poses[n], nodes[n].origin.reshape(1, 2))[0]
        grid.insert(origin, world, world[:0])
        rays.append((origin, world[::free_stride] if free_stride else world[:0]))
    if not free_stride:
        return grid, None
    cleared = copy.deepcopy(grid)  # same cells: every ray end lies inside the grid already
    for origin, ends in rays:
        cleared.insert(origin, ends, ends)
    return grid, cleared.log < grid.log


def _match_to_submap(
    nodes: list[Node], poses: np.ndarray, k: int, j: int, params: SlamParams, lp: LoopParams
) -> tuple[Edge | None, str]:
    """Narrow match of node k against node j's submap → (edge, "") or (None, why: "points", "score"
    or "degenerate")."""
    pts = nodes[k].points.astype(float)
    if len(pts) < params.min_points:
        return None, "points"
    _fld, match = _narrow_match(nodes, poses, k, j, params, lp)
    if match.score < lp.min_score:
        return None, "score"
    if match.degenerate_axis is not None:
        return None, "degenerate"
    return Edge(j, k, relative(poses[j], match.pose), _LOOP_INFO, loop=True), ""


def _narrow_match(
    nodes: list[Node], poses: np.ndarray, k: int, j: int, params: SlamParams, lp: LoopParams
) -> tuple[LikelihoodField, Match]:
    """Node k's scan matched within ±linear_window / ±angular_window of its estimate against node
    j's submap: the correlative search finds the basin on a sample of the points, the refinement
    uses them all."""
    pts = nodes[k].points.astype(float)
    grid, _ = _submap(nodes, poses, j, params, lp)
    fld = LikelihoodField(
        grid.occupied(0.6), grid.x0, grid.y0, grid.resolution, params.sigma, grid.hit_offsets()
    )
    step = max(params.resolution / 4.0, params.angular_step)
    start, _ = correlative_search(fld, subsample(pts, lp.search_points), poses[k],
                                  lp.linear_window, lp.angular_window, step, coarse=4)
    return fld, refine(fld, pts, start, params.iterations, params.degenerate_ratio)


VIEW_WALL = 0.05  # a point "on the submap's walls": field value above this (within ~2.5 σ of one)


def _view_match(
    nodes: list[Node], poses: np.ndarray, k: int, j: int, params: SlamParams, lp: LoopParams
) -> Edge | None:
    """The view search's edge (see `LoopParams`): node k against the submap of a place it sees from
    afar. Only part of the scan overlaps that submap, so the score is taken over that part."""
    pts = nodes[k].points.astype(float)
    if len(pts) < params.min_points:
        return None
    fld, match = _narrow_match(nodes, poses, k, j, params, lp)
    val = np.minimum(fld.interpolate_values(transform_points(match.pose, pts)), 1.0)
    on = val > VIEW_WALL
    if on.sum() < max(100, lp.view_min_overlap * len(pts)) or val[on].mean() < lp.min_score:
        return None
    if match.degenerate_axis is not None:  # a corridor seen end-on: the match slides along it
        return None
    return Edge(j, k, relative(poses[j], match.pose), _LOOP_INFO, loop=True)


def _wide_match(
    nodes: list[Node], poses: np.ndarray, k: int, j: int, params: SlamParams, lp: LoopParams
) -> np.ndarray | None:
    """Node k's pose by a branch-and-bound match within ±wide_distance / ±wide_angular_window of its
    estimate against node j's submap; None unless found, unambiguous in the window and well-posed."""
    pts = nodes[k].points.astype(float)
    if len(pts) < params.min_points:
        return None
    # Free: any cell a ray crossed (a submap's 13 scans clear the far cells only once or twice).
    grid, free = _submap(nodes, poses, j, params, lp, free_stride=8)
    assert free is not None
    scan_map = ScanMap(grid.occupied(0.6), free, grid.x0, grid.y0, grid.resolution, grid.hit_offsets())
    gp = GlobalParams(
        sigma=params.sigma,
        min_score=lp.wide_min_score,
        degenerate_ratio=params.degenerate_ratio,
        refine_points=len(pts),
        refine_voxel=params.resolution / 4.0,
    )
    res = GlobalMatcher(scan_map, gp).match(pts, poses[k], lp.wide_distance, lp.wide_angular_window)
    if not res.ok or res.degenerate:
        return None
    return res.pose


def optimise_with_loops(
    nodes: list[Node], scan_poses: np.ndarray, params: SlamParams, loop: LoopParams | None = None
) -> tuple[np.ndarray, int, OccupancyGrid]:
    """Close loops over the keyframes, optimise, carry every scan along, rebuild the map.

    Returns (new scan poses (n, 3), loop closures accepted, rebuilt grid).
    """
    new, stats, grid = optimise_with_loop_stats(nodes, scan_poses, params, loop)
    return new, stats.closures, grid


def optimise_with_loop_stats(
    nodes: list[Node],
    scan_poses: np.ndarray,
    params: SlamParams,
    loop: LoopParams | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> tuple[np.ndarray, LoopStats, OccupancyGrid]:
    """`optimise_with_loops` with the loop search's `LoopStats` in place of the closure count;
    `progress` as `search_loops`'s. Every keyframe is a graph node (the solve is sparse)."""
    lp = loop or LoopParams()
    before = np.array([scan_poses[nd.index] for nd in nodes])
    loops, stats = search_loops(nodes, before, params, lp, progress)
    after, kept = optimise_rejecting_outliers(before, sequential_edges(before), loops, lp)
    stats = dataclasses.replace(stats, closures=len(kept), rejected=len(loops) - len(kept))
    # Each scan moves rigidly with the last graph node at or before it.
    idx = np.array([nd.index for nd in nodes])
    owner = np.clip(np.searchsorted(idx, np.arange(len(scan_poses)), side="right") - 1, 0, len(idx) - 1)
    new = compose(after[owner], relative(before[owner], scan_poses))
    grid = params.new_grid()
    for nd in nodes:
        pose = new[nd.index]
        world = transform_points(pose, nd.points.astype(float))
        origin = transform_points(pose, nd.origin.reshape(1, 2))[0]
        params.insert_scan(grid, origin, world)
    return new, stats, grid


def optimise_rejecting_outliers(
    poses: np.ndarray, sequential: list[Edge], loops: list[Edge], loop: LoopParams | None = None,
    rounds: int = 5,
) -> tuple[np.ndarray, list[Edge]]:
    """Solve the graph; while loop edges disagree with the solution (residual above max_residual or
    max_residual_angle), drop the worst of them and solve again → (poses, loop edges kept).

    The worst, not every violating edge: one false closure bends the graph until its honest
    neighbours show residuals too; dropped together, the true loop would go with it. "Worst" is
    every violating edge within half of the largest normalised residual, so a handful of false
    matches need a handful of rounds, not one each.
    """
    lp = loop or LoopParams()
    after = optimise(poses, sequential + loops) if loops else poses
    for _ in range(rounds):
        if not loops:
            break
        excess = np.array([_excess(e, after, lp) for e in loops])
        if excess.max() <= 1.0:
            break
        keep = ~((excess > 1.0) & (excess >= 0.5 * excess.max()))
        loops = [e for e, k in zip(loops, keep, strict=True) if k]
        after = optimise(poses, sequential + loops) if loops else poses
    return after, loops


def _excess(edge: Edge, poses: np.ndarray, lp: LoopParams) -> float:
    """A loop edge's residual over its allowance (> 1: violated), the larger of position and angle.
"""
    e = edge_error(poses[edge.i], poses[edge.j], edge.z)
    return max(math.hypot(e[0], e[1]) / lp.max_residual, abs(float(e[2])) / lp.max_residual_angle)
