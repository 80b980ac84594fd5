"""Issue 11, item 2: a sqlite bag killed mid-recording (`.db3` + `-wal` + `-shm`, no metadata.yaml)
is read in full — every committed message, the same 20 reference points as the cleanly closed
bag — through a private copy; the user's files are never touched. A torn transaction (hot
rollback journal) is rolled back the same way."""

from __future__ import annotations

import hashlib
import sqlite3
import tempfile
from pathlib import Path

import pytest

from benchmarks.reliability import damaged_bags
from pipeline.bagread import open_bag, read_wifi
from pipeline.errors import BagError
from tui.cli import main


def files_digest(bag: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("wal")
    out = {"clean": damaged_bags.clean_survey(d / "clean"),
           "killed": damaged_bags.killed_sqlite_survey(d / "killed"),
           "torn": damaged_bags.torn_journal_survey(d / "torn")}
    assert main(["export", str(out["clean"]), "-o", str(d / "ref" / "fp.csv")]) == 0
    out["reference"] = d / "ref" / "fp.csv"
    return out


def test_the_fixture_really_is_a_killed_wal_bag(bags) -> None:
    """What rosbags alone sees: half the survey (10 of 20 scans); the rest is only in the WAL."""
    killed = bags["killed"]
    assert sorted(p.name for p in killed.iterdir()) == ["bag.db3", "bag.db3-shm", "bag.db3-wal"]
    db = killed / "bag.db3"
    conn = sqlite3.connect(f"{db.resolve().as_uri()}?immutable=1", uri=True)  # as rosbags opens it
    in_db = conn.execute("SELECT count(*) FROM messages JOIN topics ON topics.id = topic_id "
                         "WHERE name = '/wifi/scan'").fetchone()[0]
    conn.close()
    assert in_db == damaged_bags.SURVEY_SCANS // 2


@pytest.mark.parametrize("target", ["dir", "db3"])
def test_export_of_a_killed_bag_has_all_20_reference_points(bags, tmp_path: Path, capsys,
                                                             target: str) -> None:
    killed = bags["killed"]
    before = files_digest(killed)
    source = killed if target == "dir" else killed / "bag.db3"
    out = tmp_path / "fp.csv"
    assert main(["export", str(source), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_bytes() == bags["reference"].read_bytes()  # the closed bag's CSV, byte for byte
    assert len(out.read_text().splitlines()) == damaged_bags.SURVEY_SCANS + 1
    assert "1220 of 2336 messages were only in SQLite's write-ahead log" in text  # says what it did
    assert files_digest(killed) == before  # the bag (db3, WAL, SHM) untouched


def test_a_torn_transaction_is_rolled_back_in_a_private_copy(bags, tmp_path: Path, capsys) -> None:
    torn = bags["torn"]
    before = files_digest(torn)
    assert "bag.db3-journal" in before
    assert main(["export", str(torn), "-o", str(tmp_path / "fp.csv")]) == 0
    assert (tmp_path / "fp.csv").read_bytes() == bags["reference"].read_bytes()
    assert "torn transaction" in capsys.readouterr().out
    assert files_digest(torn) == before


def test_every_reader_sees_the_whole_bag_and_cleans_up(bags) -> None:
    tmp = Path(tempfile.gettempdir())
    left_before = set(tmp.glob("wifi-survey-bag-*"))
    with open_bag(bags["killed"]) as bag:
        assert len(read_wifi(bag)) == damaged_bags.SURVEY_SCANS
        assert bag.info.message_count == 2336
    assert set(tmp.glob("wifi-survey-bag-*")) == left_before  # the private copy is gone


def test_when_no_private_copy_can_be_made_it_says_so_and_names_recover(bags, monkeypatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", "/sys/wifi-survey-no-tmp")
    with pytest.raises(BagError, match=r"write-ahead log holds data rosbags cannot read in place.*recover"):
        open_bag(bags["killed"])


def test_locate_sees_every_scan_of_a_killed_bag(bags, tmp_path: Path, capsys) -> None:
    model = tmp_path / "model"
    assert main(["train", str(bags["reference"]), "-o", str(model), "--model", "knn"]) == 0
    capsys.readouterr()
    assert main(["locate", str(model), "--bag", str(bags["killed"]), "--json"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")]
    assert len(lines) == damaged_bags.SURVEY_SCANS
