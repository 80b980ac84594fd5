"""`wifi-survey simulate`: summary, JSON, refusing to overwrite, bad world/config → exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from tui.cli import main


def test_simulate_json_summary_and_bag(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bag"
    assert main(["simulate", "--duration", "6", "--seed", "3", "--out", str(out), "--storage", "mcap",
                 "--scan-period", "0.5", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["seed"] == 3 and summary["storage"] == "mcap" and summary["duration_s"] == 6.0
    assert 11 <= summary["scans"] <= 13  # a scan every 0.5 s
    assert summary["distinct_bssids"] > 5 and summary["speedup"] > 1
    keys = {"drift_final_m", "drift_max_m", "coverage_pct", "path_coverage_pct", "bag_bytes", "wall_s"}
    assert keys <= set(summary)
    assert (out / "bag.mcap").exists()
    with Reader(out) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == summary["messages"] and counts["/wifi/scan"] == summary["scans"]


def test_simulate_text_summary(tmp_path: Path, capsys) -> None:
    assert main(["simulate", "--duration", "3", "--out", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    for key in ("WiFi scans", "distinct BSSIDs", "distance driven", "coverage", "pose vs truth",
                "wall time", "real time", "sqlite3"):
        assert key in text


def test_existing_output_is_an_input_error(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bag"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["simulate", "--duration", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and len(err.strip().splitlines()) == 1
    assert [p.name for p in out.iterdir()] == ["keep.txt"]  # nothing overwritten


def test_bad_world_and_bad_options_exit_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "w.toml"
    bad.write_text("name = 3\n[[wall]\n")
    assert main(["simulate", "--duration", "1", "--out", str(tmp_path / "a"), "--world", str(bad)]) == 2
    missing = str(tmp_path / "no")
    assert main(["simulate", "--duration", "1", "--out", str(tmp_path / "b"), "--world", missing]) == 2
    with pytest.raises(SystemExit) as exc:  # argparse's own usage error (tui.options), one line, exit 2
        main(["simulate", "--duration", "0", "--out", str(tmp_path / "c")])
    assert exc.value.code == 2
    cfg = tmp_path / "c.toml"
    cfg.write_text("[survey]\nstorage = 5\n")
    assert main(["--config", str(cfg), "simulate", "--duration", "1", "--out", str(tmp_path / "d")]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 4 and all(ln.startswith("wifi-survey simulate: error:") for ln in lines)
    assert not any((tmp_path / n).exists() for n in "abcd")


def test_config_file_is_honoured(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[survey]\nstorage = \"mcap\"\nsurvey_speed = 0.1\n[sim]\nseed = 7\n")
    out = tmp_path / "bag"
    assert main(["--config", str(cfg), "simulate", "--duration", "4", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["storage"] == "mcap" and summary["seed"] == 7
    assert summary["distance_m"] < 4 * 0.1 + 0.05


@pytest.mark.slow  # a subprocess survey: ~10 s on an idle machine, much more under load
def test_sigterm_mid_survey_closes_the_bag(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "bag"
    cmd = [sys.executable, "-m", "tui.cli", "simulate", "--duration", "300", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=Path(__file__).resolve().parents[2], stderr=subprocess.PIPE, text=True)
    wal = out / "bag.db3-wal"
    deadline = time.monotonic() + 60
    while not (wal.exists() and wal.stat().st_size > 1_000_000) and time.monotonic() < deadline:
        time.sleep(0.05)  # until the survey is well under way
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert (out / "metadata.yaml").exists()  # closed cleanly, no recover needed
    with Reader(out) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/odom"] > 0 and counts["/survey/event"] == 2  # start and stop


@pytest.mark.slow  # real time: the real drivers against emulated hardware on ptys
def test_robot_emulated_survey(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bag"
    assert main(["simulate", "--robot-emulated", "--duration", "5", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["last_frame_is_stop"] and summary["scans"] >= 3 and summary["lidar_scans"] > 20
    assert summary["messages"]["/odom"] > 80 and summary["messages"]["/wifi/scan"] == summary["scans"]


def test_simulate_floor_label_reaches_the_export(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    assert main(["simulate", "--duration", "4", "--out", str(bag), "--floor", "-1", "--building", "B7",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["floor"], summary["building"]) == (-1, "B7")
    assert summary["messages"]["/survey/event"] == 3  # start, floor, stop
    assert main(["export", str(bag), "-o", str(tmp_path / "x" / "fp.csv")]) == 0
    text = capsys.readouterr().out
    rows = (tmp_path / "x" / "fp.rows.csv").read_text().splitlines()
    header = rows[0].split(",")
    floor_col, building_col = header.index("floor"), header.index("building")
    assert {(r.split(",")[floor_col], r.split(",")[building_col]) for r in rows[1:]} == {("-1", "B7")}
    assert f"floors: building B7: floor -1: {len(rows) - 1} rows" in text


@pytest.mark.parametrize(("argv", "message"), [
    (["--floor", "abc"], "--floor: 'abc' is not a floor number (an integer from -99 to 999)"),
    (["--floor", "1e9"], "--floor: '1e9' is not a floor number"),
    (["--floor", "2.5"], "--floor: '2.5' is not a floor number"),
    (["--building", "A"], "--building needs --floor"),
    (["--floor", "1", "--building", "a\tb"], "--building: 'a\\tb' is not a building label"),
])
def test_bad_floor_options_exit_2_before_anything_runs(argv: list[str], message: str, tmp_path: Path,
                                                       capsys) -> None:
    out = tmp_path / "bag"
    assert main(["simulate", "--duration", "1", "--out", str(out), *argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wifi-survey simulate: error: ") and message in lines[0]
    assert not out.exists()


def test_config_floor_and_drive_floor_options(tmp_path: Path, capsys) -> None:
    from tui.commands.drive import config_for

    cfg = tmp_path / "c.toml"
    cfg.write_text('[survey]\nfloor = 4\nbuilding = "Lib"\n')
    base = {"config": str(cfg), "sim": True, "robot": False, "seed": None, "bag_dir": None,
            "keyboard_only": False, "epochs": None, "colors": "auto"}
    import argparse

    def survey(**options: object) -> tuple:
        s = config_for(argparse.Namespace(**{**base, "floor": None, "building": None, **options})).survey
        return s.floor, s.building

    assert survey() == (4, "Lib")
    assert survey(floor="5") == (5, "Lib")  # another floor of the same building
    assert survey(building="Annex") == (4, "Annex")
    cfg.write_text('[survey]\nfloor = "two"\n')
    assert main(["--config", str(cfg), "simulate", "--duration", "1", "--out", str(tmp_path / "b")]) == 2
    assert '[survey] floor = "two": expected an integer in [-99, 999]' in capsys.readouterr().err
    cfg.write_text('[survey]\nbuilding = "A"\n')
    assert main(["--config", str(cfg), "drive"]) == 2
    assert "c.toml: [survey] building needs [survey] floor" in capsys.readouterr().err
