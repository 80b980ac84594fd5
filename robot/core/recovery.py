"""`recover_bag`: check a bag left by a crash, a power cut or a damaged medium; repair only what is damaged.

A bag is examined in full before anything is written, and nothing is written when nothing is
wrong: a healthy bag (any ROS 2 release's, any metadata version) is reported healthy and left
byte-identical. What is damaged, and what is done about it:

* **metadata.yaml missing, unreadable, or disagreeing with the storage** (topics, counts, time
  range) — rebuilt from the storage, in the bag's own metadata version and ROS distribution: from
  the old metadata.yaml, else the database's `metadata` row or the MCAP's `rosbag2` metadata
  record, else the database's `schema` table (the distribution); version 8 / "rosbags" only when
  the bag says nothing. Only the fields that version has are written.
* **sqlite3 with a pending log** (`-wal` holding commits a crash left unmerged, or a hot
  `-journal` of a torn transaction) — SQLite applies the log in the bag itself. The database's
  journal mode stays what it was, except for our own recorder's (rosbags') databases, whose clean
  close would have returned them from WAL to the rollback journal: recovery completes that.
  A database failing SQLite's `quick_check` is refused (one line); it is left as it is.
* **MCAP without summary and footer** (a crash), **with damaged chunks or records** (CRC
  mismatch, undecodable, torn framing) — every record that still reads is kept: the chunks after
  a broken record are found again through the summary's chunk index when the footer survived,
  schemas/channels from the summary too. A new MCAP is written with rosbags (chunk index,
  statistics, summary, footer); the original is kept as `<file>.crashed`. Messages known lost
  (counted from the message indexes of unreadable chunks) are reported.

`robot/core/recorder.py` writes bags; this module only reads and repairs them (docs/recording.md).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sqlite3
import tempfile
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9, parse_qos
from ruamel.yaml import YAML

from pipeline import schema
from pipeline.errors import BagError
from pipeline.mcapscan import McapScan, NotMcap, scan_mcap
from pipeline.sqlitelog import JOURNAL, WAL, applied_copy, message_count, pending_log
from robot.core.recorder import DEFAULT_VERSION, fsync_path

OUR_DISTRO = "rosbags"  # what rosbags (and so our recorder) writes as ros_distro / schema distro
_V9_QOS = re.compile(r"history:\s*[a-z_]+")  # version 9 writes QoS policies by name, earlier ones as numbers


@dataclass(frozen=True)
class RecoveryReport:
    """What `recover_bag` found and did.

    `action` is "intact" (nothing was wrong, nothing written) or "rebuilt"; `damage` lists what
    was wrong, one phrase each; `lost_messages` counts messages known to be unrecoverable.
    """

    path: Path
    storage: str
    action: str
    message_count: int
    topics: dict[str, int]
    start_ns: int
    end_ns: int
    dropped_bytes: int = 0  # MCAP: bytes of the original that no kept record came from
    damage: tuple[str, ...] = ()
    lost_messages: int = 0
    version: int = DEFAULT_VERSION
    ros_distro: str = ""  # "" when the bag does not record it (metadata before version 8)

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9


@dataclass
class _Topic:
    name: str
    msgtype: str
    serialization_format: str
    qos: str  # as stored (a YAML string, either version's form, or "")
    digest: str
    count: int = 0


@dataclass
class _Identity:
    """What a bag says about itself: kept through a repair."""

    version: int | None = None
    ros_distro: str | None = None
    custom_data: dict[str, str] | None = None
    # per-message compression ("zstd", "message"); without it a reader takes zstd frames for CDR
    compression: tuple[str, str] | None = None

    def fill(self, other: _Identity) -> None:
        self.version = self.version if self.version is not None else other.version
        self.ros_distro = self.ros_distro or other.ros_distro
        self.custom_data = self.custom_data if self.custom_data is not None else other.custom_data
        self.compression = self.compression if self.compression is not None else other.compression


@dataclass
class _Storage:
    """One storage file as examined."""

    file: Path
    topics: list[_Topic]
    start: int
    end: int
    damage: list[str] = field(default_factory=list)
    identity: _Identity = field(default_factory=_Identity)
    lost: int = 0
    dropped_bytes: int = 0
    repair: Any = None  # what to do about the damage (storage specific)

    @property
    def count(self) -> int:
        return sum(t.count for t in self.topics)


def _qos(text: str) -> list[Any]:
    """Offered QoS profiles from their stored YAML text; [] when a damaged medium garbled it."""
    try:
        return parse_qos(text)
    except Exception:  # rosbags' ReaderError and YAML errors: an unreadable profile is no profile
        return []


def _yaml() -> YAML:
    y = YAML(typ="safe")
    y.default_flow_style = False
    return y


def _load_yaml(text: str) -> Any:
    try:
        return _yaml().load(text)
    except Exception:  # ruamel's many error types: unreadable is all that matters here
        return None


# ====================================================================== metadata.yaml
def _read_metadata(bag: Path) -> tuple[dict[str, Any] | None, str | None]:
    """(the rosbag2_bagfile_information mapping, None) or (None, why it is unusable)."""
    path = bag / "metadata.yaml"
    if not path.exists():
        return None, "metadata.yaml is missing"
    try:
        data = _load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"metadata.yaml is unreadable ({exc})"
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get("version"), int):
        return None, "metadata.yaml is not rosbag2 metadata"
    return info, None


def _identity_of(info: dict[str, Any]) -> _Identity:
    custom = info.get("custom_data")
    fmt, mode = str(info.get("compression_format") or ""), str(info.get("compression_mode") or "")
    return _Identity(int(info["version"]), info.get("ros_distro") or None,
                     dict(custom) if isinstance(custom, dict) else None,
                     (fmt, mode) if fmt and mode else None)


def _metadata_disagrees(info: dict[str, Any], storages: list[_Storage]) -> str | None:
    """Why metadata.yaml does not describe the storage (None: it does)."""
    try:
        listed = {t["topic_metadata"]["name"]: int(t["message_count"])
                  for t in info["topics_with_message_count"]}
        total = int(info["message_count"])
        start = int(info["starting_time"]["nanoseconds_since_epoch"])
        duration = int(info["duration"]["nanoseconds"])
        files = [Path(str(p)).name for p in info["relative_file_paths"]]
    except (KeyError, TypeError, ValueError):
        return "metadata.yaml lacks required fields"
    stored: dict[str, int] = {}
    for s in storages:
        for t in s.topics:
            stored[t.name] = stored.get(t.name, 0) + t.count
    count = sum(stored.values())
    if sorted(files) != sorted(s.file.name for s in storages):
        return f"metadata.yaml lists {', '.join(files) or 'no file'}, the bag holds " + \
            ", ".join(s.file.name for s in storages)
    if total != count or {k: v for k, v in listed.items() if v} != {k: v for k, v in stored.items() if v}:
        return f"metadata.yaml counts {total} messages, the storage holds {count}"
    if count:
        first, last = min(s.start for s in storages if s.count), max(s.end for s in storages if s.count)
        if start != first or duration != last - first:
            return "metadata.yaml's time range differs from the storage's"
    return None


def _metadata(identity: _Identity, storage: str, storages: list[_Storage]) -> dict[str, Any]:
    """metadata.yaml for `storages`, with only the fields of the bag's metadata version."""
    version = identity.version if identity.version is not None else DEFAULT_VERSION
    topics: dict[str, _Topic] = {}
    for s in storages:
        for t in s.topics:
            if t.name in topics:
                topics[t.name].count += t.count
            else:
                topics[t.name] = _Topic(t.name, t.msgtype, t.serialization_format, t.qos, t.digest, t.count)
    count = sum(t.count for t in topics.values())
    counted = [s for s in storages if s.count]
    start = min(s.start for s in counted) if counted else 0
    end = max(s.end for s in counted) if counted else 0

    def topic_entry(t: _Topic) -> dict[str, Any]:
        meta: dict[str, Any] = {"name": t.name, "type": t.msgtype,
                                "serialization_format": t.serialization_format}
        if version >= 3:
            qos = _qos(t.qos)
            meta["offered_qos_profiles"] = dump_qos_v9(qos) if version >= 9 else dump_qos_v8(qos)
        if version >= 7:
            meta["type_description_hash"] = t.digest
        return {"topic_metadata": meta, "message_count": t.count}

    info: dict[str, Any] = {
        "version": version,
        "storage_identifier": storage,
        "relative_file_paths": [s.file.name for s in storages],
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [topic_entry(t) for t in topics.values()],
        "compression_format": identity.compression[0] if identity.compression else "",
        "compression_mode": identity.compression[1] if identity.compression else "",
    }
    if version >= 5:
        info["files"] = [{"path": s.file.name, "starting_time": {"nanoseconds_since_epoch": s.start},
                          "duration": {"nanoseconds": s.end - s.start}, "message_count": s.count}
                         for s in storages]
    if version >= 6:
        info["custom_data"] = {**(identity.custom_data or {}), "recovered": "true"}
    if version >= 8:
        info["ros_distro"] = identity.ros_distro or OUR_DISTRO
    return {"rosbag2_bagfile_information": info}


def _write_metadata(bag: Path, meta: dict[str, Any]) -> None:
    tmp = bag / "metadata.yaml.tmp"
    with tmp.open("w", encoding="utf-8") as fh:
        _yaml().dump(meta, fh)
        fh.flush()
        os.fsync(fh.fileno())  # the rename below must never expose an empty file after a power cut
    tmp.replace(bag / "metadata.yaml")
    fsync_path(bag)


def _dump_inner(meta: dict[str, Any]) -> str:
    stream = StringIO()
    _yaml().dump(meta["rosbag2_bagfile_information"], stream)
    return stream.getvalue().strip()


# ====================================================================== sqlite3
@dataclass(frozen=True)
class _SqliteRepair:
    log: str | None  # WAL | JOURNAL | None (metadata only)
    ours: bool  # written by rosbags (our recorder): finish its close (rollback journal, metadata row)


ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"  # RFC 8878 frame magic number, little endian


def _immutable(db: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"{db.resolve().as_uri()}?immutable=1", uri=True)


def _sqlite_tables(conn: sqlite3.Connection, db: Path) -> _Storage:
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not {"topics", "messages"} <= tables:
        raise BagError(f"{db}: not a rosbag2 database (no topics/messages table)")
    cols = {r[1] for r in conn.execute("PRAGMA table_info(topics)")}
    qos_col = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
    hash_col = "type_description_hash" if "type_description_hash" in cols else "''"
    rows = conn.execute(  # older rosbag2 schemas lack the QoS / hash columns: empty strings
        f"SELECT topics.id, name, type, serialization_format, {qos_col}, {hash_col}, "
        "count(messages.id) FROM topics LEFT JOIN messages "
        "ON topics.id == messages.topic_id GROUP BY topics.id ORDER BY topics.id"
    ).fetchall()
    start, end = conn.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
    identity = _Identity()
    if "metadata" in tables:  # written at close (Iron and later, rosbags): version, distro, custom data
        row = conn.execute("SELECT metadata_version, metadata FROM metadata ORDER BY id DESC").fetchone()
        if row:
            inner = _load_yaml(row[1])
            versioned = isinstance(inner, dict) and isinstance(inner.get("version"), int)
            identity = _identity_of(inner) if versioned else _Identity(int(row[0]))
    if "schema" in tables:  # written at open (Galactic and later): the distribution
        row = conn.execute("SELECT ros_distro FROM schema").fetchone()
        identity.fill(_Identity(ros_distro=row[0] if row and row[0] else None))
    first = conn.execute("SELECT data FROM messages ORDER BY id LIMIT 1").fetchone()
    if first and bytes(first[0][:4]) == ZSTD_MAGIC:  # CDR starts 00 01/00 00: a zstd frame is compressed
        identity.fill(_Identity(compression=("zstd", "message")))
    return _Storage(db, [_Topic(r[1], r[2], r[3], r[4], r[5], int(r[6])) for r in rows], start or 0, end or 0,
                    identity=identity)


def _examine_sqlite(db: Path, scratch: Path) -> _Storage:
    """The database as it will be once its log is applied; the bag is only read."""
    log = pending_log(db)
    try:
        source = applied_copy(db, scratch) if log else db
        conn = _immutable(source)
        try:
            check = conn.execute("PRAGMA quick_check").fetchall()
            if check != [("ok",)]:
                problems = [ln for row in check for ln in str(row[0]).splitlines()
                            if not ln.startswith("***")] or ["failed"]
                raise BagError(f"{db}: the database is damaged (SQLite quick_check: {problems[0]}, "
                               f"{len(problems)} problem(s)); recover cannot rebuild a corrupt SQLite file, "
                               "the bag was left as it is (`sqlite3 FILE .recover` salvages rows)")
            state = _sqlite_tables(conn, db)
        finally:
            conn.close()
        if log == WAL:
            try:
                in_db: int | None = message_count(db)
            except sqlite3.DatabaseError:  # a checkpoint cut short: the .db3 alone is inconsistent
                in_db = None
            if in_db is None:
                state.damage.append(f"{db.name} is only consistent with its -wal (a checkpoint cut short)")
            elif in_db != state.count:
                state.damage.append(f"{state.count - in_db} of {state.count} messages were only in "
                                    f"{db.name}-wal (a crash before a checkpoint)")
        elif log == JOURNAL:
            state.damage.append(f"a torn transaction in {db.name}-journal")
    except sqlite3.DatabaseError as exc:
        raise BagError(f"{db}: not a readable rosbag2 sqlite3 database ({exc}); the bag was left as it is") \
            from None
    state.repair = _SqliteRepair(log, state.identity.ros_distro == OUR_DISTRO)
    return state


def _repair_sqlite(state: _Storage, meta: dict[str, Any]) -> None:
    """Apply the log in the bag's database (SQLite does it on a read-write open)."""
    repair: _SqliteRepair = state.repair
    try:
        _apply_sqlite_repair(state.file, repair, meta)
    except sqlite3.DatabaseError as exc:  # e.g. a full disk: SQLite left the log as it was, nothing lost
        raise BagError(f"{state.file}: cannot apply the log in place ({exc}); nothing was lost: free space "
                       "(or copy the bag elsewhere) and run recover again") from None


def _apply_sqlite_repair(db: Path, repair: _SqliteRepair, meta: dict[str, Any]) -> None:
    conn = sqlite3.connect(db)
    try:
        if repair.log == WAL:
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        else:
            conn.execute("SELECT count(*) FROM sqlite_master").fetchall()  # rolls a hot journal back
        if repair.ours:
            conn.execute("PRAGMA journal_mode=DELETE").fetchall()  # what the recorder's close does
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "metadata" in tables and not conn.execute("SELECT count(*) FROM metadata").fetchone()[0]:
                conn.execute("INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)",
                             (meta["rosbag2_bagfile_information"]["version"], _dump_inner(meta)))
        conn.commit()
    finally:
        conn.close()  # the last connection of a WAL database: SQLite removes -wal and -shm


# ====================================================================== MCAP
def _mcap_identity(scan: McapScan) -> _Identity:
    """The `rosbag2` metadata record's version and ROS_DISTRO (written at close); after a crash,
    version 9 when the channels' QoS use its names (`history: keep_last`; earlier ones numbers)."""
    record = scan.metadata.get("rosbag2", {})
    inner = _load_yaml(record.get("serialized_metadata", "")) if record else None
    identity = _identity_of(inner) if isinstance(inner, dict) and isinstance(inner.get("version"), int) \
        else _Identity()
    identity.ros_distro = record.get("ROS_DISTRO") or identity.ros_distro
    if identity.version is None and any(_V9_QOS.search(meta.get("offered_qos_profiles", ""))
                                        for _t, _e, _s, meta in scan.channels.values()):
        identity.version = 9
    return identity


def _digest(msgtype: str, msgdef: str) -> str | None:
    """The type hash rosbags' writer needs (None: a definition a damaged medium garbled)."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.store import Typestore

    store = schema.typestore()
    if msgtype in store.types:
        return store.hash_rihs01(msgtype)
    try:  # a foreign type: hash it from the embedded definition
        foreign = Typestore()
        foreign.register(get_types_from_msg(msgdef, msgtype))
        return foreign.hash_rihs01(msgtype)
    except Exception:  # rosbags' TypesysError and parser errors on garbled text
        return None


def _examine_mcap(path: Path) -> _Storage:
    try:
        scan = scan_mcap(path.read_bytes())
    except NotMcap as exc:
        raise BagError(f"{path}: not an MCAP file ({exc}); the bag was left as it is") from None
    # Only a channel whose definition survived and parses can be written again.
    digests: dict[int, str] = {}
    for cid, (topic, _enc, sid, _meta) in scan.channels.items():
        if sid in scan.schemas:
            digest = _digest(scan.schemas[sid][0], scan.schemas[sid][2])
            if digest is None:
                scan.damage.append(f"the message definition of {topic!r} is unreadable")
            else:
                digests[cid] = digest
    counts: dict[int, int] = dict.fromkeys(digests, 0)
    start, end, orphans = 2**63 - 1, 0, 0
    for cid, log_time, _data in scan.messages:
        if cid in counts:
            counts[cid] += 1
            start, end = min(start, log_time), max(end, log_time)
        else:
            orphans += 1
    if orphans:
        scan.damage.append(f"{orphans} message(s) of a channel whose definition did not survive")
    topics = [_Topic(topic, scan.schemas[sid][0], encoding, meta.get("offered_qos_profiles", ""),
                     meta.get("topic_type_hash", ""), counts[cid])
              for cid, (topic, encoding, sid, meta) in scan.channels.items() if cid in digests]
    state = _Storage(path, topics, start if any(counts.values()) else 0, end, damage=scan.damage,
                     identity=_mcap_identity(scan), lost=scan.lost + orphans,
                     dropped_bytes=0 if not scan.damage else max(0, scan.data_end - scan.kept_bytes))
    state.repair = (scan, digests)
    return state


def _rebuild_mcap(bag: Path, state: _Storage, version: int) -> None:
    """A new MCAP from the records that read (rosbags' writer); the original kept as `.crashed`."""
    scan, digests = state.repair
    mcap = state.file
    tmp_root = bag / ".recover-tmp"
    shutil.rmtree(tmp_root, ignore_errors=True)
    tmp_root.mkdir()
    out_bag = tmp_root / mcap.stem
    try:
        writer = Writer(out_bag, version=9 if version >= 9 else 8, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns: dict[int, Any] = {}
        try:
            for cid, digest in digests.items():
                topic, encoding, sid, meta = scan.channels[cid]
                msgtype, _enc, msgdef = scan.schemas[sid]
                conns[cid] = writer.add_connection(
                    topic, msgtype, msgdef=msgdef, rihs01=digest, serialization_format=encoding,
                    offered_qos_profiles=_qos(meta.get("offered_qos_profiles", "")))
            for cid, log_time, data in scan.messages:
                if cid in conns:
                    writer.write(conns[cid], log_time, data)
            writer.close()
        except BaseException:
            with contextlib.suppress(Exception):
                writer.abort()
            raise
        mcap.replace(_crashed_name(mcap))
        (out_bag / f"{mcap.stem}.mcap").replace(mcap)
    except (BagError, OSError):
        raise
    except Exception as exc:  # rosbags' writer refusing what was salvaged
        why = (str(exc).strip().splitlines() or [""])[0]
        raise BagError(f"{mcap}: the salvaged records do not make a bag ({type(exc).__name__}: {why}); "
                       "the bag was left as it is") from None
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    fsync_path(bag)


def _crashed_name(file: Path) -> Path:
    """`<file>.crashed`, or `<file>.crashed2`, ... when an earlier recovery kept one already."""
    n = 1
    while True:
        candidate = file.with_name(f"{file.name}.crashed{'' if n == 1 else n}")
        if not candidate.exists():
            return candidate
        n += 1


# ====================================================================== the whole bag
def recover_bag(path: str | Path, version: int = DEFAULT_VERSION, force: bool = False) -> RecoveryReport:
    """Check a bag directory in full and repair what is damaged (see the module docstring).

    Args:
        path: The bag directory.
        version: metadata version to write when the bag does not say which it is.
        force: accepted for compatibility; every bag is checked in full anyway, and a healthy
            bag is never rewritten.

    Raises:
        BagError: not a bag directory, a corrupt database, or nothing recoverable in it
            (the bag is then left as it is).
    """
    del force
    bag = Path(path).expanduser()
    if not bag.is_dir():
        raise BagError(f"{bag}: not a bag directory")
    db3 = sorted(bag.glob("*.db3"))
    mcaps = sorted(bag.glob("*.mcap"))
    if not db3 and not mcaps:
        raise BagError(f"{bag}: no .db3 or .mcap file to recover")
    kind = "sqlite3" if db3 else "mcap"
    info, why = _read_metadata(bag)
    with tempfile.TemporaryDirectory(prefix="wifi-survey-recover-") as scratch:
        storages = ([_examine_sqlite(f, Path(scratch)) for f in db3] if db3
                    else [_examine_mcap(f) for f in mcaps])
    damage = [d for s in storages for d in s.damage]
    identity = _identity_of(info) if info is not None else _Identity()
    for s in storages:
        identity.fill(s.identity)
    identity.fill(_Identity(version))
    disagrees = why or (_metadata_disagrees(info, storages) if info is not None and not damage else None)
    if not damage and not disagrees:
        return _report(bag, kind, "intact", storages, (), identity)
    if kind == "mcap" and all(s.count == 0 for s in storages) and damage:
        raise BagError(f"{bag}: no message survived ({'; '.join(damage)}); the bag was left as it is")
    meta = _metadata(identity, kind, storages)
    for s in storages:  # a storage file is touched only when it is itself damaged or has a log pending
        if kind == "sqlite3" and (s.damage or s.repair.log):
            _repair_sqlite(s, meta)
        elif kind == "mcap" and s.damage:
            _rebuild_mcap(bag, s, meta["rosbag2_bagfile_information"]["version"])
    _write_metadata(bag, meta)
    found = tuple(damage + ([disagrees] if disagrees else []))
    return _report(bag, kind, "rebuilt", storages, found, identity)


def _report(bag: Path, kind: str, action: str, storages: list[_Storage], damage: tuple[str, ...],
            identity: _Identity) -> RecoveryReport:
    topics: dict[str, int] = {}
    for s in storages:
        for t in s.topics:
            topics[t.name] = topics.get(t.name, 0) + t.count
    counted = [s for s in storages if s.count]
    return RecoveryReport(
        bag, kind, action, sum(topics.values()), topics,
        min(s.start for s in counted) if counted else 0, max(s.end for s in counted) if counted else 0,
        dropped_bytes=sum(s.dropped_bytes for s in storages), damage=damage,
        lost_messages=sum(s.lost for s in storages),
        version=identity.version if identity.version is not None else DEFAULT_VERSION,
        ros_distro=identity.ros_distro or "")


__all__ = ["RecoveryReport", "recover_bag"]
