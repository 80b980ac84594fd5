"""Bags as crashes, other ROS 2 releases and damaged media leave them (issue 11, items 2 and 3).

Shared by the regression tests and the adversarial campaign; every builder writes a new bag
directory at `path` and is deterministic for its arguments.

* `killed_sqlite_survey` — our recorder (`robot.core.recorder.BagRecorder`, sqlite3, WAL) writing a
  20-scan synthetic survey in a child process that is SIGKILLed after its last commit, with a
  checkpoint after scan 10 (as SQLite's auto-checkpoint does every 4 MB in a long survey): the
  `.db3` holds the first half, `-wal` the rest, no metadata.yaml. Copied afterwards, as a bag
  is copied off the robot.
* `torn_journal_survey` — a clean sqlite3 survey copied in the middle of a write transaction in
  rollback-journal mode: pages of the transaction already in the `.db3`, their originals in a
  hot `-journal`.
* `jazzy_mcap_survey` — the survey as ROS 2 Jazzy's rosbag2_storage_mcap writes it: chunked
  zstd MCAP with CRCs, a `rosbag2` metadata record naming ROS_DISTRO jazzy, summary and footer,
  and a version 9 metadata.yaml (QoS as a list, ros_distro: jazzy). Written with the `mcap`
  package (test extras), independently of our own writers.
* `clean_survey` — the reference: the same survey through rosbags' writer (what must come out).
* `overwrite_random` / `truncate` — damage a copy in place.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SURVEY_S = 21.0  # make_survey(21 s) has exactly 20 WiFi scans
SURVEY_SCANS = 20
SEED = 4

_KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sqlite3, sys, time
    from robot.core.recorder import BagRecorder
    from tests.pipeline.bagfactory import make_survey, survey_messages

    bag, duration = sys.argv[1], float(sys.argv[2])
    seed, checkpoint_after = int(sys.argv[3]), int(sys.argv[4])
    rec = BagRecorder(bag, commit_period_s=0.02, fsync=False).open()

    def settle():  # everything queued is written and committed
        while rec.backlog():
            time.sleep(0.005)
        done = rec.counts().commits
        while rec.counts().commits < done + 2:
            time.sleep(0.005)

    scans = 0
    for t_ns, topic, _type, msg in survey_messages(make_survey(duration_s=duration, seed=seed)):
        rec.write(topic, t_ns, msg)
        if topic == "/wifi/scan":
            scans += 1
            if scans == checkpoint_after:
                settle()
                # What SQLite's auto-checkpoint does in a long survey: the first part into the .db3.
                other = sqlite3.connect(os.path.join(bag, "bag.db3"))
                other.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
                other.close()
    settle()
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def killed_sqlite_survey(path: Path, checkpoint_after: int = SURVEY_SCANS // 2) -> Path:
    """Our recorder killed by SIGKILL after its last commit (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix="killed-bag-") as tmp:
        bag = Path(tmp) / "bag"
        proc = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(bag), str(SURVEY_S), str(SEED),
                               str(checkpoint_after)], cwd=ROOT, capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, check=False, timeout=120)
        if proc.returncode != -9:
            raise RuntimeError(f"the writer was to be killed, it exited {proc.returncode}: {proc.stderr}")
        shutil.copytree(bag, path)
    return path


def clean_survey(path: Path, storage: str = "sqlite3") -> Path:
    """The same survey written and closed normally (rosbags' writer)."""
    from tests.pipeline.bagfactory import make_survey, write_bag

    return write_bag(path, make_survey(duration_s=SURVEY_S, seed=SEED), storage=storage)


def torn_journal_survey(path: Path) -> Path:
    """A clean survey copied mid-transaction in rollback-journal mode (a hot -journal beside it).

    The transaction rewrites every /wifi/scan row with garbage and adds rows; a 1-page cache
    makes SQLite spill those pages into the .db3 before the commit, as a long transaction does.
    """
    import sqlite3

    with tempfile.TemporaryDirectory(prefix="torn-bag-") as tmp:
        bag = clean_survey(Path(tmp) / "bag")
        db = next(bag.glob("*.db3"))
        conn = sqlite3.connect(db, isolation_level=None)
        conn.execute("PRAGMA journal_mode=DELETE").fetchall()
        conn.execute("PRAGMA cache_size=1")
        conn.execute("BEGIN")
        wifi = conn.execute("SELECT id FROM topics WHERE name = '/wifi/scan'").fetchone()[0]
        conn.execute("UPDATE messages SET data = zeroblob(length(data)) WHERE topic_id = ?", (wifi,))
        conn.execute("INSERT INTO messages(topic_id, timestamp, data) SELECT topic_id, timestamp + 1, data "
                     "FROM messages")
        journal = db.with_name(db.name + "-journal")
        if not journal.exists():
            raise RuntimeError("SQLite kept the transaction in memory: no hot journal to copy")
        shutil.copytree(bag, path)  # the torn state, as a power cut or a copy would leave it
        conn.execute("ROLLBACK")
        conn.close()
    return path


def _v9_qos_yaml(indent: str) -> str:
    """One topic's offered QoS in Jazzy's metadata.yaml form (a list of mappings)."""
    inf = "sec: 9223372036\n{i}    nsec: 854775807"
    lines = [
        "- history: keep_last", "  depth: 10", "  reliability: reliable", "  durability: volatile",
        "  deadline:", f"    {inf}", "  lifespan:", f"    {inf}", "  liveliness: automatic",
        "  liveliness_lease_duration:", f"    {inf}", "  avoid_ros_namespace_conventions: false",
    ]
    return "\n".join(indent + ln.format(i=indent) for ln in lines)


def jazzy_mcap_survey(path: Path) -> Path:
    """The survey as ROS 2 Jazzy records it to MCAP (see the module docstring)."""
    from mcap.writer import CompressionType, Writer

    from pipeline import schema
    from tests.pipeline.bagfactory import make_survey, survey_messages

    store = schema.typestore()
    msgs = survey_messages(make_survey(duration_s=SURVEY_S, seed=SEED))
    path.mkdir(parents=True)
    name = f"{path.name}_0.mcap"
    channels: dict[str, int] = {}
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    with (path / name).open("wb") as fh:
        writer = Writer(fh, chunk_size=64 * 1024, compression=CompressionType.ZSTD, enable_crcs=True)
        writer.start(profile="ros2", library="libmcap 1.4.0")
        for seq, (t_ns, topic, msgtype, msg) in enumerate(msgs):
            if topic not in channels:
                msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
                sid = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
                channels[topic] = writer.register_channel(topic, "cdr", sid, {
                    "offered_qos_profiles": _v9_qos_yaml(""), "topic_type_hash": store.hash_rihs01(msgtype)})
                counts[topic], types[topic] = 0, msgtype
            counts[topic] += 1
            writer.add_message(channels[topic], log_time=t_ns, data=bytes(store.serialize_cdr(msg, msgtype)),
                               publish_time=t_ns - 1000, sequence=seq)
        start, end = msgs[0][0], msgs[-1][0]
        topics = "\n".join(
            f"    - topic_metadata:\n        name: {t}\n        type: {types[t]}\n"
            f"        serialization_format: cdr\n        offered_qos_profiles:\n{_v9_qos_yaml(' ' * 10)}\n"
            f"        type_description_hash: {store.hash_rihs01(types[t])}\n      message_count: {counts[t]}"
            for t in channels)
        meta = textwrap.dedent(f"""\
            rosbag2_bagfile_information:
              version: 9
              storage_identifier: mcap
              duration:
                nanoseconds: {end - start}
              starting_time:
                nanoseconds_since_epoch: {start}
              message_count: {len(msgs)}
              topics_with_message_count:
            TOPICS
              compression_format: ""
              compression_mode: ""
              relative_file_paths:
                - {name}
              files:
                - path: {name}
                  starting_time:
                    nanoseconds_since_epoch: {start}
                  duration:
                    nanoseconds: {end - start}
                  message_count: {len(msgs)}
              custom_data: ~
              ros_distro: jazzy
            """).replace("TOPICS", topics)
        inner = textwrap.dedent(meta.split("\n", 1)[1])
        writer.add_metadata("rosbag2", {"serialized_metadata": inner, "ROS_DISTRO": "jazzy"})
        writer.finish()
    (path / "metadata.yaml").write_text(meta, encoding="utf-8")
    return path


def overwrite_random(file: Path, count: int, seed: int, start: int = 0) -> list[int]:
    """Overwrite `count` random 4-byte runs of `file` from offset `start` on; returns the offsets."""
    rng = random.Random(seed)
    size = file.stat().st_size
    offsets = sorted(rng.randrange(start, size - 4) for _ in range(count))
    with file.open("r+b") as fh:
        for off in offsets:
            fh.seek(off)
            fh.write(rng.randbytes(4))
    return offsets


def truncate(file: Path, keep: int) -> None:
    """Cut `file` to its first `keep` bytes (negative: drop that many from the end)."""
    size = file.stat().st_size
    with file.open("r+b") as fh:
        fh.truncate(keep if keep >= 0 else max(0, size + keep))
