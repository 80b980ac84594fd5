"""The site folder API (pipeline/site.py): layout, floor maps round trip and extension, sessions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline import site as sitemod
from pipeline.errors import InputError
from pipeline.slam.global_match import GlobalMatcher
from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED, read_map
from pipeline.slam.occupancy import OccupancyGrid
from pipeline.slam.synthetic import office_room, raycast
from tests.pipeline.bagfactory import make_survey, write_bag


def _room(y_hi: float = 10.0) -> np.ndarray:
    """The synthetic office room, its far wall at `y_hi` (a longer room: more of it to map)."""
    segs = office_room()
    far = np.isclose(segs[:, 1], 10.0) & np.isclose(segs[:, 3], 10.0)
    segs = segs.copy()
    segs[segs[:, 3] == 10.0, 3] = y_hi
    segs[segs[:, 1] == 10.0, 1] = y_hi
    assert far.sum() == 1
    return segs


def _scan(segs: np.ndarray, pose: np.ndarray, beams: int = 1440, noise: float = 0.0) -> np.ndarray:
    """(n, 2) scan points in the robot frame."""
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    r = raycast(segs, pose, angles)
    r = r + np.random.default_rng(3).normal(0.0, noise, beams)
    ok = np.isfinite(r)
    return np.column_stack([r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])])


def _room_grid(y_hi: float = 10.0) -> OccupancyGrid:
    """A 4 cm grid of the room, scanned from a few places along it."""
    segs = _room(y_hi)
    grid = OccupancyGrid(0.04, free_margin=0.08)
    for y in np.arange(1.0, y_hi - 0.5, 1.5):
        pose = np.array([3.2, y, 0.3])
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pts = _scan(segs, pose) @ np.array([[c, s], [-s, c]]) + pose[:2]
        grid.insert(pose[:2], pts)
    return grid


def test_create_open_and_layout(tmp_path):
    sitemod.create_site(tmp_path / "hq", name="Head office")
    lines = (tmp_path / "hq" / "site.toml").read_text().splitlines()
    assert lines[1:3] == ['name = "Head office"', "schema = 1"]
    again = sitemod.open_site(tmp_path / "hq")
    assert (again.name, again.schema) == ("Head office", 1) and again.floors() == []
    fp = again.floor_paths(-1)
    assert fp.root == tmp_path / "hq" / "floors" / "-1"
    assert (fp.map_yaml.name, fp.map_pgm.name, fp.map_npz.name) == ("map.yaml", "map.pgm", "map.npz")
    assert (fp.sessions.name, fp.exports.name, fp.models.name) == ("sessions", "exports", "models")
    assert not fp.has_map()


@pytest.mark.parametrize("setup, message", [
    (lambda d: None, "no site at"),
    (lambda d: d.mkdir(), "not a site: no site.toml"),
    (lambda d: (d.mkdir(), (d / "site.toml").write_text("name = [")), "not a readable site file"),
    (lambda d: (d.mkdir(), (d / "site.toml").write_text('name = "x"\nschema = 9\n')), "newer than"),
    (lambda d: (d.mkdir(), (d / "site.toml").write_text('name = "x"\n')), "no integer 'schema'"),
    (lambda d: (d.mkdir(), (d / "site.toml").write_bytes(b"\xff\xfe")), "not a readable site file"),
])
def test_bad_site_folders_are_one_line_errors(tmp_path, setup, message):
    d = tmp_path / "s"
    setup(d)
    with pytest.raises(InputError, match=message) as info:
        sitemod.open_site(d)
    assert "\n" not in str(info.value)


def test_create_refuses_existing_content_and_bad_floors(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="non-empty directory"):
        sitemod.create_site(tmp_path / "busy")
    site = sitemod.create_site(tmp_path / "s")
    with pytest.raises(InputError, match="a site already"):
        sitemod.create_site(tmp_path / "s")
    (site.root / "floors" / "attic").mkdir()
    with pytest.raises(InputError, match="is not a floor"):
        site.floors()
    for bad in ("2", 1.5, True):
        with pytest.raises(InputError, match="integer level"):
            site.floor_paths(bad)
    with pytest.raises(InputError, match=r"not a building level \(-99 … 999\)"):
        site.floor_paths(1000)


def test_floor_map_round_trip_is_exact_and_readable_by_map_server_tools(tmp_path):
    site = sitemod.create_site(tmp_path / "s")
    grid = _room_grid()
    sitemod.save_floor_map(site, 2, grid, {"a": np.array([[1.0, 1.0], [3.5, 3.0]])})
    assert site.floors() == [2] and site.floor_paths(2).has_map()
    back = sitemod.load_floor_grid(site, 2)
    # Cropped to the observed cells, every cell's evidence identical (same cell boundaries).
    cx, cy = round((back.x0 - grid.x0) / 0.04), round((back.y0 - grid.y0) / 0.04)
    assert abs(back.x0 - (grid.x0 + cx * 0.04)) < 1e-9
    window = grid.log[cy:cy + back.ny, cx:cx + back.nx]
    np.testing.assert_array_equal(back.log, window)
    assert int(grid.known().sum()) == int(back.known().sum())
    np.testing.assert_array_equal(back.hit_offsets(), grid.hit_offsets()[cy:cy + back.ny, cx:cx + back.nx])
    assert (back.l_occ, back.l_free, back.free_margin) == (grid.l_occ, grid.l_free, grid.free_margin)
    spec, pixels = read_map(site.floor_paths(2).map_yaml)
    assert spec.cell == pytest.approx(0.04) and (spec.nx, spec.ny) == (back.nx, back.ny)
    assert np.array_equal(pixels == PIX_OCCUPIED, back.occupied())
    assert (pixels == PIX_FREE).sum() > 5000
    assert site.floor_paths(2).map_png.stat().st_size > 5000


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 not a zip", b"\x93NUMPY garbage"])
def test_damaged_floor_map_is_one_line(tmp_path, content):
    site = sitemod.create_site(tmp_path / "s")
    fp = site.floor_paths(0)
    fp.root.mkdir(parents=True)
    fp.map_npz.write_bytes(content)
    with pytest.raises(InputError, match=r"cannot read the floor map|not a wifi-survey occupancy grid"):
        sitemod.load_floor_grid(site, 0)
    np.savez(fp.map_npz, log=np.zeros((2, 2)))  # an npz, but not ours
    with pytest.raises(InputError, match="not a wifi-survey occupancy grid"):
        sitemod.load_floor_grid(site, 0)


def test_floor_map_localizes_a_scan(tmp_path):
    site = sitemod.create_site(tmp_path / "s")
    sitemod.save_floor_map(site, 0, _room_grid())
    truth = np.array([2.2, 6.7, np.radians(130.0)])
    body = _scan(_room(), truth, noise=0.005)
    loc = GlobalMatcher(sitemod.load_scan_map(site, 0)).match(body)
    assert loc.ok, loc.status
    assert np.hypot(*(loc.pose[:2] - truth[:2])) < 0.03
    assert sitemod.load_scan_map(site, 5) is None


def test_extend_adds_only_new_cells(tmp_path):
    base = _room_grid(10.0)
    known_before = base.log.copy(), base.x0, base.y0
    bigger = _room_grid(13.0)  # the same room, longer: 3 m of it new
    ext = sitemod.extend_grid(base, bigger)
    assert ext.cells_before == int((known_before[0] != 0).sum()) and ext.cells_added > 1000
    # What the site knew is untouched (at the same world cells).
    cx, cy = round((known_before[1] - base.x0) / 0.04), round((known_before[2] - base.y0) / 0.04)
    old = known_before[0]
    window = base.log[cy:cy + old.shape[0], cx:cx + old.shape[1]]
    np.testing.assert_array_equal(window[old != 0], old[old != 0])
    assert int(base.known().sum()) == ext.cells_before + ext.cells_added
    with pytest.raises(InputError, match=r"0\.05 m map"):
        sitemod.extend_grid(base, OccupancyGrid(0.05))


def test_register_copies_a_bag_and_lists_it(tmp_path):
    site = sitemod.create_site(tmp_path / "s")
    bag = tmp_path / "run1"
    write_bag(bag, make_survey())
    before = sorted((p.name, p.stat().st_size) for p in bag.iterdir())
    s = sitemod.register_session(site, 0, bag, record={"localization": {"method": "first map"}})
    assert sorted((p.name, p.stat().st_size) for p in bag.iterdir()) == before  # the original stays
    assert s.path == site.floor_paths(0).sessions / "run1" and s.name == "run1"
    listed = site.sessions(0)
    assert [x.name for x in listed] == ["run1"] and listed[0].record["localization"]["method"] == "first map"
    assert json.loads((s.path / sitemod.SESSION_FILE).read_text())["floor"] == 0
    summary = sitemod.session_summary(listed[0])
    assert summary["wifi_scans"] > 0 and summary["pose_source"] is None
    with pytest.raises(InputError, match="has a session 'run1' already"):
        sitemod.register_session(site, 0, bag)
    with pytest.raises(InputError, match="session name"):
        sitemod.register_session(site, 0, bag, name="../x")
    with pytest.raises(InputError, match="inside the site already"):
        sitemod.register_session(site, 0, s.path, name="again")
    with pytest.raises(InputError, match="rosbag2 directory"):
        sitemod.register_session(site, 0, tmp_path / "missing")
    moved = sitemod.register_session(site, 1, bag, name="run1b", move=True)
    assert not bag.exists() and moved.path.is_dir() and moved.record["moved"] is True
    assert site.floors() == [0, 1] and site.floor_trajectories(0) == {}
