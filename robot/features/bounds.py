"""The autopilot's area: the operator's bounds as a polygon in `map`, and the check that it is one.

Pure functions, shared by `--bounds`, `[survey] autopilot_bounds`, the TUI's bounds editor and the
autopilot itself, so every way of setting the bounds refuses the same polygons.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Point = tuple[float, float]


def _orient(a: Point, b: Point, c: Point) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a: Point, b: Point, p: Point) -> bool:
    """p (collinear with a-b) lies within the segment's box."""
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def segments_touch(a: Point, b: Point, c: Point, d: Point) -> bool:
    """The closed segments a-b and c-d share at least one point (crossing, touching or overlapping)."""
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if ((o1 > 0 > o2) or (o1 < 0 < o2)) and ((o3 > 0 > o4) or (o3 < 0 < o4)):
        return True
    return ((o1 == 0 and _on_segment(a, b, c)) or (o2 == 0 and _on_segment(a, b, d))
            or (o3 == 0 and _on_segment(c, d, a)) or (o4 == 0 and _on_segment(c, d, b)))


def polygon_problem(points: Sequence[Point]) -> str | None:
    """Why `points` (a closed polygon: the last vertex joins the first) cannot be the autopilot's
    bounds, as one line; None when it can: ≥ 3 vertices, no two edges meeting but neighbours at
    their shared vertex, none folding back onto its neighbour (a simple polygon, so it has an area)."""
    n = len(points)
    if n < 3:
        return f"bounds need at least 3 vertices (have {n})"
    edges = [(points[i], points[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            a, b = edges[i]
            c, d = edges[j]
            if j == i + 1 or (i == 0 and j == n - 1):  # neighbours share a vertex: only folding back counts
                shared, p, q = (b, a, d) if j == i + 1 else (a, b, c)
                u, v = (p[0] - shared[0], p[1] - shared[1]), (q[0] - shared[0], q[1] - shared[1])
                if u[0] * v[1] - u[1] * v[0] == 0 and u[0] * v[0] + u[1] * v[1] > 0:
                    return f"the bounds fold back on themselves at vertex {points.index(shared) + 1}"
                continue
            if segments_touch(a, b, c, d):
                return f"the bounds cross themselves: edge {i + 1} meets edge {j + 1}"
    return None


def bounds_polygon(points: Sequence[Sequence[float]] | None) -> tuple[Point, ...] | None:
    """The operator's bounds as a polygon: two corners → their rectangle, ≥ 3 → that polygon.

    Raises:
        ValueError: not [x, y] pairs, a rectangle of no area, a polygon of fewer than 3 corners,
            or one that is not simple (`polygon_problem`).
    """
    if points is None:
        return None
    if any(len(p) != 2 for p in points):
        raise ValueError("bounds: give [x, y] pairs in metres")
    pts = [(float(p[0]), float(p[1])) for p in points]
    if not all(math.isfinite(v) for p in pts for v in p):
        raise ValueError("bounds: give finite [x, y] pairs in metres")
    if len(pts) == 2:
        (x0, y0), (x1, y1) = pts
        if x0 == x1 or y0 == y1:
            raise ValueError("bounds: the rectangle's two corners must differ in x and in y")
        xa, xb, ya, yb = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
        return ((xa, ya), (xb, ya), (xb, yb), (xa, yb))
    if len(pts) < 3:
        raise ValueError("bounds: two corners of a rectangle, or at least three of a polygon")
    problem = polygon_problem(pts)
    if problem is not None:
        raise ValueError(problem)
    return tuple(pts)


__all__ = ["Point", "bounds_polygon", "polygon_problem", "segments_touch"]
