"""Pure rendering of the survey map and heatmaps into rich `Text` (no Textual, no session).

The map is drawn one terminal character per map "pixel". Terminal cells are about twice as tall as
they are wide, so a row covers twice the metres of a column and the map keeps its proportions.
Layers share one cell grid with the PNG export (`pipeline.grid`): coverage (samples per cell),
the selected AP's per-cell mean RSSI (viridis, blank where unsampled) and sample dots. Walls and
furniture come from an occupancy grid (the simulator's plan or a lidar map), the robot is an
arrow showing its heading, its trail a dotted line.

Colour depth: truecolor draws viridis exactly; 256-colour terminals get the nearest xterm colour
of each level; 16-colour terminals get a hand-made ramp of the standard colours, which stays
readable where the nearest-colour downgrade of viridis would collapse into two or three shades.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from rich.color import Color, ColorSystem
from rich.style import Style
from rich.text import Text

from pipeline.grid import GridSpec

ColorDepth = Literal["truecolor", "256", "16"]
Layer = Literal["coverage", "heatmap", "samples"]
LAYERS: tuple[Layer, ...] = ("coverage", "heatmap", "samples")

# matplotlib's viridis at 17 evenly spaced points (read from matplotlib.colormaps["viridis"]).
_VIRIDIS_ANCHORS = np.array(
    [
        (68, 1, 84), (72, 24, 106), (71, 45, 123), (66, 64, 134), (59, 82, 139), (51, 99, 141),
        (44, 114, 142), (38, 130, 142), (33, 145, 140), (31, 160, 136), (40, 174, 128),
        (63, 188, 115), (94, 201, 98), (132, 212, 75), (173, 220, 48), (216, 226, 25),
        (253, 231, 37),
    ],
    dtype=float,
)
# 16-colour stand-in for viridis: dark purple-blue → teal → green → yellow.
_RAMP_16 = ("magenta", "blue", "bright_blue", "cyan", "bright_cyan", "green", "bright_green", "yellow",
            "bright_yellow")
HEAT_LEVELS = 32  # colour levels of the heatmap (truecolor/256)

_DIGITS = np.array(list("0123456789"), dtype="<U1")

# Robot heading glyphs, counter-clockwise from +x (east) in 45° steps.
_ARROWS = "→↗↑↖←↙↓↘"


def depth_from_color_system(color_system: str | None) -> ColorDepth:
    """Map rich's `Console.color_system` ("truecolor", "256", "standard", "windows", None)."""
    if color_system == "truecolor":
        return "truecolor"
    if color_system == "256":
        return "256"
    return "16"


def viridis_rgb(t: float) -> tuple[int, int, int]:
    """Viridis colour at `t` in [0, 1] (clamped), as 8-bit RGB."""
    t = min(1.0, max(0.0, float(t))) if not math.isnan(t) else 0.0
    pos = t * (len(_VIRIDIS_ANCHORS) - 1)
    i = min(int(pos), len(_VIRIDIS_ANCHORS) - 2)
    frac = pos - i
    rgb = _VIRIDIS_ANCHORS[i] * (1 - frac) + _VIRIDIS_ANCHORS[i + 1] * frac
    return (round(rgb[0]), round(rgb[1]), round(rgb[2]))


def heat_colors(depth: ColorDepth, levels: int = HEAT_LEVELS) -> list[Color]:
    """The heatmap palette at a colour depth: `levels` colours, low → high signal."""
    if depth == "16":
        return [Color.parse(name) for name in _RAMP_16]
    colors = [Color.from_rgb(*viridis_rgb(i / (levels - 1))) for i in range(levels)]
    if depth == "256":
        colors = [c.downgrade(ColorSystem.EIGHT_BIT) for c in colors]
    return colors


def heat_range(values: np.ndarray, step: float = 5.0, min_span: float = 10.0) -> tuple[float, float]:
    """Legend range for RSSI values: data min/max rounded out to `step` dB, at least `min_span` wide.

    Returns (-95, -35) when there is no finite value.
    """
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return (-95.0, -35.0)
    lo = math.floor(float(finite.min()) / step) * step
    hi = math.ceil(float(finite.max()) / step) * step
    if hi - lo < min_span:
        mid = (hi + lo) / 2
        lo, hi = mid - min_span / 2, mid + min_span / 2
    return (lo, hi)


def heat_level(values: np.ndarray, vmin: float, vmax: float, levels: int) -> np.ndarray:
    """Palette index of each value (NaN → -1)."""
    v = np.asarray(values, dtype=float)
    t = (v - vmin) / (vmax - vmin) if vmax > vmin else np.zeros_like(v)
    idx = np.clip(np.floor(t * levels), 0, levels - 1)
    out = np.where(np.isfinite(v), idx, -1)
    return out.astype(np.int64)


def render_legend(vmin: float, vmax: float, width: int, depth: ColorDepth, unit: str = "dBm") -> Text:
    """One-line colour bar `-90 ████████ -40 dBm` fitting `width` characters."""
    colors = heat_colors(depth)
    left, right = f"{vmin:.0f} ", f" {vmax:.0f} {unit}"
    bar_w = max(1, width - len(left) - len(right))
    text = Text(left)
    for i in range(bar_w):
        c = colors[min(len(colors) - 1, int(i * len(colors) / bar_w))]
        text.append(" ", Style(bgcolor=c))
    text.append(right)
    return text


@dataclass(frozen=True)
class Occupancy:
    """Walls/furniture as a boolean grid (True = occupied), from the plan or a lidar map."""

    spec: GridSpec
    occupied: np.ndarray  # (ny, nx) bool


@dataclass
class MapScene:
    """Everything the map panel draws, in `map` coordinates (metres).

    Attributes:
        bounds: (xmin, ymin, xmax, ymax) of the view.
        occupancy: walls and obstacles, or None.
        grid: the coverage/heatmap cell grid.
        counts: samples per cell (ny, nx), or None.
        target: samples per cell wanted (config.survey.samples_per_cell).
        heat: the selected AP's per-cell mean RSSI (ny, nx; NaN = unsampled), or None.
        heat_range: (vmin, vmax) of the heat colours; None = from the data.
        samples: scan positions (n, 2).
        trail: recent robot positions (n, 2), oldest first.
        pose: robot (x, y, yaw) or None.
        grid_points: ground-truth grid points (x, y, done).
        area: cells of `grid` that belong to the surveyed floor (ny, nx bool) or None = all.
        earlier_counts: the floor's earlier sessions' samples per cell (a site), or None.
        earlier_heat: their mean RSSI of the selected AP per cell (NaN = not heard), or None.
        earlier_samples: their scan positions (n, 2).
        outline: the autopilot's bounds in force (a closed polygon), or () for none drawn.
        draft: the bounds being drawn (the editor's vertices, in order), or ().
        draft_closed: the draft is a closed polygon (its last vertex joins its first).
        cursor: the bounds editor's cursor, or None.
    """

    bounds: tuple[float, float, float, float]
    occupancy: Occupancy | None = None
    grid: GridSpec | None = None
    counts: np.ndarray | None = None
    target: int = 3
    heat: np.ndarray | None = None
    heat_range: tuple[float, float] | None = None
    samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    trail: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pose: tuple[float, float, float] | None = None
    grid_points: Sequence[tuple[float, float, bool]] = ()
    area: np.ndarray | None = None
    earlier_counts: np.ndarray | None = None
    earlier_heat: np.ndarray | None = None
    earlier_samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    outline: Sequence[tuple[float, float]] = ()
    draft: Sequence[tuple[float, float]] = ()
    draft_closed: bool = False
    cursor: tuple[float, float] | None = None


@dataclass(frozen=True)
class View:
    """Where each character cell lies in the world: column/row centres and the scale."""

    width: int
    height: int
    m_per_col: float
    x_left: float
    y_top: float

    @classmethod
    def fit(cls, bounds: tuple[float, float, float, float], width: int, height: int) -> View:
        xmin, ymin, xmax, ymax = bounds
        w, h = max(xmax - xmin, 1e-6), max(ymax - ymin, 1e-6)
        m = max(w / width, h / (2 * height))  # a row is two columns tall
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        return cls(width, height, m, cx - width * m / 2, cy + height * m)

    def col_x(self) -> np.ndarray:
        return self.x_left + (np.arange(self.width) + 0.5) * self.m_per_col

    def row_y(self) -> np.ndarray:
        return self.y_top - (np.arange(self.height) + 0.5) * 2 * self.m_per_col

    def to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(col, row, inside) of world points."""
        col = np.floor((np.asarray(x, dtype=float) - self.x_left) / self.m_per_col).astype(np.int64)
        row = np.floor((self.y_top - np.asarray(y, dtype=float)) / (2 * self.m_per_col)).astype(np.int64)
        inside = (col >= 0) & (col < self.width) & (row >= 0) & (row < self.height)
        return col, row, inside

    def centre(self, col: int, row: int) -> tuple[float, float]:
        """The world point (m) at the centre of character (col, row) (need not be on screen)."""
        return (self.x_left + (col + 0.5) * self.m_per_col, self.y_top - (row + 0.5) * 2 * self.m_per_col)


def view_bounds(
    area: Sequence[tuple[float, float]] | None,
    grid: GridSpec | None,
    pose: tuple[float, float] | None = None,
    margin: float = 1.0,
) -> tuple[float, float, float, float]:
    """What the map shows: the survey area (else the grid, else 10 m around 0) plus `margin`,
    grown to keep `pose` (x, y) in view."""
    if area:
        xs, ys = [p[0] for p in area], [p[1] for p in area]
        lo_x, lo_y, hi_x, hi_y = min(xs), min(ys), max(xs), max(ys)
    elif grid is not None:
        lo_x, lo_y = grid.x0, grid.y0
        hi_x, hi_y = grid.x0 + grid.nx * grid.cell, grid.y0 + grid.ny * grid.cell
    else:
        lo_x, lo_y, hi_x, hi_y = -5.0, -5.0, 5.0, 5.0
    lo_x, lo_y, hi_x, hi_y = lo_x - margin, lo_y - margin, hi_x + margin, hi_y + margin
    if pose is not None:
        lo_x, lo_y = min(lo_x, pose[0] - margin), min(lo_y, pose[1] - margin)
        hi_x, hi_y = max(hi_x, pose[0] + margin), max(hi_y, pose[1] + margin)
    return (lo_x, lo_y, hi_x, hi_y)


def occupancy_mask(occ: Occupancy, view: View) -> np.ndarray:
    """(2·height, width) bool at half-character rows (square pixels): True where a wall is.

    Scattering occupied cells into pixels (rather than sampling at pixel centres) keeps thin walls
    visible however coarse the terminal is; half rows let a wall take half a character.
    """
    mask = np.zeros((2 * view.height, view.width), dtype=bool)
    iy, ix = np.nonzero(occ.occupied)
    if ix.size == 0:
        return mask
    xs = occ.spec.x0 + (ix + 0.5) * occ.spec.cell
    ys = occ.spec.y0 + (iy + 0.5) * occ.spec.cell
    col = np.floor((xs - view.x_left) / view.m_per_col).astype(np.int64)
    sub = np.floor((view.y_top - ys) / view.m_per_col).astype(np.int64)
    inside = (col >= 0) & (col < view.width) & (sub >= 0) & (sub < 2 * view.height)
    mask[sub[inside], col[inside]] = True
    return mask


def _grid_lookup(spec: GridSpec, view: View) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each character: grid cell (ix, iy) under its centre and whether it is on the grid."""
    gx, gy = np.meshgrid(view.col_x(), view.row_y())
    return spec.index(gx, gy)


def _cell_label_mask(spec: GridSpec, view: View) -> np.ndarray:
    """(height, width) bool: the character under each grid cell's centre (where its count goes)."""
    mask = np.zeros((view.height, view.width), dtype=bool)
    xs, ys = spec.centres()
    gx, gy = np.meshgrid(xs, ys)
    col, row, inside = view.to_cell(gx.ravel(), gy.ravel())
    mask[row[inside], col[inside]] = True
    return mask


# Foreground kinds (index into _FG) and fixed styles.
(_FG_NONE, _FG_WALL, _FG_DIM, _FG_COUNT, _FG_DOT, _FG_TRAIL, _FG_ROBOT, _FG_GRID, _FG_GRID_DONE, _FG_EARLIER,
 _FG_SHADE, _FG_BOUNDS, _FG_DRAFT, _FG_CURSOR) = range(14)  # < 16: _compose packs bg * 16 + fg
_FG_STYLES: dict[int, Style] = {
    _FG_NONE: Style(),
    _FG_WALL: Style(color=Color.from_rgb(150, 150, 150)),
    _FG_DIM: Style(color=Color.from_rgb(100, 100, 100)),
    _FG_COUNT: Style(color="black", bold=True),
    _FG_DOT: Style(color="white", bold=True),
    _FG_TRAIL: Style(color="bright_yellow"),
    _FG_ROBOT: Style(color="bright_red", bold=True),
    _FG_GRID: Style(color="bright_magenta", bold=True),
    _FG_GRID_DONE: Style(color="bright_green", bold=True),
    _FG_EARLIER: Style(color="bright_cyan"),  # earlier sessions' samples and counts
    _FG_SHADE: Style(color="black"),  # "░" over a heat colour: the value is an earlier session's
    _FG_BOUNDS: Style(color=Color.from_rgb(90, 170, 255), bold=True),  # the autopilot's bounds
    _FG_DRAFT: Style(color="bright_white", bold=True),  # the bounds being drawn
    _FG_CURSOR: Style(color="bright_yellow", bold=True),
}
VERTEX_GLYPH = "●"  # a bounds vertex
CURSOR_GLYPH = "╋"  # the bounds editor's cursor
EARLIER_GLYPH = "░"  # heatmap cells known only from the floor's earlier sessions
EARLIER_DOT = "∘"  # samples layer: an earlier session's scan
# Coverage background colours: still needs samples (stands out) → enough samples.
_COVER_NEED = Color.from_rgb(230, 120, 20)
_COVER_NEED_16 = Color.parse("red")
_COVER_DONE = (Color.from_rgb(20, 90, 40), Color.from_rgb(30, 125, 55), Color.from_rgb(45, 165, 75))
_COVER_DONE_16 = (Color.parse("green"), Color.parse("green"), Color.parse("bright_green"))
# Coverage by the floor's earlier sessions only (a site): blue, a need / done shade.
_COVER_EARLIER = (Color.from_rgb(40, 70, 130), Color.from_rgb(30, 50, 95))
_COVER_EARLIER_16 = (Color.parse("blue"), Color.parse("blue"))


class MapRenderer:
    """Renders `MapScene`s; caches the wall mask and grid lookup per view (they rarely change)."""

    def __init__(self, depth: ColorDepth = "truecolor") -> None:
        self.depth = depth
        self._cache_key: tuple | None = None
        self._walls: np.ndarray | None = None
        self._lookup: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._labels: np.ndarray | None = None
        self._styles: dict[tuple[int, int], Style] = {}
        self._bg: list[Color | None] = []
        self._set_palette()

    def _set_palette(self) -> None:
        heat = heat_colors(self.depth)
        need = _COVER_NEED_16 if self.depth == "16" else _COVER_NEED
        done = _COVER_DONE_16 if self.depth == "16" else _COVER_DONE
        earlier = _COVER_EARLIER_16 if self.depth == "16" else _COVER_EARLIER
        if self.depth == "256":
            need = need.downgrade(ColorSystem.EIGHT_BIT)
            done = tuple(c.downgrade(ColorSystem.EIGHT_BIT) for c in done)
            earlier = tuple(c.downgrade(ColorSystem.EIGHT_BIT) for c in earlier)
        # bg index 0 = none, 1..len(heat) = heat levels, then coverage colours, then earlier ones.
        self._bg = [None, *heat, need, *done, *earlier]
        self._heat_base = 1
        self._heat_n = len(heat)
        self._need_bg = 1 + len(heat)
        self._done_bg = self._need_bg + 1
        self._earlier_bg = self._done_bg + len(done)
        self._styles.clear()

    def _style(self, bg: int, fg: int) -> Style:
        key = (bg, fg)
        style = self._styles.get(key)
        if style is None:
            base = _FG_STYLES[fg]
            color = self._bg[bg]
            style = base + Style(bgcolor=color) if color is not None else base
            self._styles[key] = style
        return style

    def render(self, scene: MapScene, width: int, height: int, layer: Layer = "coverage") -> Text:
        """The map as `height` lines of `width` characters."""
        text = Text(no_wrap=True, overflow="crop", end="")
        rows = self.render_rows(scene, width, height, layer)
        for r, row in enumerate(rows):
            for chunk, style in row:
                text.append(chunk, style)
            if r < len(rows) - 1:
                text.append("\n")
        return text

    def render_rows(self, scene: MapScene, width: int, height: int,
                    layer: Layer = "coverage") -> list[list[tuple[str, Style]]]:
        """The map as rows of (characters, style) runs (what a line-API widget turns into strips)."""
        width, height = max(1, width), max(1, height)
        view = View.fit(scene.bounds, width, height)
        key = (width, height, scene.bounds, id(scene.occupancy), scene.grid)
        if key != self._cache_key:
            self._cache_key = key
            self._walls = occupancy_mask(scene.occupancy, view) if scene.occupancy else None
            self._lookup = _grid_lookup(scene.grid, view) if scene.grid else None
            self._labels = _cell_label_mask(scene.grid, view) if scene.grid else None
        glyph = np.full((height, width), " ", dtype="<U1")
        bg = np.zeros((height, width), dtype=np.int64)
        fg = np.zeros((height, width), dtype=np.int64)

        if scene.grid is not None and self._lookup is not None:
            self._paint_grid(scene, layer, glyph, bg, fg)
        if self._walls is not None:
            top, bottom = self._walls[0::2], self._walls[1::2]
            full = top & bottom
            glyph[top & ~bottom], glyph[bottom & ~top], glyph[full] = "▀", "▄", "█"
            fg[top | bottom] = _FG_WALL
            bg[full] = 0
        if layer == "samples" and len(scene.earlier_samples):
            self._paint_points(view, scene.earlier_samples, EARLIER_DOT, _FG_EARLIER, glyph, fg)
        if layer == "samples" and len(scene.samples):
            self._paint_points(view, scene.samples, "•", _FG_DOT, glyph, fg)
        if len(scene.trail):
            # the trail never hides a scan dot or a cell's sample count
            self._paint_points(view, scene.trail, "·", _FG_TRAIL, glyph, fg, keep=("•", *"0123456789"))
        if len(scene.outline) >= 2:
            _paint_polyline(view, scene.outline, True, _FG_BOUNDS, glyph, fg)
        if len(scene.draft):
            _paint_polyline(view, scene.draft, scene.draft_closed, _FG_DRAFT, glyph, fg)
        for gx, gy, done in scene.grid_points:
            col, row, inside = view.to_cell(np.array([gx]), np.array([gy]))
            if inside[0]:
                glyph[row[0], col[0]] = "◆" if done else "+"
                fg[row[0], col[0]] = _FG_GRID_DONE if done else _FG_GRID
        if scene.pose is not None:
            x, y, yaw = scene.pose
            col, row, inside = view.to_cell(np.array([x]), np.array([y]))
            if inside[0]:
                octant = round((yaw % (2 * math.pi)) / (math.pi / 4)) % 8
                glyph[row[0], col[0]] = _ARROWS[octant]
                fg[row[0], col[0]] = _FG_ROBOT
        if scene.cursor is not None:
            col, row, inside = view.to_cell(np.array([scene.cursor[0]]), np.array([scene.cursor[1]]))
            if inside[0]:
                glyph[row[0], col[0]], fg[row[0], col[0]] = CURSOR_GLYPH, _FG_CURSOR
        return self._compose(glyph, bg, fg)

    def _paint_grid(self, scene: MapScene, layer: Layer, glyph: np.ndarray, bg: np.ndarray,
                    fg: np.ndarray) -> None:
        assert self._lookup is not None
        ix, iy, on = self._lookup
        ixc, iyc = np.where(on, ix, 0), np.where(on, iy, 0)
        floor = on.copy()
        if scene.area is not None:
            floor &= scene.area[iyc, ixc]
        if layer == "heatmap" and (scene.heat is not None or scene.earlier_heat is not None):
            heat = scene.heat if scene.heat is not None else np.full(scene.earlier_heat.shape, np.nan)
            earlier = scene.earlier_heat
            both = heat if earlier is None else np.where(np.isnan(heat), earlier, heat)
            vmin, vmax = scene.heat_range or heat_range(both)
            lv = heat_level(both, vmin, vmax, self._heat_n)[iyc, ixc]
            has = floor & (lv >= 0)
            bg[has] = self._heat_base + lv[has]
            old = has & np.isnan(heat[iyc, ixc])  # only an earlier session heard it there
            glyph[old], fg[old] = EARLIER_GLYPH, _FG_SHADE
            dim = floor & ~has
            glyph[dim], fg[dim] = "·", _FG_DIM
            return
        counts = scene.counts[iyc, ixc] if scene.counts is not None else np.zeros_like(ix)
        if layer == "coverage":
            need = floor & (counts > 0) & (counts < scene.target)
            done = floor & (counts >= scene.target)
            empty = floor & (counts == 0)
            glyph[empty], fg[empty] = "·", _FG_DIM
            bg[need] = self._need_bg
            fg[need] = _FG_COUNT
            digit = need & self._labels if self._labels is not None else need  # one digit per cell
            glyph[digit] = _DIGITS[np.clip(counts[digit], 0, 9)]
            shade = np.clip(counts // max(1, scene.target) - 1, 0, 2)
            bg[done] = self._done_bg + shade[done]
            if scene.earlier_counts is not None:  # cells only the floor's earlier sessions sampled
                before = scene.earlier_counts[iyc, ixc]
                old = empty & (before > 0)
                enough = before >= scene.target
                bg[old] = self._earlier_bg + enough[old]
                fg[old] = _FG_EARLIER
                label = old & ~enough & (self._labels if self._labels is not None else old)
                glyph[old] = " "
                glyph[label] = _DIGITS[np.clip(before[label], 0, 9)]
        else:  # samples: floor only, dots painted afterwards
            glyph[floor], fg[floor] = "·", _FG_DIM

    @staticmethod
    def _paint_points(view: View, xy: np.ndarray, ch: str, kind: int, glyph: np.ndarray, fg: np.ndarray,
                      keep: tuple[str, ...] = ()) -> None:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        col, row, inside = view.to_cell(xy[:, 0], xy[:, 1])
        col, row = col[inside], row[inside]
        walls = np.isin(glyph[row, col], ("█", "▀", "▄"))
        if keep:
            walls |= np.isin(glyph[row, col], keep)
        col, row = col[~walls], row[~walls]
        glyph[row, col] = ch
        fg[row, col] = kind

    def _compose(self, glyph: np.ndarray, bg: np.ndarray, fg: np.ndarray) -> list[list[tuple[str, Style]]]:
        """Runs of equal style per row (few segments: fast to draw)."""
        height, width = glyph.shape
        key = bg * 16 + fg
        out: list[list[tuple[str, Style]]] = []
        lines = ["".join(r) for r in glyph.tolist()]
        for r in range(height):
            line = lines[r]
            k = key[r]
            edges = (np.flatnonzero(k[1:] != k[:-1]) + 1).tolist()
            row = []
            for a, b in zip([0, *edges], [*edges, width], strict=True):
                kk = int(k[a])
                row.append((line[a:b], self._style(kk // 16, kk % 16)))
            out.append(row)
        return out


def _edge_glyph(dcol: float, drow: float) -> str:
    """The line character of an edge going `dcol` columns right and `drow` rows down (a row is
    two columns tall on screen)."""
    dx, dy = abs(dcol), 2 * abs(drow)
    if dy <= 0.4 * dx:
        return "─"
    if dx <= 0.4 * dy:
        return "│"
    return "╲" if (dcol > 0) == (drow > 0) else "╱"


def _paint_polyline(view: View, points: Sequence[tuple[float, float]], closed: bool, kind: int,
                    glyph: np.ndarray, fg: np.ndarray) -> None:
    """Edges as line characters through the cells they cross, vertices as `VERTEX_GLYPH`."""
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    # fractional character coordinates of the vertices
    fc = (xy[:, 0] - view.x_left) / view.m_per_col
    fr = (view.y_top - xy[:, 1]) / (2 * view.m_per_col)
    n = len(xy)
    for i in range(n if closed and n >= 3 else n - 1):
        j = (i + 1) % n
        dcol, drow = fc[j] - fc[i], fr[j] - fr[i]
        steps = math.ceil(2 * max(abs(dcol), abs(drow))) + 1
        t = np.linspace(0.0, 1.0, steps)
        col = np.floor(fc[i] + t * dcol).astype(np.int64)
        row = np.floor(fr[i] + t * drow).astype(np.int64)
        ok = (col >= 0) & (col < view.width) & (row >= 0) & (row < view.height)
        glyph[row[ok], col[ok]] = _edge_glyph(dcol, drow)
        fg[row[ok], col[ok]] = kind
    col, row = np.floor(fc).astype(np.int64), np.floor(fr).astype(np.int64)
    ok = (col >= 0) & (col < view.width) & (row >= 0) & (row < view.height)
    glyph[row[ok], col[ok]] = VERTEX_GLYPH
    fg[row[ok], col[ok]] = kind


def render_map(scene: MapScene, width: int, height: int, layer: Layer = "coverage",
               depth: ColorDepth = "truecolor") -> Text:
    """One-shot `MapRenderer(depth).render(...)` (the widget keeps a renderer for its cache)."""
    return MapRenderer(depth).render(scene, width, height, layer)


def sparkline(values: Sequence[float], width: int) -> str:
    """A tiny ▁▂▃▅▇ bar of the last `width` values (for rates in the status panel)."""
    bars = "▁▂▃▄▅▆▇█"
    vals = list(values)[-width:]
    if not vals:
        return ""
    hi = max(vals) or 1.0
    return "".join(bars[min(7, int(v / hi * 7.999))] for v in vals)
