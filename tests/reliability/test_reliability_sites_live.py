"""Regression tests of the live-sites campaign cases (benchmarks/reliability/campaign_cases/sites_live.py).

`drive --site DIR --floor F` refuses, with one line and exit 2 and before it needs a terminal,
every site it cannot drive on. Before `--site` existed all of these were "unrecognized
arguments"; case 5 (a damaged map.npz) was an internal error (BadZipFile) in the first version.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.reliability.campaign_cases.sites_live import empty_grid_npz, make_site
from tests.reliability.test_reliability_floors import one_line

DRIVE = ["drive", "--sim", "--keyboard-only"]


def test_1_no_such_site(tmp_path: Path, capsys) -> None:
    line = one_line([*DRIVE, "--site", str(tmp_path / "nope"), "--floor", "0"], capsys)
    assert f"no site at {tmp_path / 'nope'}" in line and "site init" in line


def test_2_site_needs_a_floor(tmp_path: Path, capsys) -> None:
    line = one_line([*DRIVE, "--site", str(make_site(tmp_path / "s"))], capsys)
    assert line.endswith("--site needs the floor: give --floor F (or set [survey] floor)")


def test_3_4_not_a_site(tmp_path: Path, capsys) -> None:
    (tmp_path / "afile").write_text("x\n")
    assert "no site at" in one_line([*DRIVE, "--site", str(tmp_path / "afile"), "--floor", "0"], capsys)
    (tmp_path / "d").mkdir()
    line = one_line([*DRIVE, "--site", str(tmp_path / "d"), "--floor", "0"], capsys)
    assert "is not a site: no site.toml" in line


def test_5_damaged_floor_map(tmp_path: Path, capsys) -> None:
    site = make_site(tmp_path / "s", {"map.npz": b"PK\x03\x04 not a zip"})
    line = one_line([*DRIVE, "--site", str(site), "--floor", "0"], capsys)
    assert "map.npz: cannot read the floor map" in line
    assert (site / "floors/0/map.npz").read_bytes() == b"PK\x03\x04 not a zip"  # left as it was


def test_6_empty_floor_map(tmp_path: Path, capsys) -> None:
    site = make_site(tmp_path / "s")
    empty_grid_npz(site / "floors/0/map.npz")
    line = one_line([*DRIVE, "--site", str(site), "--floor", "0"], capsys)
    assert line.endswith("the site's floor map is empty: nothing to localize in")


def test_7_no_lidar(tmp_path: Path, capsys) -> None:
    config = tmp_path / "c.toml"
    config.write_text('[lidar]\nbackend = "none"\n')
    line = one_line(["--config", str(config), *DRIVE, "--site", str(make_site(tmp_path / "s")),
                     "--floor", "0"], capsys)
    assert "--site needs the lidar pose estimator (config [lidar] backend is 'none')" in line


def test_8_map_yaml_without_its_image(tmp_path: Path, capsys) -> None:
    site = make_site(tmp_path / "s", {"map.yaml": b"image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"})
    line = one_line([*DRIVE, "--site", str(site), "--floor", "0"], capsys)
    assert "map.yaml: cannot read its image" in line


@pytest.mark.parametrize("floor", ["abc", "2.5"])
def test_site_with_a_bad_floor(tmp_path: Path, capsys, floor: str) -> None:
    line = one_line([*DRIVE, "--site", str(make_site(tmp_path / "s")), "--floor", floor], capsys)
    assert f"--floor: {floor!r} is not a floor number" in line
