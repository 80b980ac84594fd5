"""Sites, live side (issue 12 item 1): `drive --site DIR --floor F` refuses what it cannot drive
on with one line before any terminal is needed. Regression tests:
tests/reliability/test_reliability_sites_live.py.

1. no such site · 2. --site without a floor · 3. a file given as the site · 4. a folder that is
not a site · 5. the floor map is not an occupancy grid (damaged map.npz) · 6. the floor map is
empty (nothing known) · 7. a lidar-less config · 8. a map_server YAML without its image
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from benchmarks.reliability.campaign import Case, Workspace

_lock = threading.Lock()


def make_site(root: Path, floor_files: dict[str, bytes] | None = None) -> Path:
    """A site folder with floor 0 holding `floor_files` (name → content)."""
    (root / "floors" / "0").mkdir(parents=True, exist_ok=True)
    (root / "site.toml").write_text('name = "campaign"\nschema = 1\n')
    for name, data in (floor_files or {}).items():
        (root / "floors" / "0" / name).write_bytes(data)
    return root


def empty_grid_npz(path: Path) -> None:
    """A well-formed map.npz whose grid knows no cell."""
    np.savez(path, format=np.array("wifi-survey occupancy grid"), version=np.array(1),
             resolution=np.array(0.05), origin=np.array([0.0, 0.0]),
             settings=np.array([0.9, -0.4, -2.0, 3.5, 4.0, 0.1]), log=np.zeros((10, 10), np.float32),
             hit_sum=np.zeros((10, 10, 2), np.float32), hit_n=np.zeros((10, 10), np.float32))


def cases(ws: Workspace) -> list[Case]:
    base = ws.path("sites_live")
    with _lock:
        plain = make_site(base / "plain")
        damaged = make_site(base / "damaged", {"map.npz": b"PK\x03\x04 not a zip"})
        empty = make_site(base / "empty")
        if not (empty / "floors/0/map.npz").exists():
            empty_grid_npz(empty / "floors/0/map.npz")
        noimage = make_site(base / "noimage", {"map.yaml": b"image: map.pgm\nresolution: 0.05\n"
                                                            b"origin: [0, 0, 0]\n"})
        (base / "afile").write_text("not a site\n")
        (base / "notasite").mkdir(exist_ok=True)
        nolidar = base / "nolidar.toml"
        nolidar.write_text('[lidar]\nbackend = "none"\n')
    drive = ["drive", "--sim", "--keyboard-only"]
    return [
        Case("sites_live_1_no_site", [*drive, "--site", str(base / "nope"), "--floor", "0"]),
        Case("sites_live_2_no_floor", [*drive, "--site", str(plain)]),
        Case("sites_live_3_file", [*drive, "--site", str(base / "afile"), "--floor", "0"]),
        Case("sites_live_4_not_a_site", [*drive, "--site", str(base / "notasite"), "--floor", "0"]),
        Case("sites_live_5_damaged_map", [*drive, "--site", str(damaged), "--floor", "0"]),
        Case("sites_live_6_empty_map", [*drive, "--site", str(empty), "--floor", "0"]),
        Case("sites_live_7_no_lidar",
             ["--config", str(nolidar), *drive, "--site", str(plain), "--floor", "0"]),
        Case("sites_live_8_yaml_without_image", [*drive, "--site", str(noimage), "--floor", "0"]),
    ]
