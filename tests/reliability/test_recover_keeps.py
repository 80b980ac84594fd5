"""Issue 11, item 3: `recover` checks in full and repairs only real damage, keeping what was right.

Healthy bags of every kind we have (ROS 2 recorded: Foxy-era v4 sqlite3 in WAL mode and MCAP,
Humble-era v5, v7 MCAP written by libmcap; a Jazzy-style v9 MCAP; ours) stay byte-identical even
with --force. Damaged ones keep their metadata version, ROS distribution and SQLite journal
mode. MCAPs with random 4-byte overwrites give what could be saved, or one line: never an
internal error.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML

from benchmarks.reliability import damaged_bags
from robot.core.recovery import recover_bag
from tests.shared_data import BAGS
from tui.cli import main

SHARED = ["rosbag2_talker_sqlite3", "rosbag2_talker_mcap", "rosbag2_cdr_test_mcap",
          "rosbag2_cdr_test_sqlite3", "mumble_straight_scan_imu"]


def tree(bag: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


def metadata(bag: Path) -> dict:
    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def read_all(bag: Path) -> int:
    with Reader(bag) as reader:
        return sum(1 for _ in reader.messages())


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("made")
    return {"jazzy": damaged_bags.jazzy_mcap_survey(d / "jazzy"),
            "ours": damaged_bags.clean_survey(d / "ours"),
            "killed": damaged_bags.killed_sqlite_survey(d / "killed")}


def shared(name: str, into: Path) -> Path:
    if not (BAGS / name).exists():
        pytest.skip("shared ROS 2 bags not available")
    return shutil.copytree(BAGS / name, into / name)


@pytest.mark.parametrize("name", [*SHARED, "jazzy", "ours"])
def test_a_healthy_bag_is_reported_healthy_and_left_byte_identical(made, tmp_path: Path, capsys,
                                                                    name: str) -> None:
    bag = shutil.copytree(made[name], tmp_path / name) if name in made else shared(name, tmp_path)
    before = tree(bag)
    assert main(["recover", "--force", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "healthy" in out and "torn" not in out and "damage" not in out, out
    assert tree(bag) == before


def test_jazzy_metadata_is_checked_as_jazzy(made) -> None:
    meta = metadata(made["jazzy"])
    assert (meta["version"], meta["ros_distro"]) == (9, "jazzy")
    report = recover_bag(made["jazzy"])
    assert (report.action, report.version, report.ros_distro) == ("intact", 9, "jazzy")
    assert report.message_count == 2336 and not report.damage


@pytest.mark.parametrize("keep_metadata", [True, False])
def test_a_crashed_jazzy_mcap_is_recovered_as_version_9(made, tmp_path: Path, keep_metadata: bool) -> None:
    bag = shutil.copytree(made["jazzy"], tmp_path / "jazzy")
    mcap = next(bag.glob("*.mcap"))
    damaged_bags.truncate(mcap, mcap.stat().st_size * 2 // 3)
    if not keep_metadata:
        (bag / "metadata.yaml").unlink()
    report = recover_bag(bag)
    assert report.action == "rebuilt" and any("no summary and footer" in d for d in report.damage)
    meta = metadata(bag)
    assert meta["version"] == 9  # from metadata.yaml, or after a real crash from the QoS' v9 form
    if keep_metadata:
        assert meta["ros_distro"] == "jazzy"
    assert isinstance(meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"], list)
    assert read_all(bag) == report.message_count == meta["message_count"] > 1000
    assert (bag / f"{mcap.name}.crashed").exists()


def test_foxy_sqlite_keeps_its_wal_journal_mode_and_database(tmp_path: Path) -> None:
    """The Foxy-era talker bag's database is in WAL mode: losing metadata.yaml rewrites only that."""
    bag = shared("rosbag2_talker_sqlite3", tmp_path)
    db = bag / "talker.db3"
    original = db.read_bytes()
    assert original[18:20] == b"\x02\x02"  # WAL mode in the file header
    (bag / "metadata.yaml").unlink()
    report = recover_bag(bag)
    assert report.action == "rebuilt" and report.damage == ("metadata.yaml is missing",)
    assert db.read_bytes() == original  # journal mode, schema, no metadata row added
    meta = metadata(bag)
    assert (meta["version"], meta["ros_distro"], meta["message_count"]) == (8, "rolling", 20)
    assert read_all(bag) == 20


def test_foxy_v4_metadata_rewritten_in_version_4(tmp_path: Path) -> None:
    """A wrong count in a v4 metadata.yaml is repaired in v4's own fields."""
    bag = shared("rosbag2_talker_mcap", tmp_path)
    mcap_before = (bag / "talker.mcap").read_bytes()
    text = (bag / "metadata.yaml").read_text().replace("message_count: 20", "message_count: 17")
    (bag / "metadata.yaml").write_text(text)
    report = recover_bag(bag)
    assert report.action == "rebuilt" and "17" in report.damage[0]
    meta = metadata(bag)
    assert meta["version"] == 4 and meta["message_count"] == 20
    assert not {"files", "custom_data", "ros_distro"} & set(meta)  # fields v4 does not have
    assert (bag / "talker.mcap").read_bytes() == mcap_before
    assert read_all(bag) == 20  # the storage's QoS now: rosbags yields every message


def test_our_killed_bag_is_merged_and_closed_like_the_recorder_would(made, tmp_path: Path) -> None:
    bag = shutil.copytree(made["killed"], tmp_path / "killed")
    report = recover_bag(bag)
    assert report.action == "rebuilt" and report.message_count == 2336
    assert "1220 of 2336 messages were only in bag.db3-wal" in report.damage[0]
    assert sorted(p.name for p in bag.iterdir()) == ["bag.db3", "metadata.yaml"]
    assert (bag / "bag.db3").read_bytes()[18:20] == b"\x01\x01"  # back to the rollback journal
    assert read_all(bag) == 2336
    assert recover_bag(bag).action == "intact"


def overwritten(source: Path, into: Path, count: int, seed: int) -> Path:
    bag = shutil.copytree(source, into)
    damaged_bags.overwrite_random(next(bag.glob("*.mcap")), count, seed)
    return bag


def overwrite_sweep(made, tmp_path: Path, capsys, source: str, seeds: range,
                    counts: tuple[int, ...]) -> set[str]:
    """recover on copies with `count` random 4-byte overwrites: saved and readable, or one line."""
    src = made[source] if source in made else shared(source, tmp_path / "src")
    outcomes = set()
    for seed in seeds:
        for count in counts:
            bag = overwritten(src, tmp_path / f"b{seed}_{count}", count, seed)
            capsys.readouterr()
            rc = main(["recover", str(bag)])
            captured = capsys.readouterr()
            assert "internal error" not in captured.err and rc in (0, 2), captured.err
            if rc == 2:
                assert len(captured.err.strip().splitlines()) == 1 and "left as it is" in captured.err
                outcomes.add("refused")
            else:
                meta = metadata(bag)
                assert read_all(bag) == meta["message_count"] and meta["version"] == metadata(src)["version"]
                outcomes.add("healthy" if "healthy" in captured.out else "repaired")
    return outcomes


@pytest.mark.parametrize("source", ["jazzy", "rosbag2_cdr_test_mcap", "rosbag2_talker_mcap"])
def test_random_overwrites_give_what_could_be_saved_or_one_line(made, tmp_path: Path, capsys,
                                                                source: str) -> None:
    # Seeds where the old recover said `internal error: _Truncated()` / UnicodeDecodeError / MemoryError.
    outcomes = overwrite_sweep(made, tmp_path, capsys, source, range(2, 4), (16,))
    assert outcomes <= {"repaired", "refused", "healthy"} and outcomes


@pytest.mark.slow
@pytest.mark.parametrize("source", ["jazzy", "rosbag2_cdr_test_mcap", "rosbag2_talker_mcap"])
def test_random_overwrites_sweep(made, tmp_path: Path, capsys, source: str) -> None:
    assert "repaired" in overwrite_sweep(made, tmp_path, capsys, source, range(12), (1, 4, 16))


def test_every_crc_protected_overwrite_is_detected(made, tmp_path: Path) -> None:
    """Jazzy's MCAP has chunk and summary CRCs: no overwrite of its records goes unnoticed."""
    for seed in range(3):
        bag = overwritten(made["jazzy"], tmp_path / f"j{seed}", 1, seed)
        report = recover_bag(bag)
        assert report.action == "rebuilt" and report.damage, seed
        assert report.message_count + report.lost_messages <= 2336


def test_a_corrupt_database_is_one_line_and_left_alone(made, tmp_path: Path, capsys) -> None:
    bag = shutil.copytree(made["ours"], tmp_path / "corrupt")
    damaged_bags.overwrite_random(next(bag.glob("*.db3")), 64, 5, start=4096)
    before = tree(bag)
    said = []
    for argv in (["recover", str(bag)], ["export", str(bag), "-o", str(tmp_path / "fp.csv")]):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "internal error" not in err, err
        said.append(err)
    assert "quick_check" in said[0] and "left as it is" in said[0] and "damaged database" in said[1]
    assert tree(bag) == before
