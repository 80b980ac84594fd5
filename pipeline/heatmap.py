"""Per-AP RSSI heatmaps and the "location samples on map" plot (the paper's Fig. "Fingerprinting
Dataset Visualization" a and b), as PNG.

The grid values come from `pipeline.grid.cell_mean` — the same function the TUI's live heatmap
uses — on a grid covering all reference points, so the heatmaps of different APs share cells.
Unsampled cells are NaN and drawn blank; the colour map is viridis with a colour bar in dBm;
sample locations are drawn on top, and an occupancy map (walls, free, unknown) underneath when
one is given: `(GridSpec, array)` with a bool array (True = occupied) or map_server pixels, or
the path of a ROS map YAML.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.fingerprints import FingerprintTable
from pipeline.grid import DEFAULT_CELL_M, GridSpec, cell_mean
from pipeline.plots import plot_text, save_png

OCCUPIED, FREE, UNKNOWN = 1, 0, -1
# map_server: p = (255 − pixel) / 255 (negate 0); occupied when p > occupied_thresh, free when
# p < free_thresh. Defaults are ROS 1 map_saver's; Nav2 Humble's map_saver writes free_thresh 0.25,
# with which its own unknown pixel (205, p = 0.196) would read back as free (navigation2 #5278),
# so in trinary mode 205 is always unknown here.
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
TRINARY_UNKNOWN_PIXEL = 205

Occupancy = tuple[GridSpec, np.ndarray]
VIEW_MARGIN_M = 0.5  # map shown around the sampled area (a world map may span several rooms)


@dataclass(frozen=True, eq=False)
class ApGrid:
    """One AP's cell grid: mean RSSI (NaN = no sample) and sample count per cell, rows = y."""

    bssid: str
    spec: GridSpec
    mean: np.ndarray
    count: np.ndarray


def ap_counts(table: FingerprintTable) -> dict[str, int]:
    """How many rows heard each AP."""
    return {b: int(n) for b, n in zip(table.bssids, (~np.isnan(table.rssi)).sum(axis=0), strict=True)}


def default_ap(table: FingerprintTable) -> str:
    """The AP heard in the most rows (ties → the earlier column)."""
    if not table.bssids:
        raise InputError("the table has no AP columns")
    heard = (~np.isnan(table.rssi)).sum(axis=0)
    if not heard.any():
        raise InputError("no AP was heard in any row (every RSSI column is empty)")
    return table.bssids[int(np.argmax(heard))]


def resolve_ap(table: FingerprintTable, bssid: str | None) -> str:
    """The table's column for `bssid` (case-insensitive), the most heard AP when None.

    Raises:
        InputError: one line naming a few known APs (the most heard first).
    """
    if bssid is None:
        return default_ap(table)
    counts = ap_counts(table)
    for name in table.bssids:
        if name.lower() == bssid.lower():
            if not counts[name]:
                raise InputError(f"AP {name} was never heard in this table (its column is empty)")
            return name
    known = sorted(counts, key=lambda b: -counts[b])[:5]
    more = f", … ({len(counts)} in all)" if len(counts) > 5 else ""
    raise InputError(f"unknown AP {bssid!r}; known: {', '.join(known)}{more}")


def table_grid(table: FingerprintTable, cell: float = DEFAULT_CELL_M) -> GridSpec:
    """The grid covering every reference point of the table."""
    if cell <= 0:
        raise InputError(f"cell size must be positive, got {cell}")
    return GridSpec.covering(table.xy, cell)


def ap_grid(
    table: FingerprintTable, bssid: str, cell: float = DEFAULT_CELL_M, spec: GridSpec | None = None
) -> ApGrid:
    """Cell-mean RSSI of one AP over `spec` (default: the grid covering all reference points)."""
    name = resolve_ap(table, bssid)
    spec = spec or table_grid(table, cell)
    j = table.bssids.index(name)
    mean, count = cell_mean(spec, table.xy[:, 0], table.xy[:, 1], table.rssi[:, j])
    return ApGrid(name, spec, mean, count)


def _map_params(path: Path) -> dict[str, str]:
    """The scalar `key: value` fields of a map_server YAML (mode, negate, thresholds)."""
    fields = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields[key.strip()] = value.split("#", 1)[0].strip()
    return fields


def occupancy_state(occupancy: Occupancy | str | Path) -> tuple[GridSpec, np.ndarray]:
    """(spec, int8 state y-up: 1 occupied, 0 free, −1 unknown) from any accepted map form.

    A bool array means True = occupied; an integer array is map_server pixels (trinary, negate 0,
    default thresholds); a YAML path is read with its own mode, negate and thresholds.
    """
    params: dict[str, str] = {}
    if isinstance(occupancy, (str, Path)):
        path = Path(occupancy)
        if not path.is_file():
            raise InputError(f"no such map YAML: {path}")
        from pipeline.slam.mapio import read_map  # the one map_server image reader

        try:
            spec, pixels = read_map(path)
            params = _map_params(path)
        except (OSError, ValueError, IndexError) as exc:
            raise InputError(f"{path}: unreadable map ({exc})") from None
        occupancy = (spec, pixels)
    spec, arr = occupancy
    arr = np.asarray(arr)
    if arr.shape != spec.shape:
        raise InputError(f"occupancy array {arr.shape} does not match its grid {spec.shape}")
    if arr.dtype == bool:
        return spec, np.where(arr, OCCUPIED, FREE).astype(np.int8)
    try:
        occ_t = float(params.get("occupied_thresh", OCCUPIED_THRESH))
        free_t = float(params.get("free_thresh", FREE_THRESH))
        negate = params.get("negate", "0").strip().lower() in ("1", "true")
    except ValueError:
        raise InputError(f"bad thresholds in the map YAML: {params}") from None
    shade = arr.astype(float) / 255.0
    p = shade if negate else 1.0 - shade
    state = np.full(arr.shape, UNKNOWN, dtype=np.int8)
    state[p > occ_t] = OCCUPIED
    state[p < free_t] = FREE
    if params.get("mode", "trinary") == "trinary" and not negate:
        state[arr == TRINARY_UNKNOWN_PIXEL] = UNKNOWN
    return spec, state


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_map(ax: Any, occupancy: Occupancy | str | Path | None) -> tuple[float, float, float, float] | None:
    if occupancy is None:
        return None
    spec, state = occupancy_state(occupancy)
    img = np.full(state.shape, 1.0)
    img[state == UNKNOWN] = 0.85
    img[state == OCCUPIED] = 0.15
    extent = (spec.x0, spec.x0 + spec.nx * spec.cell, spec.y0, spec.y0 + spec.ny * spec.cell)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest",
              zorder=0)
    return extent


def _finish(fig: Any, ax: Any, out: Path, extents: list[tuple[float, float, float, float]]) -> Path:
    """Frame the samples' grid (first extent) with a margin, within the map when there is one."""
    plt = _plt()
    x0, x1, y0, y1 = extents[0]
    if len(extents) > 1:
        mx0, mx1, my0, my1 = extents[1]
        x0, x1 = max(mx0, x0 - VIEW_MARGIN_M), min(mx1, x1 + VIEW_MARGIN_M)
        y0, y1 = max(my0, y0 - VIEW_MARGIN_M), min(my1, y1 + VIEW_MARGIN_M)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    try:
        save_png(fig, out, tight_layout=True)
    finally:
        plt.close(fig)
    return out


def _figure(spec: GridSpec) -> tuple[Any, Any]:
    w, h = spec.nx * spec.cell, spec.ny * spec.cell
    scale = min(9.0 / max(w, 1e-6), 9.0 / max(h, 1e-6), 1.5)
    return _plt().subplots(figsize=(max(3.5, w * scale) + 1.6, max(3.0, h * scale) + 0.9), dpi=110)


def render_heatmap(
    table: FingerprintTable,
    out_png: str | Path,
    bssid: str | None = None,
    *,
    cell: float = DEFAULT_CELL_M,
    occupancy: Occupancy | str | Path | None = None,
    ssid: str = "",
    spec: GridSpec | None = None,
    label: str = "",
) -> ApGrid:
    """Write one AP's cell-mean RSSI heatmap; returns the grid it drew.

    `spec` fixes the cells (e.g. the live view's survey-area grid); default: the grid covering
    all reference points, on a cell-aligned origin. `label` leads the title (e.g. "floor 3").
    """
    grid = ap_grid(table, resolve_ap(table, bssid), cell, spec)
    cell = grid.spec.cell
    spec = grid.spec
    fig, ax = _figure(spec)
    extents = [(spec.x0, spec.x0 + spec.nx * spec.cell, spec.y0, spec.y0 + spec.ny * spec.cell)]
    map_extent = _draw_map(ax, occupancy)
    if map_extent:
        extents.append(map_extent)
    plt = _plt()
    cmap = plt.get_cmap("viridis").with_extremes(bad=(0.0, 0.0, 0.0, 0.0))  # unsampled cells blank
    values = np.ma.masked_invalid(grid.mean)
    sampled = grid.mean[~np.isnan(grid.mean)]
    vmin, vmax = (float(sampled.min()), float(sampled.max())) if len(sampled) else (-100.0, -30.0)
    if vmin == vmax:
        vmin, vmax = vmin - 1, vmax + 1
    im = ax.imshow(values, cmap=cmap, vmin=vmin, vmax=vmax, origin="lower", extent=extents[0],
                   interpolation="nearest", zorder=1)
    cb = fig.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label("mean RSSI (dBm)")
    j = table.bssids.index(grid.bssid)
    heard = ~np.isnan(table.rssi[:, j])
    ax.scatter(table.xy[~heard, 0], table.xy[~heard, 1], s=4, marker="x", c="0.45", lw=0.5, zorder=2,
               label="sample, AP not heard")
    ax.scatter(table.xy[heard, 0], table.xy[heard, 1], s=5, c="k", lw=0, zorder=3, label="sample, heard")
    ax.legend(loc="upper right", fontsize=6, framealpha=0.7)
    name = plot_text(f"{grid.bssid} ({ssid})" if ssid else grid.bssid)
    lead = f"{plot_text(label)} · " if label else ""
    ax.set_title(f"{lead}{name}: cell mean of {int(heard.sum())} samples, {cell:g} m cells", fontsize=8)
    _finish(fig, ax, Path(out_png), extents)
    return grid


def render_locations(
    table: FingerprintTable,
    out_png: str | Path,
    *,
    cell: float = DEFAULT_CELL_M,
    occupancy: Occupancy | str | Path | None = None,
    label: str = "",
) -> Path:
    """Write the plot of all reference-point locations (on the map when one is given); `label`
    leads the title."""
    spec = table_grid(table, cell)
    fig, ax = _figure(spec)
    extents = [(spec.x0, spec.x0 + spec.nx * spec.cell, spec.y0, spec.y0 + spec.ny * spec.cell)]
    map_extent = _draw_map(ax, occupancy)
    if map_extent:
        extents.append(map_extent)
    ax.scatter(table.xy[:, 0], table.xy[:, 1], s=6, c="tab:red", lw=0, zorder=2)
    lead = f"{label} · " if label else ""
    ax.set_title(f"{lead}{len(table)} location samples (reference points)", fontsize=8)
    return _finish(fig, ax, Path(out_png), extents)
