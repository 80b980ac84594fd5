"""Regression tests of the pose-source campaign cases (benchmarks/reliability/campaign_cases/
pose_sources.py) not already in tests/pipeline/test_posefusion.py: 5–10 and 13."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.pipeline import robotbag as rb
from tui.cli import main


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("pose_sources")
    amcl = rb.synthetic_robot_bag(d / "amcl", duration_s=16.0)[0]
    alone = rb.synthetic_robot_bag(d / "alone", duration_s=16.0, with_tf=False, with_odom_topic=False)[0]
    shifted = rb.synthetic_robot_bag(d / "shifted", duration_s=16.0, fix_shift_s=3600.0)[0]
    return {"amcl": amcl, "alone": alone, "shifted": shifted}


@pytest.mark.parametrize(("bag", "source", "text"), [
    ("alone", "fused", "no odometry to fuse with (tf-odom: /tf has no chain odom->...->base_link"),  # 5
    ("amcl", "fused:/odom", "topic:/odom is in odom, not a map frame: nothing to fuse with odometry"),  # 6
    ("amcl", "fused:/nope", "no /nope"),  # 7
    ("amcl", "fused:/wifi/scan", "/wifi/scan is wifi_survey_msgs/msg/WifiScan, not a pose type"),  # 8
    ("amcl", "fused:", "pose source 'fused:' names no topic (e.g. fused:/amcl_pose)"),  # 9
    ("amcl", "topic:", "pose source 'topic:' names no topic (e.g. topic:/amcl_pose)"),
    ("shifted", "fused", "topic:/amcl_pose: 0 of its 8 poses fall inside the odometry's time"),  # 10
])
def test_fused_source_errors_are_one_line(bags: dict[str, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str], bag: str, source: str,
                                          text: str) -> None:
    code = main(["export", str(bags[bag]), "-o", str(tmp_path / "fp.csv"), "--pose-source", source])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and text in err[0], err
    assert not (tmp_path / "fp.csv").exists()


def test_json_says_which_pose_source_and_why(bags: dict[str, Path], tmp_path: Path,  # 13
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(bags["amcl"]), "-o", str(tmp_path / "fp.csv"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert re.fullmatch(r"fused\(topic:/amcl_pose, tf-odom\) \(25 Hz in map\): topic:/amcl_pose is a sparse "
                        r"map pose \(0\.5\d? Hz\), fused with the dense odometry tf-odom \(25 Hz\)",
                        s["pose_source_choice"]), s["pose_source_choice"]
    on_disk = json.loads((tmp_path / "fp.survey.json").read_text())
    assert on_disk["pose_source_choice"] == s["pose_source_choice"]
