"""TUM files, the refined-trajectory sidecar, ATE, and ROS map_server maps on disk."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from pipeline.errors import BagError, InputError
from pipeline.grid import GridSpec
from pipeline.slam import tum
from pipeline.slam.ate import align_se2, ate
from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED, PIX_UNKNOWN, read_map, write_map, write_png
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.trajectory import Trajectory

T0 = 1_707_935_831_600_100_123


def _traj(n: int = 50, source: str = "slam") -> Trajectory:
    t = np.arange(n)
    return Trajectory(
        T0 + t * 100_000_000, 0.1 * t, np.sin(0.1 * t), np.linspace(-3.0, 3.0, n), "map", source
    )


def test_tum_roundtrip_keeps_ns_stamps_and_yaw(tmp_path):
    traj = _traj()
    path = tum.write_tum(tmp_path / "t.tum", traj, header="two\nlines")
    text = path.read_text()
    assert text.startswith("# two\n# lines\n# timestamp tx ty tz qx qy qz qw\n")
    first = text.splitlines()[3].split()
    assert first[0] == "1707935831.600100123" and len(first) == 8
    back = tum.read_tum(path)
    np.testing.assert_array_equal(back.stamps, traj.stamps)
    np.testing.assert_allclose(back.x, traj.x, atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back.yaw - traj.yaw))), 0, atol=1e-8)
    assert back.source == "tum:t.tum"


def test_tum_accepts_foreign_files_and_rejects_garbage():
    # evo/ORB-SLAM style: float stamps, comments, a full 3-D quaternion (yaw 90° about z).
    q = math.sqrt(0.5)
    traj = tum.parse_tum(f"# x\n1.5 1 2 0.3 0 0 {q} {q}\n\n2.5 1 3 0.3 0 0 {q} {q}\n")
    np.testing.assert_array_equal(traj.stamps, [1_500_000_000, 2_500_000_000])
    np.testing.assert_allclose(traj.yaw, [math.pi / 2] * 2)
    with pytest.raises(InputError, match="line 1: expected 8"):
        tum.parse_tum("1 2 3\n")
    with pytest.raises(InputError, match="not a number"):
        tum.parse_tum("1 a 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="no poses"):
        tum.parse_tum("# only a comment\n")


def test_sidecar_save_and_load(tmp_path):
    traj = Trajectory(_traj().stamps, _traj().x, _traj().y, _traj().yaw, "map", "slam", ("odometry: /odom",))
    tum_path, json_path = tum.save_refined(
        tmp_path / "bag", traj, {"loop_closures": 3, "ate": {"rmse": np.float64(0.1)}}
    )
    meta = json.loads(json_path.read_text())
    assert meta["source"] == "slam" and meta["poses"] == 50 and meta["loop_closures"] == 3
    assert meta["ate"]["rmse"] == 0.1 and meta["notes"] == ["odometry: /odom"]
    back = tum.load_refined(tmp_path / "bag")
    assert back.source == "slam" and back.notes == ("odometry: /odom",)
    np.testing.assert_array_equal(back.stamps, traj.stamps)
    assert tum_path.name == tum.SIDECAR_TUM
    with pytest.raises(BagError, match="no refined trajectory"):
        tum.load_refined(tmp_path)


def test_sidecar_is_the_first_auto_pose_source(tmp_path):
    from pipeline import bagread
    from tests.pipeline.bagfactory import make_survey, write_bag

    bag_dir = write_bag(tmp_path / "bag", make_survey())
    with bagread.open_bag(bag_dir) as bag:
        assert bagread.read_trajectory(bag, "auto").source != "slam"
    traj = _traj(20)
    tum.save_refined(bag_dir, traj, {})
    with bagread.open_bag(bag_dir) as bag:  # extra files in the bag dir do not disturb the reader
        got = bagread.read_trajectory(bag, "auto")
        assert bag.info.message_count > 0
    assert got.source == "slam" and len(got) == 20
    assert "slam" in bagread.pose_source_names()


def test_ate_exact_offsets_and_alignment():
    truth = _traj(100)
    shifted = Trajectory(truth.stamps, truth.x + 0.03, truth.y - 0.04, truth.yaw, "map", "est")
    r = ate(shifted, truth)
    assert r.rmse == pytest.approx(0.05) and r.max == pytest.approx(0.05) and r.pairs == 100
    assert ate(shifted, truth, "se2").rmse == pytest.approx(0.0, abs=1e-9)
    # A rotated and translated copy aligns back exactly; unaligned it is far off.
    c, s = math.cos(0.3), math.sin(0.3)
    rx, ry = c * truth.x - s * truth.y + 1.0, s * truth.x + c * truth.y - 2.0
    rot = Trajectory(truth.stamps, rx, ry, truth.yaw + 0.3, "map", "est")
    assert ate(rot, truth).rmse > 1.0
    assert ate(rot, truth, "se2").rmse == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(
        align_se2(np.column_stack([rx, ry]), truth.xy), [-(c - 2 * s), s + 2 * c, -0.3], atol=1e-9
    )


def test_ate_time_association_and_errors():
    t = np.arange(10)
    truth = Trajectory(T0 + t * 100_000_000, 0.1 * t, np.zeros(10), np.zeros(10), "map", "truth")
    est = Trajectory(truth.stamps + 50_000_000, truth.x, truth.y, truth.yaw, "map", "est")  # 0.05 s late
    r = ate(est, truth)
    assert r.pairs == 9  # the last one is past the ground truth
    assert r.rmse == pytest.approx(0.05) and r.max == pytest.approx(0.05)  # half a 0.1 m step
    late = Trajectory(truth.stamps + 10**12, truth.x, truth.y, truth.yaw, "map", "est")
    with pytest.raises(InputError, match="overlaps"):
        ate(late, truth)
    with pytest.raises(InputError, match="alignment"):
        ate(est, truth, "sim3")


def test_map_server_pgm_yaml_roundtrip_and_pil_reads_it(tmp_path):
    prob = np.full((3, 4), 0.5)
    prob[0, 0] = 0.9  # occupied, lower-left cell
    prob[2, 3] = 0.1  # free, top-right cell
    spec = GridSpec(-1.0, 2.0, 0.05, 4, 3)
    pgm, yml = write_map(tmp_path / "maps", spec, prob)
    text = yml.read_text()
    for line in (
        "image: map.pgm",
        "mode: trinary",
        "resolution: 0.05",
        "origin: [-1.000000, 2.000000, 0.0]",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.25",
    ):
        assert line in text
    raw = pgm.read_bytes()
    assert raw.startswith(b"P5\n4 3\n255\n") and len(raw) == len(b"P5\n4 3\n255\n") + 12
    img = np.asarray(Image.open(pgm))  # another reader: the image's first row is the map's top
    assert img.shape == (3, 4)
    assert img[2, 0] == PIX_OCCUPIED and img[0, 3] == PIX_FREE and img[1, 1] == PIX_UNKNOWN
    spec2, pixels = read_map(yml)
    assert spec2 == spec
    assert pixels[0, 0] == PIX_OCCUPIED and pixels[2, 3] == PIX_FREE


def test_png_of_a_grid(tmp_path):
    grid = OccupancyGrid(0.05)
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    hits = np.column_stack([2 * np.cos(angles), 2 * np.sin(angles)])
    grid.insert(np.zeros(2), hits)
    spec, logodds = grid.cropped(margin_m=0.2)
    assert spec.nx * spec.cell == pytest.approx(4.45, abs=0.11)
    path = write_png(
        tmp_path / "m.png", spec, 1 / (1 + np.exp(-logodds)), {"path": np.array([[0, 0], [1, 1]])}
    )
    img = np.asarray(Image.open(path))
    assert img.ndim == 3 and img.shape[0] > 100


def test_png_is_framed_on_the_map_not_on_a_path_that_leaves_it(tmp_path):
    spec = GridSpec(0.0, 0.0, 0.05, 200, 100)  # 10 m × 5 m, all free
    prob = np.full((100, 200), 0.1)
    inside = {"refined": np.array([[1.0, 1.0], [9.0, 4.0]])}
    drifting = {**inside, "odometry": np.array([[1.0, 1.0], [30.0, -20.0]])}  # metres off the map
    counts = []
    for name, lines in (("in", inside), ("off", drifting)):
        img = np.asarray(Image.open(write_png(tmp_path / f"{name}.png", spec, prob, lines)).convert("L"))
        counts.append(int((img == PIX_FREE).sum()))  # the map's free cells
    img_in = np.asarray(Image.open(tmp_path / "in.png").convert("L"))
    assert counts[0] / img_in.size > 0.6  # the map fills the picture
    # The path off the map changes a line and the legend, not the framing.
    assert abs(counts[1] - counts[0]) < 0.05 * counts[0], counts
