"""TUM trajectory text files, and the refined-trajectory sidecar stored with a bag.

TUM format (the TUM RGB-D benchmark, read by `evo` and most SLAM tools): one pose per line,
`timestamp tx ty tz qx qy qz qw`, timestamp in seconds, `#` starts a comment. Planar poses are
written with z = 0 and a yaw-only quaternion; reading keeps x, y and the quaternion's yaw.

The sidecar: `wifi-survey slam BAG` writes `BAG/wifi_survey_trajectory.tum` and
`BAG/wifi_survey_trajectory.json` (what made it: source, parameters, ATE, notes). rosbag2
readers (ROS 2 `ros2 bag`, rosbags, `pipeline.bagread`) only open the storage files listed in
`metadata.yaml`, so extra files in the bag directory do not disturb them. `load_refined` reads it
back as a `pipeline.trajectory.Trajectory`, and importing this module registers it as the pose
source "slam" (ranked first in "auto", so `export` uses the best trajectory available).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import BagError, InputError
from pipeline.limits import TIMESTAMP
from pipeline.text import sanitize_for_terminal
from pipeline.trajectory import NS_PER_S, Trajectory

SIDECAR_TUM = "wifi_survey_trajectory.tum"
SIDECAR_JSON = "wifi_survey_trajectory.json"
SOURCE_NAME = "slam"


def format_tum(stamps_ns: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, header: str = "") -> str:
    """TUM text for planar poses (9 decimals of seconds: ns stamps survive a round trip)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    lines.append("# timestamp tx ty tz qx qy qz qw")
    half = 0.5 * np.asarray(yaw, dtype=float)
    qz, qw = np.sin(half), np.cos(half)
    for t, px, py, z, w in zip(np.asarray(stamps_ns, dtype=np.int64), x, y, qz, qw, strict=True):
        sec, ns = divmod(int(t), NS_PER_S)
        lines.append(f"{sec}.{ns:09d} {px:.6f} {py:.6f} 0.000000 0.000000 0.000000 {z:.9f} {w:.9f}")
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, traj: Trajectory, header: str = "") -> Path:
    """Write a trajectory as a TUM file."""
    path = Path(path)
    path.write_text(format_tum(traj.stamps, traj.x, traj.y, traj.yaw, header), encoding="utf-8")
    return path


def parse_tum(text: str, source: str = "tum", frame: str = "map") -> Trajectory:
    """Parse TUM text into a Trajectory (yaw from the quaternion; z, roll and pitch dropped)."""
    stamps: list[int] = []
    rows: list[tuple[float, ...]] = []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(f"TUM line {n}: expected 8 numbers (t x y z qx qy qz qw), got {len(parts)}")
        try:
            stamps.append(_seconds_to_ns(parts[0]))
            rows.append(tuple(float(v) for v in parts[1:]))
        except (ValueError, OverflowError):
            raise InputError(f"TUM line {n}: not a number in {sanitize_for_terminal(line, 60)!r}") from None
        if not TIMESTAMP.contains(stamps[-1] / NS_PER_S):
            raise InputError(f"TUM line {n}: time {parts[0][:30]} s is outside {TIMESTAMP.describe()}")
    if not rows:
        raise InputError("TUM trajectory has no poses")
    a = np.asarray(rows)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise InputError(f"TUM pose {int(np.flatnonzero(bad)[0]) + 1}: not a finite number (NaN or inf)")
    if len(rows) < 2:  # a position between poses is interpolated: one pose places nothing
        raise InputError("TUM trajectory has one pose; at least two are needed")
    qx, qy, qz, qw = a[:, 3], a[:, 4], a[:, 5], a[:, 6]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return Trajectory.build(np.asarray(stamps, dtype=np.int64), a[:, 0], a[:, 1], yaw, frame, source)


def read_tum(path: str | Path, source: str | None = None, frame: str = "map") -> Trajectory:
    """Read a TUM trajectory file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"trajectory file not found: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    return parse_tum(text, source or f"tum:{path.name}", frame)


def _seconds_to_ns(text: str) -> int:
    """Decimal seconds → int ns without float rounding (epoch seconds have 19 digits in ns)."""
    if "e" in text.lower():
        return round(float(text) * NS_PER_S)
    sign = -1 if text.startswith("-") else 1
    whole, _, frac = text.lstrip("+-").partition(".")
    frac = (frac + "000000000")[:9]
    return sign * (int(whole or "0") * NS_PER_S + int(frac))


# ---------------------------------------------------------------- the sidecar
def sidecar_paths(directory: str | Path) -> tuple[Path, Path]:
    """(TUM path, JSON path) of the refined-trajectory sidecar in `directory`."""
    d = Path(directory)
    return d / SIDECAR_TUM, d / SIDECAR_JSON


def save_refined(directory: str | Path, traj: Trajectory, meta: dict[str, Any]) -> tuple[Path, Path]:
    """Store a refined trajectory (+ metadata) as the sidecar in `directory` (the bag dir)."""
    tum, js = sidecar_paths(directory)
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
        write_tum(
            tum, traj, header=f"wifi-survey refined trajectory, source {traj.source}, frame {traj.frame}"
        )
        body = {
            "source": traj.source,
            "frame": traj.frame,
            "poses": len(traj),
            "notes": list(traj.notes),
            **meta,
        }
        js.write_text(json.dumps(body, indent=2, sort_keys=True, default=_jsonable) + "\n", encoding="utf-8")
    except OSError as exc:
        raise InputError(
            f"cannot write the trajectory into {directory}: {exc.strerror} (use --out DIR)"
        ) from None
    return tum, js


def load_refined(directory: str | Path) -> Trajectory:
    """The refined trajectory stored with a bag (raises BagError when there is none).

    The Trajectory's `source` is "slam" (or what the JSON names, e.g. "tum:file.txt" for an
    imported one) and `notes` carry the JSON's notes, so `export` can say what it used.
    """
    tum, js = sidecar_paths(directory)
    if not tum.is_file():
        raise BagError(f"bag {directory}: no refined trajectory (run `wifi-survey slam {directory}`)")
    meta: dict[str, Any] = {}
    if js.is_file():
        try:
            meta = json.loads(js.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            meta = {}
    try:
        traj = parse_tum(
            tum.read_text(encoding="utf-8"),
            str(meta.get("source", SOURCE_NAME)),
            str(meta.get("frame", "map")),
        )
    except InputError as exc:
        raise BagError(f"bag {directory}: bad {tum.name}: {exc}") from None
    notes = tuple(str(n) for n in meta.get("notes", ()))
    return Trajectory(traj.stamps, traj.x, traj.y, traj.yaw, traj.frame, traj.source, notes)


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _refined_source(bag: Any) -> Trajectory:
    return load_refined(bag.path if Path(bag.path).is_dir() else Path(bag.path).parent)


def register() -> None:
    """Register the sidecar as bagread's pose source "slam" (first in "auto")."""
    from pipeline.bagread import register_pose_source

    register_pose_source(
        SOURCE_NAME,
        _refined_source,
        auto_rank=10,
        help=f"refined trajectory stored with the bag ({SIDECAR_TUM}, by `wifi-survey slam`)",
    )


register()
