"""Occupancy maps on disk: ROS map_server PGM + YAML, and a PNG picture with the trajectory.

The PGM/YAML pair is what `nav2_map_server`'s map_saver writes in its default "trinary" mode:
an 8-bit binary PGM (P5) whose first row is the map's top (largest y), occupied = 0 (black),
free = 254, unknown = 205; the YAML names the image, the resolution (m/cell), the origin (x, y,
yaw of the lower-left pixel in `map`), negate 0, occupied_thresh 0.65 and free_thresh 0.25.
With those thresholds map_server reads the image back as the same three classes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.grid import GridSpec
from pipeline.plots import plot_text, save_png

# A map cell larger than 100 m or a side over 20,000 pixels is no indoor occupancy grid.
MAX_MAP_CELL_M = 100.0
MAX_MAP_PIXELS = 20000
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.25
PIX_OCCUPIED, PIX_FREE, PIX_UNKNOWN = 0, 254, 205


def trinary(prob: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """(ny, nx) uint8 map_saver pixels from occupancy probability (rows still y-up)."""
    known = np.abs(prob - 0.5) > 1e-9 if known is None else known
    img = np.full(prob.shape, PIX_UNKNOWN, dtype=np.uint8)
    img[known & (prob >= OCCUPIED_THRESH)] = PIX_OCCUPIED
    img[known & (prob <= FREE_THRESH)] = PIX_FREE
    return img


def encode_pgm(pixels: np.ndarray) -> bytes:
    """Binary PGM (P5, maxval 255) of (rows, cols) uint8 pixels, first row at the top."""
    h, w = pixels.shape
    return f"P5\n{w} {h}\n255\n".encode("ascii") + np.ascontiguousarray(pixels, dtype=np.uint8).tobytes()


def map_yaml(image_name: str, spec: GridSpec) -> str:
    """The map_server YAML text for an image covering `spec`."""
    return (
        f"image: {image_name}\n"
        "mode: trinary\n"
        f"resolution: {spec.cell:.6g}\n"
        f"origin: [{spec.x0:.6f}, {spec.y0:.6f}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )


def write_map(
    directory: str | Path, spec: GridSpec, prob: np.ndarray, name: str = "map"
) -> tuple[Path, Path]:
    """Write `name.pgm` + `name.yaml` (ROS map_server format) into `directory`."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        pgm = d / f"{name}.pgm"
        yml = d / f"{name}.yaml"
        pgm.write_bytes(encode_pgm(np.flipud(trinary(prob))))
        yml.write_text(map_yaml(pgm.name, spec), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write the map into {d}: {exc.strerror}") from None
    return pgm, yml


def _map_fields(yaml_path: Path) -> dict[str, str]:
    fields: dict[str, str] = {}
    for line in yaml_path.read_text(encoding="utf-8").splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields[key.strip()] = value.strip()
    return fields


def map_files(yaml_path: str | Path) -> list[Path]:
    """The files a map_server map is read from: its YAML and the image it names (when readable)."""
    yaml_path = Path(yaml_path)
    try:
        image = _map_fields(yaml_path).get("image")
    except (OSError, UnicodeDecodeError):
        return [yaml_path]
    return [yaml_path, yaml_path.parent / image] if image else [yaml_path]


def read_map(yaml_path: str | Path) -> tuple[GridSpec, np.ndarray]:
    """Read a map_server PGM+YAML pair (our own, or foreign with the same keys) → (spec, pixels y-up).

    Only binary PGM (P5) images are supported.

    Raises:
        InputError: a YAML without image/resolution/origin, a resolution that is not a positive
            finite cell size, a missing image, or an image that is not a whole P5 PGM.
    """
    yaml_path = Path(yaml_path)
    fields = _map_fields(yaml_path)
    try:
        image = yaml_path.parent / fields["image"]
        res = float(fields["resolution"])
        origin = [float(v) for v in fields["origin"].strip("[]").split(",")]
    except (KeyError, ValueError):
        raise InputError(f"{yaml_path}: not a map_server YAML (image, resolution, origin)") from None
    if not (math.isfinite(res) and 0 < res <= MAX_MAP_CELL_M):
        raise InputError(f"{yaml_path}: resolution {res:g} is not a cell size in (0, {MAX_MAP_CELL_M:g}] m")
    if len(origin) < 2 or not all(math.isfinite(v) for v in origin):
        raise InputError(f"{yaml_path}: origin must be [x, y, yaw] in finite metres")
    try:
        data = image.read_bytes()
    except OSError as exc:
        raise InputError(f"{yaml_path}: cannot read its image {image} ({exc.strerror or exc})") from None
    if not data.startswith(b"P5"):
        raise InputError(f"{image}: only binary PGM (P5) is supported")
    try:
        w, h, start = _pgm_header(data)
    except (ValueError, IndexError):
        raise InputError(f"{image}: not a whole binary PGM (P5) header (width, height, maxval < 256, "
                         f"at most {MAX_MAP_PIXELS} pixels a side)") from None
    if len(data) < start + w * h:
        raise InputError(f"{image}: truncated ({len(data) - start} of {w * h} pixel bytes)")
    pixels = np.frombuffer(data[start : start + w * h], dtype=np.uint8).reshape(h, w)
    return GridSpec(origin[0], origin[1], res, w, h), np.flipud(pixels).copy()


def _pgm_header(data: bytes) -> tuple[int, int, int]:
    """(width, height, offset of the pixels) of a P5 PGM with maxval < 256; ValueError otherwise."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # magic, width, height, maxval — comments allowed between them
        while data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while end < len(data) and not data[end : end + 1].isspace():
            end += 1
        if end == pos:
            raise ValueError("short header")
        tokens.append(data[pos:end])
        pos = end
    if tokens[0] != b"P5":
        raise ValueError("not P5")
    w, h, maxval = int(tokens[1]), int(tokens[2]), int(tokens[3])
    if not (0 < w <= MAX_MAP_PIXELS and 0 < h <= MAX_MAP_PIXELS and 0 < maxval < 256):
        raise ValueError("size")
    return w, h, pos + 1


def write_png(
    path: str | Path,
    spec: GridSpec,
    prob: np.ndarray,
    trajectories: dict[str, np.ndarray] | None = None,
    title: str = "",
) -> Path:
    """A PNG of the map (black walls, white free space, grey unknown) with trajectories drawn over.

    Args:
        trajectories: label → (n, 2) xy in `map`, drawn in order with a legend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    img = trinary(prob)
    w_m, h_m = spec.nx * spec.cell, spec.ny * spec.cell
    scale = min(12.0 / max(w_m, 1e-6), 12.0 / max(h_m, 1e-6), 1.5)
    fig, ax = plt.subplots(figsize=(max(3.0, w_m * scale) + 0.5, max(3.0, h_m * scale) + 0.7), dpi=110)
    try:
        extent = (spec.x0, spec.x0 + w_m, spec.y0, spec.y0 + h_m)
        ax.imshow(img, cmap="gray", vmin=0, vmax=255, origin="lower", extent=extent, interpolation="nearest")
        for label, xy in (trajectories or {}).items():
            xy = np.asarray(xy)
            if len(xy):  # ground truth dashed on top, so an estimate lying on it stays visible
                truth = "truth" in label
                ax.plot(xy[:, 0], xy[:, 1], lw=0.8, label=label, ls="--" if truth else "-",
                        zorder=3 if truth else 2)
        if trajectories:
            ax.legend(loc="upper right", fontsize=7)
        # Framed on the map: a drifting odometry path would otherwise set the limits (clipped).
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
        if title:
            ax.set_title(plot_text(title), fontsize=9)
        save_png(fig, path, tight_layout=True)
    finally:
        plt.close(fig)
    return path
