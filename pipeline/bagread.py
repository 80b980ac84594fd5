"""Reading survey bags (ours and foreign ROS 2 ones): topics, WiFi scans and pose sources.

`open_bag` accepts a rosbag2 directory (sqlite3 or MCAP, any metadata version rosbags reads),
a bare `.db3`/`.mcap` file, or a directory that lost its `metadata.yaml` in a crash (its storage
files are read directly). Every failure is a one-line `BagError` (the CLI exits 2).

QoS mismatch: rosbags' directory reader matches the connections listed in `metadata.yaml`
against those in the storage file including their offered QoS profiles; when the two texts differ
(ROS 2's own `talker` test bags, sqlite3 and MCAP alike) it lists the topics and counts but
yields zero messages, without an error. `Bag` always reads through the storage file's own
connection table, so such bags yield all their messages, and `BagInfo.qos_mismatch` names the
affected topics.

Pose sources are named functions `Bag -> Trajectory` in a registry (`register_pose_source`), so
a later source (e.g. a refined SLAM trajectory stored with the bag) plugs into `read_trajectory`
and the CLI's `--pose-source` without changes here.
"""

from __future__ import annotations

import importlib
import shutil
import sqlite3
import struct
import tempfile
from collections import defaultdict, deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import suppress
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError

from pipeline import limits, schema
from pipeline.errors import BagError
from pipeline.posefusion import density, fuse, is_odometry_frame
from pipeline.sqlitelog import WAL, applied_copy, message_count, pending_log
from pipeline.trajectory import NS_PER_S, Trajectory, compose, invert, yaw_from_quaternion

STORAGE_SUFFIXES = (".db3", ".mcap")
WIFI_TOPIC = "/wifi/scan"
EVENT_TOPIC = "/survey/event"
GROUND_TRUTH_TOPIC = "/sim/ground_truth"
POSE_TYPES = (schema.ODOMETRY, schema.POSE_STAMPED, schema.POSE_COV_STAMPED)
# Pose topics of common ROS 2 localisation/SLAM stacks, tried by the "auto" pose source.
FOREIGN_POSE_TOPICS = ("/amcl_pose", "/pose", "/tracked_pose", "/slam_toolbox/pose")
BASE_FRAME_CANDIDATES = (schema.BASE_FRAME, "base_footprint")
FUSED = "fused"
SLAM_SOURCE = "slam"  # registered by pipeline.slam.tum
RECOVER_HINT = "after a crash, `wifi-survey recover` may rebuild it"
HOLD_NOTE_S = 1.0  # mention it when a slower tf edge is held this long beyond its stamps

# What a foreign bag can throw at the reader (storage, CDR, type system, file system).
_READ_ERRORS = (ReaderError, SerdeError, TypesysError, OSError, ValueError, KeyError, struct.error,
                AssertionError, IndexError, TypeError)


def _database_errors() -> tuple[type[BaseException], ...]:
    try:
        import apsw  # rosbags' sqlite3 reader

        return (sqlite3.Error, apsw.Error)
    except ImportError:
        return (sqlite3.Error,)


_DATABASE_ERRORS = _database_errors()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@dataclass(frozen=True)
class TopicInfo:
    """One topic as stored: its message type and how many messages the storage holds."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds, read from the storage files themselves (not only metadata.yaml)."""

    path: Path
    storage: str  # "sqlite3" | "mcap"
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int
    message_count: int
    qos_mismatch: tuple[str, ...] = ()  # topics whose metadata.yaml QoS differs from the storage's
    notes: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / NS_PER_S

    def topic_list(self) -> str:
        """Comma-separated topic names, for one-line error messages."""
        return ", ".join(sorted(self.topics)) or "none"

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "path": str(self.path),
            "storage": self.storage,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "message_count": self.message_count,
            "topics": {t.name: {"type": t.msgtype, "count": t.count} for t in self.topics.values()},
            "qos_mismatch": list(self.qos_mismatch),
            "notes": list(self.notes),
        }


class Message(NamedTuple):
    """A deserialized message: topic, type, bag log time (ns) and the rosbags dataclass."""

    topic: str
    msgtype: str
    log_ns: int
    msg: Any


def _file_storages(reader: Reader) -> list[Any]:
    """The storage-file readers behind a rosbags Reader (rosbags 0.11: `reader.storage` is the
    directory reader holding `.storages`, or the storage of a bare file). Their connections
    carry the QoS text of the storage file itself, which is what `messages()` matches against."""
    storage = getattr(reader, "storage", None)
    if storage is None:  # another rosbags layout: fall back to the reader's own connections
        return [reader]
    return list(getattr(storage, "storages", None) or [storage])


_LOG_WORDS = {WAL: "SQLite write-ahead log", "journal": "SQLite rollback journal"}


def _storage_files(directory: Path) -> list[Path]:
    return sorted(p for p in directory.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file())


class Bag:
    """An open bag. Use `open_bag(path)` as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._readers: list[Reader] = []
        self._store: Any = None
        self._private: tempfile.TemporaryDirectory[str] | None = None  # copies with SQLite logs applied
        self.tf_edges_cache: dict[tuple[str, str], _Edge] | None = None  # read_tf_edges, read once
        self.info = self._open()

    # --- opening -------------------------------------------------------------------------
    def _open(self) -> BagInfo:
        path = self.path
        if not path.exists():
            raise BagError(f"no such bag: {path}")
        notes: list[str] = []
        if path.is_dir():
            if (path / "metadata.yaml").exists():
                targets = [path]
            else:
                targets = _storage_files(path)
                if not targets:
                    raise BagError(
                        f"{path} is not a bag: no metadata.yaml and no .db3/.mcap file in it"
                    )
                notes.append(
                    f"no metadata.yaml: read {len(targets)} storage file(s) directly "
                    "(`wifi-survey recover` rebuilds it)"
                )
        elif path.suffix in STORAGE_SUFFIXES:
            targets = [path]
        else:
            raise BagError(f"{path} is not a bag (expected a rosbag2 directory or a .db3/.mcap file)")
        targets = self._with_logs_applied(targets, notes)
        try:
            for target in targets:
                reader = Reader(target)
                reader.open()
                self._readers.append(reader)
        except _READ_ERRORS as exc:
            self.close()
            raise BagError(f"cannot read bag {path}: {_one_line(exc)} ({RECOVER_HINT})") from None
        except Exception as exc:  # apsw.Error and other storage-library errors
            self.close()
            raise BagError(f"cannot read bag {path}: {type(exc).__name__}: {_one_line(exc)} "
                           f"({RECOVER_HINT})") from None

        topics: dict[str, TopicInfo] = {}
        for conn in self._storage_connections():
            old = topics.get(conn.topic)
            count = conn.msgcount + (old.count if old else 0)
            topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count)
        mismatch = self._qos_mismatch()
        if mismatch:
            notes.append(
                "metadata.yaml QoS differs from the storage's for " + ", ".join(mismatch)
                + ": read through the storage's connections (plain rosbags yields 0 messages)"
            )
        starts = [r.start_time for r in self._readers if r.message_count]
        ends = [r.end_time for r in self._readers if r.message_count]
        # By reader class: a file-compressed bag is read from decompressed temp files without suffix.
        storage = "mcap" if any("mcap" in type(st).__name__.lower() for st in self._storages()) else "sqlite3"
        return BagInfo(
            path=path,
            storage=storage,
            topics=topics,
            start_ns=min(starts) if starts else 0,
            end_ns=max(ends) - 1 if ends else 0,
            message_count=sum(t.count for t in topics.values()),
            qos_mismatch=tuple(mismatch),
            notes=tuple(notes),
        )

    def _with_logs_applied(self, targets: list[Path], notes: list[str]) -> list[Path]:
        """The targets to hand to rosbags: when a `.db3` has an SQLite log beside it (a crash in
        WAL mode, a torn transaction), a private copy of the bag with the log applied
        (`pipeline.sqlitelog`); the user's files are only read."""
        dbs = [f for t in targets for f in (_storage_files(t) if t.is_dir() else [t]) if f.suffix == ".db3"]
        pending = {db: kind for db in dbs if (kind := pending_log(db)) is not None}
        if not pending:
            return targets
        copies: dict[Path, Path] = {}
        out = []
        try:
            self._private = tempfile.TemporaryDirectory(prefix="wifi-survey-bag-")
            root = Path(self._private.name)
            for target in targets:
                if target.is_dir():  # metadata.yaml and every storage file, the logs applied
                    into = root / target.name
                    into.mkdir()
                    shutil.copyfile(target / "metadata.yaml", into / "metadata.yaml")
                    files = _storage_files(target)
                    out.append(into)
                else:
                    into, files = root, [target]
                for f in files:
                    copies[f] = applied_copy(f, into) if f in pending else Path(shutil.copy(f, into))
                if not target.is_dir():
                    out.append(copies[target])
        except OSError as exc:
            self.close()
            kinds = " and ".join(sorted({_LOG_WORDS[k] for k in pending.values()}))
            raise BagError(f"bag {self.path}: its {kinds} holds data rosbags cannot read in place, and a "
                           f"private copy to apply it failed ({exc.strerror or exc} in "
                           f"{tempfile.gettempdir()}); run `wifi-survey recover {self.path}`, which applies "
                           "it to the bag itself, or free space / set TMPDIR") from None
        for db, kind in pending.items():
            if kind == WAL:
                try:
                    total = message_count(copies[db])
                    only = f"{total - message_count(db)} of {total} messages were only"
                except sqlite3.DatabaseError:  # rosbags will name the damage when it opens the copy
                    only = "messages were"
                notes.append(
                    f"{db.name}: {only} in SQLite's write-ahead log (left by a crash): read through a "
                    "private copy with the log applied; the bag is unchanged (`wifi-survey recover` "
                    "merges the log into it)")
            else:
                notes.append(f"{db.name}: a torn transaction ({db.name}-journal, left by a crash) was rolled "
                             "back in a private copy; the bag is unchanged (`wifi-survey recover` rolls it "
                             "back in the bag itself)")
        return out

    def _storages(self) -> list[Any]:
        """The per-file storage readers (a directory reader holds one per split file)."""
        return [s for reader in self._readers for s in _file_storages(reader)]

    def _storage_connections(self) -> list[Connection]:
        return [c for s in self._storages() for c in s.connections]

    def _qos_mismatch(self) -> list[str]:
        """Topics listed in metadata.yaml whose connection (incl. QoS) no storage file matches."""
        bad: set[str] = set()
        for reader in self._readers:
            storages = getattr(getattr(reader, "storage", None), "storages", None)
            if storages is None:  # a bare storage file: no metadata.yaml to disagree with
                continue
            stored = [c for s in storages for c in s.connections]
            for conn in reader.connections:
                same = [c for c in stored if c.topic == conn.topic and c.msgtype == conn.msgtype]
                if same and not any(c.ext == conn.ext for c in same):
                    bad.add(conn.topic)
        return sorted(bad)

    # --- messages ------------------------------------------------------------------------
    def close(self) -> None:
        """Close every storage file (idempotent)."""
        while self._readers:
            reader = self._readers.pop()
            with suppress(Exception):  # closing a half-open reader must not mask the real error
                reader.close()
        if self._private is not None:
            self._private.cleanup()
            self._private = None

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def has(self, topic: str) -> bool:
        """Whether the bag holds at least one message on `topic`."""
        info = self.info.topics.get(topic)
        return info is not None and info.count > 0

    def msgtype(self, topic: str) -> str | None:
        info = self.info.topics.get(topic)
        return info.msgtype if info else None

    def raw_messages(self, topics: Iterable[str]) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, log time ns, CDR bytes) of the given topics, in log-time order per file."""
        wanted = set(topics)
        try:
            for reader in self._readers:
                # The storage's own connections: immune to the metadata/storage QoS mismatch.
                conns = [c for s in _file_storages(reader) for c in s.connections if c.topic in wanted]
                if not conns:
                    continue
                for conn, t_ns, raw in reader.messages(connections=conns):
                    yield conn.topic, conn.msgtype, t_ns, raw
        except _READ_ERRORS as exc:
            raise BagError(f"bag {self.path}: damaged data ({_one_line(exc)})") from None
        except _DATABASE_ERRORS as exc:  # a corrupt page met while reading (rosbags reads through apsw)
            raise BagError(f"bag {self.path}: damaged database ({type(exc).__name__}: {_one_line(exc)}): "
                           "reading stopped at a corrupt page (`wifi-survey recover` checks it)") from None

    def count(self, topic: str) -> int:
        """Messages actually yielded on `topic` (not the stored count)."""
        return sum(1 for _ in self.raw_messages([topic]))

    def messages(self, topics: Iterable[str]) -> Iterator[Message]:
        """Deserialized messages of the given topics."""
        for topic, msgtype, t_ns, raw in self.raw_messages(topics):
            yield Message(topic, msgtype, t_ns, self.deserialize(topic, msgtype, raw))

    def deserialize(self, topic: str, msgtype: str, raw: bytes) -> Any:
        """One CDR message → rosbags dataclass; BagError naming the topic when it does not decode."""
        store = self._typestore([msgtype])
        try:
            return store.deserialize_cdr(raw, msgtype)
        except _READ_ERRORS as exc:
            raise BagError(f"bag {self.path}: cannot decode {topic} ({msgtype}): {_one_line(exc)}") from None

    def _typestore(self, msgtypes: list[str]) -> Any:
        """Our typestore, or (for types it lacks) one extended with the bag's embedded definitions."""
        base = schema.typestore()
        if all(t in base.fielddefs for t in msgtypes):
            return base
        if self._store is None:
            store = get_typestore(Stores.ROS2_HUMBLE)
            typs = dict(schema.custom_types())
            for conn in self._storage_connections():
                if conn.msgtype in base.fielddefs or conn.msgdef.format == MessageDefinitionFormat.NONE:
                    continue
                try:
                    if conn.msgdef.format == MessageDefinitionFormat.MSG:
                        typs.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
                    else:
                        sep = "=" * 80 + "\n"
                        parts = conn.msgdef.data.split(sep)[1:] or [conn.msgdef.data]
                        for part in parts:
                            typs.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ")
                                                           else part))
                except TypesysError as exc:
                    raise BagError(f"bag {self.path}: bad embedded definition of {conn.msgtype}: "
                                   f"{_one_line(exc)}") from None
            store.register(typs)
            self._store = store
        missing = [t for t in msgtypes if t not in self._store.fielddefs]
        if missing:
            raise BagError(f"bag {self.path}: no definition for {', '.join(sorted(set(missing)))}")
        return self._store


def open_bag(path: str | Path) -> Bag:
    """Open a bag (directory, bare storage file, or a directory without metadata.yaml)."""
    return Bag(path)


# --- WiFi scans ------------------------------------------------------------------------------
def _ns(t: Any) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)


# What `WifiScans.from_records` leaves out (counts in `WifiScans.excluded`, survey.json's
# "excluded_values" beside the trajectory's "poses").
EXCLUDED_KEYS = ("scans_stamp", "observations_rssi", "observations_frequency")


def excluded_note(excluded: dict[str, int]) -> str:
    """One line for the counts of `WifiScans.excluded` (and "poses"), naming the valid ranges."""
    what = {
        "scans_stamp": f"scan(s) stamped outside {limits.TIMESTAMP.describe()}",
        "observations_rssi": f"observation(s) with RSSI outside {limits.RECORDED_RSSI.describe()}",
        "observations_frequency": f"observation(s) with a frequency outside {limits.FREQUENCY.describe()}",
        "poses": f"pose sample(s) outside {limits.COORDINATE.describe()} or not finite",
    }
    parts = [f"{n} {what[k]}" for k, n in excluded.items() if n]
    return "excluded as impossible (docs/pipeline.md, Valid ranges): " + ", ".join(parts)


@dataclass(frozen=True, eq=False)
class WifiScans:
    """All WiFi scans of a survey, columnar.

    Per scan (n): `stamp_ns` (header stamp = scan end), `start_ns`, `end_ns`.
    Per observation (k, one BSS heard in one scan): `obs_scan` (scan index), `obs_bss` (index into
    `bssids`, which are in first-heard order), `obs_ssid` (index into `ssids`), `obs_freq` (MHz),
    `obs_rssi` (dBm), `obs_seen_ns` (when the BSS was heard; the scan window's midpoint when the
    scanner gave no time). Observations are grouped by scan, in scan order.
    """

    stamp_ns: np.ndarray
    start_ns: np.ndarray
    end_ns: np.ndarray
    obs_scan: np.ndarray
    obs_bss: np.ndarray
    obs_ssid: np.ndarray
    obs_freq: np.ndarray
    obs_rssi: np.ndarray
    obs_seen_ns: np.ndarray
    bssids: tuple[str, ...]
    ssids: tuple[str, ...]
    backends: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())
    excluded: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def n_obs(self) -> int:
        return len(self.obs_scan)

    @classmethod
    def from_records(
        cls,
        scans: Iterable[tuple[int, int, int, Iterable[tuple[str, str, int, float, int]]]],
        backends: tuple[str, ...] = (),
    ) -> WifiScans:
        """Build from (stamp_ns, start_ns, end_ns, [(bssid, ssid, freq_mhz, rssi_dbm, seen_ns), ...]).

        A BSS listed twice in one scan keeps its latest observation; `seen_ns` <= 0 (unknown)
        becomes the scan window's midpoint (the dwell's middle: the scan end would move every
        label by half a window), said once in a note. Impossible values (`pipeline.limits`: a
        scan stamped before the epoch, an RSSI outside RECORDED_RSSI, a frequency in no WiFi
        band) are left out and counted in `excluded` ({"scans_stamp", "observations_rssi",
        "observations_frequency"}) and a note.
        """
        stamp, start, end = [], [], []
        o_scan, o_bss, o_ssid, o_freq, o_rssi, o_seen = [], [], [], [], [], []
        bss_index: dict[str, int] = {}
        ssid_index: dict[str, int] = {}
        unknown_seen = 0
        excluded = dict.fromkeys(EXCLUDED_KEYS, 0)
        for t, t0, t1, bss in scans:
            if not all(limits.TIMESTAMP.contains(v / NS_PER_S) for v in (t, t0, t1)):
                excluded["scans_stamp"] += 1
                continue
            i = len(stamp)
            stamp.append(int(t))
            start.append(int(t0))
            end.append(int(t1))
            latest: dict[str, tuple[str, int, float, int]] = {}
            for bssid, ssid, freq, rssi, seen in bss:
                if not limits.RECORDED_RSSI.contains(rssi):
                    excluded["observations_rssi"] += 1
                    continue
                if not limits.FREQUENCY.contains(freq):
                    excluded["observations_frequency"] += 1
                    continue
                bssid = bssid.lower()
                seen = int(seen)
                if seen <= 0:
                    seen = int(t0) + (int(t1) - int(t0)) // 2
                    unknown_seen += 1
                if bssid not in latest or seen >= latest[bssid][3]:
                    latest[bssid] = (ssid, int(freq), float(rssi), seen)
            for bssid, (ssid, freq, rssi, seen) in latest.items():
                o_scan.append(i)
                o_bss.append(bss_index.setdefault(bssid, len(bss_index)))
                o_ssid.append(ssid_index.setdefault(ssid, len(ssid_index)))
                o_freq.append(freq)
                o_rssi.append(rssi)
                o_seen.append(seen)
        notes = (f"{unknown_seen} observation(s) without a seen time: used the midpoint of their scan's "
                 "window (scan_start…scan_end)",) if unknown_seen else ()
        if any(excluded.values()):
            notes += (excluded_note(excluded),)
        return cls(
            np.asarray(stamp, dtype=np.int64),
            np.asarray(start, dtype=np.int64),
            np.asarray(end, dtype=np.int64),
            np.asarray(o_scan, dtype=np.int64),
            np.asarray(o_bss, dtype=np.int64),
            np.asarray(o_ssid, dtype=np.int64),
            np.asarray(o_freq, dtype=np.int64),
            np.asarray(o_rssi, dtype=float),
            np.asarray(o_seen, dtype=np.int64),
            tuple(bss_index),
            tuple(ssid_index),
            tuple(backends),
            notes,
            excluded,
        )

    def observations(self) -> list[dict[str, float]]:
        """Per scan, what it heard: {bssid: dBm} (empty for a scan that heard nothing)."""
        out: list[dict[str, float]] = [{} for _ in range(len(self))]
        for scan, bss, rssi in zip(self.obs_scan.tolist(), self.obs_bss.tolist(), self.obs_rssi.tolist(),
                                   strict=True):
            out[scan][self.bssids[bss]] = float(rssi)
        return out

    def frame(self) -> pd.DataFrame:
        """One row per observation: scan, scan_start_ns, scan_end_ns, bssid, ssid, frequency_mhz,
        rssi_dbm, seen_ns."""
        return pd.DataFrame(
            {
                "scan": self.obs_scan,
                "scan_start_ns": self.start_ns[self.obs_scan],
                "scan_end_ns": self.end_ns[self.obs_scan],
                "bssid": np.asarray(self.bssids, dtype=object)[self.obs_bss] if self.n_obs else [],
                "ssid": np.asarray(self.ssids, dtype=object)[self.obs_ssid] if self.n_obs else [],
                "frequency_mhz": self.obs_freq,
                "rssi_dbm": self.obs_rssi,
                "seen_ns": self.obs_seen_ns,
            }
        )


def read_wifi(bag: Bag, topic: str = WIFI_TOPIC) -> WifiScans:
    """The bag's WiFi scans; BagError naming what is missing when there are none."""
    if topic not in bag.info.topics:
        raise BagError(f"bag {bag.path} has no {topic} (topics: {bag.info.topic_list()})")
    if bag.msgtype(topic) != schema.WIFI_SCAN:
        raise BagError(f"bag {bag.path}: {topic} is {bag.msgtype(topic)}, expected {schema.WIFI_SCAN}")
    records = []
    backends: set[str] = set()
    for _, mtype, _, raw in bag.raw_messages([topic]):
        try:
            stamp, start, end, backend, bss = decode_wifi_scan_cdr(raw)
        except _FAST_ERRORS:  # not plain little-endian CDR: the full deserializer
            msg = bag.deserialize(topic, mtype, raw)
            stamp, start, end, backend = (_ns(msg.header.stamp), _ns(msg.scan_start), _ns(msg.scan_end),
                                          msg.backend)
            bss = [(b.bssid, b.ssid, b.frequency_mhz, b.rssi_dbm, _ns(b.seen)) for b in msg.bss]
        backends.add(backend)
        records.append((stamp, start, end, bss))
    if not records:
        raise BagError(f"bag {bag.path}: {topic} has no messages")
    records.sort(key=lambda r: r[0])
    scans = WifiScans.from_records(records, tuple(sorted(backends)))
    if scans.n_obs == 0 and any(scans.excluded.values()):
        raise BagError(f"bag {bag.path}: no usable WiFi observation on {topic}; {scans.notes[-1]}")
    return scans


class SurveyEventRecord(NamedTuple):
    """One /survey/event: header stamp, kind, label, position in `map` (NaN if none), data JSON."""

    stamp_ns: int
    kind: str
    label: str
    x: float
    y: float
    data: str


def read_survey_events(bag: Bag, kinds: Iterable[str] | None = None) -> list[SurveyEventRecord]:
    """The bag's survey events (of `kinds`, default all) by stamp; [] when the bag has no
    /survey/event of our SurveyEvent type (a foreign bag)."""
    if bag.msgtype(EVENT_TOPIC) != schema.SURVEY_EVENT:
        return []
    wanted = None if kinds is None else set(kinds)
    out = []
    for m in bag.messages([EVENT_TOPIC]):
        e = m.msg
        if wanted is None or e.kind in wanted:
            out.append(SurveyEventRecord(_ns(e.header.stamp), e.kind, e.label, float(e.x), float(e.y),
                                         e.data))
    return sorted(out, key=lambda r: r.stamp_ns)


# --- fast CDR decoding of poses, tf and WiFi scans --------------------------------------------
# rosbags' deserializer builds a dataclass tree per message (~20–60 µs for an Odometry; ~1 ms for
# a WifiScan of 30 BSSs); an hour of 100 Hz ground truth is 360,000 messages. These read the few
# fields the pipeline needs straight from little-endian CDR (ROS 2's default), several times
# faster; anything else raises and the caller falls back to the full deserializer. Alignment in
# CDR is relative to the end of the 4-byte encapsulation header.
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_POSE7 = struct.Struct("<7d")  # position x, y, z + orientation x, y, z, w (or translation + rotation)
_FAST_ERRORS = (struct.error, ValueError, IndexError, UnicodeDecodeError)


def _cdr_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos += -(pos - 4) % 4
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n == 0 or pos + n > len(buf):
        raise ValueError("bad CDR string")
    return buf[pos:pos + n - 1].decode(), pos + n  # n counts the terminating NUL


def _cdr_header(buf: bytes, pos: int) -> tuple[int, str, int]:
    pos += -(pos - 4) % 4
    sec, nsec = _TIME.unpack_from(buf, pos)
    frame, pos = _cdr_string(buf, pos + 8)
    return sec * NS_PER_S + nsec, frame, pos


def _le_cdr(raw: bytes | memoryview) -> bytes:
    buf = bytes(raw)
    if len(buf) < 4 or buf[0] != 0 or buf[1] != 1:
        raise ValueError("not little-endian CDR")
    return buf


def decode_pose_cdr(msgtype: str, raw: bytes | memoryview) -> tuple[int, str, float, float, float, float,
                                                                     float, float]:
    """(stamp ns, frame_id, x, y, qx, qy, qz, qw) of an Odometry, PoseStamped or
    PoseWithCovarianceStamped message in little-endian CDR (ValueError/struct.error otherwise)."""
    buf = bytes(raw)
    lay = pose_layout(msgtype, buf)
    sec, nsec = _TIME.unpack_from(buf, lay.stamp_at)
    x, y, _z, qx, qy, qz, qw = _POSE7.unpack_from(buf, lay.pose_at)
    return sec * NS_PER_S + nsec, lay.key[0], x, y, qx, qy, qz, qw


def decode_tf_cdr(raw: bytes | memoryview) -> list[tuple[int, str, str, float, float, float, float, float,
                                                          float]]:
    """[(stamp ns, parent, child, x, y, qx, qy, qz, qw), ...] of a tf2_msgs/TFMessage in
    little-endian CDR (ValueError/struct.error otherwise)."""
    buf = _le_cdr(raw)
    (count,) = _U32.unpack_from(buf, 4)
    if count > len(buf) // 64:  # a TransformStamped takes at least 64 bytes
        raise ValueError("bad TFMessage length")
    out = []
    pos = 8
    for _ in range(count):
        stamp, parent, pos = _cdr_header(buf, pos)
        child, pos = _cdr_string(buf, pos)
        pos += -(pos - 4) % 8
        x, y, _z, qx, qy, qz, qw = _POSE7.unpack_from(buf, pos)
        pos += _POSE7.size
        out.append((stamp, parent, child, x, y, qx, qy, qz, qw))
    return out


@dataclass(frozen=True)
class _Layout:
    """Where the fields sit in messages of one byte length whose `checks` byte ranges match."""

    length: int
    checks: tuple[tuple[int, int, bytes], ...]  # (start, end, bytes): what fixes the layout
    stamp_at: int  # offset of the int32 sec / uint32 nanosec pair
    pose_at: int  # offset of the 7 float64 (x, y, z, qx, qy, qz, qw)
    key: tuple[str, ...]  # the frame names


_FIELDS = np.dtype([("sec", "<i4"), ("nsec", "<u4"), ("pose", "<f8", (7,))])


class PoseBatch:
    """Decodes many pose-bearing messages at once.

    Messages of one topic nearly always share a byte layout (same frame strings, same length), so
    their stamps and poses sit at fixed offsets: those are read with numpy in one go. A message
    matching no known layout is parsed once by `layout_of` (which raises for anything but plain
    little-endian CDR, e.g. big-endian; those go through `fallback`, the full deserializer).
    """

    def __init__(self, layout_of: Callable[[bytes], _Layout],
                 fallback: Callable[[bytes], list[tuple[tuple[str, ...], int, tuple[float, ...]]]]) -> None:
        self._layout_of = layout_of
        self._fallback = fallback
        self._layouts: list[_Layout] = []
        self._groups: dict[_Layout, tuple[list[int], list[bytes]]] = {}
        self._single: list[tuple[int, tuple[str, ...], int, tuple[float, ...]]] = []
        self._n = 0

    def add(self, raw: bytes | memoryview) -> None:
        raw = bytes(raw)
        i = self._n
        self._n += 1
        for lay in self._layouts:
            if len(raw) == lay.length and raw[:2] == b"\x00\x01" and all(
                    raw[a:b] == ref for a, b, ref in lay.checks):
                break
        else:
            try:
                lay = self._layout_of(raw)
            except _FAST_ERRORS:
                self._single.extend((i, key, stamp, vals) for key, stamp, vals in self._fallback(raw))
                return
            self._layouts.append(lay)
            self._groups[lay] = ([], [])
        idx, fields = self._groups[lay]
        idx.append(i)
        # Keep only the 8 stamp + 56 pose bytes (an Odometry is ~700 bytes; 360,000 of them add up).
        fields.append(raw[lay.stamp_at:lay.stamp_at + 8] + raw[lay.pose_at:lay.pose_at + 56])

    def result(self) -> list[tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]]:
        """[(frame names, message index (k,), stamps ns (k,), values (k, 7)), ...] per layout."""
        out = []
        for lay, (idx, fields) in self._groups.items():
            rec = np.frombuffer(b"".join(fields), dtype=_FIELDS)
            stamps = rec["sec"].astype(np.int64) * NS_PER_S + rec["nsec"].astype(np.int64)
            out.append((lay.key, np.asarray(idx), stamps, rec["pose"].astype(float)))
        for i, key, stamp, vals in self._single:
            out.append((key, np.array([i]), np.array([stamp], dtype=np.int64), np.array([vals], dtype=float)))
        return out


def pose_layout(msgtype: str, raw: bytes) -> _Layout:
    """The layout of an Odometry/PoseStamped/PoseWithCovarianceStamped message (key: frame_id)."""
    if msgtype not in POSE_TYPES:
        raise ValueError(f"not a pose type: {msgtype}")
    buf = _le_cdr(raw)
    _, frame, pos = _cdr_header(buf, 4)
    if msgtype == schema.ODOMETRY:
        _, pos = _cdr_string(buf, pos)
    pos += -(pos - 4) % 8
    if pos + 56 > len(buf):
        raise ValueError("short pose message")
    return _Layout(len(buf), ((12, pos, buf[12:pos]),), 4, pos, (frame,))


def tf_layout(raw: bytes) -> _Layout:
    """The layout of a TFMessage with exactly one transform (key: parent, child)."""
    buf = _le_cdr(raw)
    (count,) = _U32.unpack_from(buf, 4)
    if count != 1:
        raise ValueError("not a single-transform TFMessage")
    _, parent, pos = _cdr_header(buf, 8)
    child, pos = _cdr_string(buf, pos)
    pos += -(pos - 4) % 8
    if pos + 56 > len(buf):
        raise ValueError("short TFMessage")
    return _Layout(len(buf), ((4, 8, buf[4:8]), (16, pos, buf[16:pos])), 8, pos, (parent, child))


_BSS_TAIL = struct.Struct("<IhxxiI")  # frequency_mhz, rssi_dbm, (pad to 4), seen sec, nanosec


def decode_wifi_scan_cdr(raw: bytes | memoryview) -> tuple[int, int, int, str,
                                                           list[tuple[str, str, int, int, int]]]:
    """(stamp, scan_start, scan_end ns, backend, [(bssid, ssid, freq, rssi, seen ns), ...]) of a
    wifi_survey_msgs/WifiScan in little-endian CDR (ValueError/struct.error otherwise)."""
    buf = _le_cdr(raw)
    stamp, _frame, pos = _cdr_header(buf, 4)
    pos += -(pos - 4) % 4
    s0, n0, s1, n1 = struct.unpack_from("<iIiI", buf, pos)
    _iface, pos = _cdr_string(buf, pos + 16)
    backend, pos = _cdr_string(buf, pos)
    pos += -(pos - 4) % 4
    (nfreq,) = _U32.unpack_from(buf, pos)
    pos += 4 + 4 * nfreq
    (count,) = _U32.unpack_from(buf, pos)
    pos += 4
    if count > len(buf) // 20:  # a WifiBss takes at least 20 bytes
        raise ValueError("bad WifiScan length")
    bss = []
    for _ in range(count):
        bssid, pos = _cdr_string(buf, pos)
        ssid, pos = _cdr_string(buf, pos)
        pos += -(pos - 4) % 4
        freq, rssi, sec, nsec = _BSS_TAIL.unpack_from(buf, pos)
        pos += _BSS_TAIL.size
        bss.append((bssid, ssid, freq, rssi, sec * NS_PER_S + nsec))
    return stamp, s0 * NS_PER_S + n0, s1 * NS_PER_S + n1, backend, bss


# --- pose sources ----------------------------------------------------------------------------
PoseSource = Callable[[Bag], Trajectory]


@dataclass(frozen=True)
class _Registered:
    fn: PoseSource
    auto_rank: int | None  # position in "auto" (lower first); None = only when asked by name
    help: str


_POSE_SOURCES: dict[str, _Registered] = {}
# Modules that register pose sources when imported (imported on first use, so that API callers
# get the same sources as the CLI): the refined SLAM trajectory stored with a bag.
POSE_SOURCE_MODULES = ("pipeline.slam.tum",)
_plugins_loaded = False


def _load_pose_source_modules() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for name in POSE_SOURCE_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise


def register_pose_source(name: str, fn: PoseSource, *, auto_rank: int | None = None, help: str = "") -> None:
    """Add a named pose source (`fn(bag) -> Trajectory`, raising BagError when unavailable).

    `auto_rank` places it in the "auto" order (built-ins: tf with map 20, survey 30, foreign
    pose topics 40, tf odometry-only 60, odom 70); a refined SLAM trajectory would take e.g. 10.
    """
    _POSE_SOURCES[name] = _Registered(fn, auto_rank, help)


def pose_source_names() -> list[str]:
    """Named sources (plus "auto" and the generic "topic:/name")."""
    _load_pose_source_modules()
    return ["auto", *_POSE_SOURCES, "topic:<name>", f"{FUSED}:<name>"]


def pose_source_help() -> dict[str, str]:
    """Name → one-line description of every registered pose source."""
    _load_pose_source_modules()
    return {name: reg.help for name, reg in _POSE_SOURCES.items()}


def read_trajectory(bag: Bag, source: str = "auto") -> Trajectory:
    """The trajectory of `base_link` from a named pose source (see `pose_source_names`).

    "auto" ranks the available sources by frame and density (`_auto_trajectory`); its `choice`
    says which it took and why. Pose samples with impossible values are left out (counted in
    `excluded_poses` and a note; see `without_impossible_poses`).
    """
    if source == "auto":
        traj, why = _auto_trajectory(bag)
    else:
        traj, why = _pose_source_trajectory(bag, source), "as asked (--pose-source)"
    traj = without_impossible_poses(traj)
    return replace(traj, choice=describe_choice(traj, why))


def describe_choice(traj: Trajectory, why: str) -> str:
    """One line: the source, its median rate and frame, and why it was taken."""
    return f"{traj.source} ({density(traj).describe()} in {traj.frame}): {why}"


def without_impossible_poses(traj: Trajectory) -> Trajectory:
    """`traj` without samples whose x/y are outside `limits.COORDINATE` or not finite, whose yaw is
    not finite or whose stamp is before the epoch (a pose source's NaN after a SLAM failure, a
    garbage foreign message): interpolating across them would label fingerprints with them."""
    ok = (limits.COORDINATE.ok(traj.x) & limits.COORDINATE.ok(traj.y) & np.isfinite(traj.yaw)
          & (traj.stamps >= 0))
    if ok.all():
        return traj
    n = int((~ok).sum())
    return Trajectory(traj.stamps[ok], traj.x[ok], traj.y[ok], traj.yaw[ok], traj.frame, traj.source,
                      (*traj.notes, excluded_note({"poses": n})), excluded_poses=traj.excluded_poses + n)


def _pose_source_trajectory(bag: Bag, source: str) -> Trajectory:
    _load_pose_source_modules()
    kind, sep, topic = source.partition(":")
    if kind in ("topic", FUSED) and sep:
        if not topic:
            raise BagError(f"pose source {source!r} names no topic (e.g. {kind}:/amcl_pose)")
        traj = pose_topic(bag, topic)
        return traj if kind == "topic" else fused_trajectory(bag, without_impossible_poses(traj))
    if source not in _POSE_SOURCES:
        raise BagError(f"unknown pose source {source!r} (choose from {', '.join(pose_source_names())})")
    return _POSE_SOURCES[source].fn(bag)


def _reason(bag: Bag, name: str, exc: BagError) -> str:
    return f"{name}: {str(exc).removeprefix(f'bag {bag.path}: ')}"


def _load(bag: Bag, fn: PoseSource) -> Trajectory:
    """A source's trajectory as fusion and ranking use it: impossible samples left out first."""
    return without_impossible_poses(fn(bag))


def _ranked_sources() -> list[tuple[str, PoseSource]]:
    _load_pose_source_modules()
    ranked = sorted(((reg.auto_rank, name, reg.fn) for name, reg in _POSE_SOURCES.items()
                     if reg.auto_rank is not None), key=lambda r: (r[0], r[1]))
    return [(name, fn) for _, name, fn in ranked]


def _auto_trajectory(bag: Bag) -> tuple[Trajectory, str]:
    """The "auto" pose source and why: ranked by frame first, then density.

    The first available map-frame source by rank (slam, tf-map, survey, the foreign pose topics)
    is taken when it is dense (`pipeline.posefusion.DENSE_INTERVAL_S`). A sparse one (AMCL at
    0.5 Hz, an imported sparse trajectory) is fused with the bag's dense odometry; without
    odometry the next dense map-frame source is taken, else the sparse one itself. With no
    map-frame source at all: the first odometry source (tf-odom, odom), which drifts.
    """
    reasons: list[str] = []
    loaded: list[Trajectory] = []
    for name, fn in _ranked_sources():
        try:
            traj = _load(bag, fn)
        except BagError as exc:
            reasons.append(_reason(bag, name, exc))
            continue
        first_map = not is_odometry_frame(traj.frame) and all(is_odometry_frame(t.frame) for t in loaded)
        if first_map and density(traj).dense:
            skipped = f" ({len(reasons)} higher-ranked unavailable)" if reasons else ""
            return traj, f"the first map-frame source by rank, dense{skipped}"
        loaded.append(traj)
    if not loaded:
        raise BagError(f"bag {bag.path} has no usable pose source ({'; '.join(reasons)}; "
                       f"topics: {bag.info.topic_list()})")
    maps = [t for t in loaded if not is_odometry_frame(t.frame)]
    odoms = [t for t in loaded if is_odometry_frame(t.frame)]
    if not maps:
        return odoms[0], "no map-frame pose in the bag (slam, tf-map, survey, pose topics): odometry only"
    fix = maps[0]
    fix_d = density(fix)
    odom = _densest(odoms)
    failed = ""
    if odom is not None and density(odom).interval_s < fix_d.interval_s:
        try:
            fused = fuse(_without_frame_notes(odom), fix)
        except BagError as exc:
            failed = "; fusing it failed: " + _reason(bag, FUSED, exc).removeprefix(f"{FUSED}: ")
        else:
            return fused, (f"{fix.source} is a sparse {fix.frame} pose ({fix_d.describe()}), fused with the "
                           f"dense odometry {odom.source} ({density(odom).describe()})")
    dense = next((t for t in maps[1:] if density(t).dense), None)
    if dense is not None:
        return dense, (f"{fix.source} is sparse ({fix_d.describe()}) with no odometry to fuse it "
                       f"with{failed}; the first dense map-frame source")
    return fix, (f"the first map-frame source, sparse ({fix_d.describe()}), no denser odometry to fuse it "
                 f"with{failed}")


def _densest(trajectories: list[Trajectory]) -> Trajectory | None:
    """The first dense one, else the one with the shortest median interval (None for none)."""
    if not trajectories:
        return None
    return next((t for t in trajectories if density(t).dense),
                min(trajectories, key=lambda t: density(t).interval_s))


def dense_odometry(bag: Bag) -> Trajectory:
    """The bag's odometry for fusion: tf odom->base_link or /odom, the first dense one (else the
    denser); BagError when it has neither."""
    found, reasons = [], []
    for name, fn in (("tf-odom", _tf_odom), ("odom", _odom)):
        try:
            found.append(_load(bag, fn))
        except BagError as exc:
            reasons.append(_reason(bag, name, exc))
            continue
        if density(found[-1]).dense:
            break
    odom = _densest(found)
    if odom is None:
        raise BagError(f"bag {bag.path}: no odometry to fuse with ({'; '.join(reasons)})")
    return odom


def fused_trajectory(bag: Bag, fixes: Trajectory) -> Trajectory:
    """`fixes` (sparse poses in a map frame) fused with the bag's dense odometry (`pipeline.posefusion`)."""
    if is_odometry_frame(fixes.frame):
        raise BagError(f"bag {bag.path}: {fixes.source} is in {fixes.frame}, not a map frame: nothing to "
                       "fuse with odometry")
    return fuse(_without_frame_notes(dense_odometry(bag)), fixes)


def _without_frame_notes(odometry: Trajectory) -> Trajectory:
    """Odometry without `tf_trajectory`'s "poses are odometry only" notes, untrue once fused."""
    return replace(odometry, notes=tuple(n for n in odometry.notes if not n.startswith(_ODOMETRY_ONLY_NOTES)))


def _fused_first_map_pose(bag: Bag) -> Trajectory:
    """"fused": the first map-frame fix source (slam, pose topics, survey) fused with odometry."""
    reasons = []
    for name in (SLAM_SOURCE, *(f"topic:{t}" for t in FOREIGN_POSE_TOPICS), "survey"):
        if name not in _POSE_SOURCES:
            continue
        try:
            fixes = _load(bag, _POSE_SOURCES[name].fn)
        except BagError as exc:
            reasons.append(_reason(bag, name, exc))
            continue
        if not is_odometry_frame(fixes.frame):
            return fused_trajectory(bag, fixes)
        reasons.append(f"{name}: in {fixes.frame}")
    raise BagError(f"bag {bag.path}: no map-frame pose to fuse with odometry ({'; '.join(reasons)}; "
                   f"name one with --pose-source {FUSED}:/TOPIC)")


def _pose_of(msgtype: str, msg: Any) -> Any:
    if msgtype == schema.POSE_STAMPED:
        return msg.pose
    return msg.pose.pose  # Odometry and PoseWithCovarianceStamped


def pose_topic(bag: Bag, topic: str, source: str | None = None) -> Trajectory:
    """Poses from an Odometry, PoseStamped or PoseWithCovarianceStamped topic (header stamps)."""
    msgtype = bag.msgtype(topic)
    if msgtype is None:
        raise BagError(f"bag {bag.path}: no {topic}")
    if msgtype not in POSE_TYPES:
        raise BagError(f"bag {bag.path}: {topic} is {msgtype}, not a pose type ({', '.join(POSE_TYPES)})")
    def full(raw: bytes) -> list[tuple[tuple[str, ...], int, tuple[float, ...]]]:
        msg = bag.deserialize(topic, msgtype, raw)
        pose = _pose_of(msgtype, msg)
        p, o = pose.position, pose.orientation
        return [((msg.header.frame_id,), _ns(msg.header.stamp), (p.x, p.y, p.z, o.x, o.y, o.z, o.w))]

    batch = PoseBatch(lambda raw: pose_layout(msgtype, raw), full)
    for _, _, _, raw in bag.raw_messages([topic]):
        batch.add(raw)
    parts = batch.result()
    if not parts:
        raise BagError(f"bag {bag.path}: {topic} has no messages")
    idx = np.concatenate([p[1] for p in parts])
    order = np.argsort(idx, kind="stable")  # back to bag order (repeated stamps: the later wins)
    stamps = np.concatenate([p[2] for p in parts])[order]
    vals = np.concatenate([p[3] for p in parts])[order]
    frame = max(parts, key=lambda p: int(p[1].max()))[0][0].lstrip("/")  # the last message's frame
    yaw = yaw_from_quaternion(vals[:, 3], vals[:, 4], vals[:, 5], vals[:, 6])
    return Trajectory.build(stamps, vals[:, 0], vals[:, 1], yaw, frame, source or f"topic:{topic}")


def _named_topic(topic: str, name: str) -> PoseSource:
    def source(bag: Bag) -> Trajectory:
        return pose_topic(bag, topic, name)
    return source


# --- tf --------------------------------------------------------------------------------------
@dataclass
class _Edge:
    """One (parent, child) transform's samples: stamps (k,) ns, x, y (k,), q (k, 4)."""

    stamps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    static: bool = False

    def trajectory(self, parent: str, child: str) -> Trajectory:
        yaw = yaw_from_quaternion(self.q[:, 0], self.q[:, 1], self.q[:, 2], self.q[:, 3])
        return Trajectory.build(self.stamps, self.x, self.y, yaw, parent, f"tf:{parent}->{child}")


def _tf_full(bag: Bag, topic: str, msgtype: str) -> Callable[[bytes], list]:
    """Decoder of any TFMessage: the CDR fast path for several transforms, else rosbags."""
    def decode(raw: bytes) -> list[tuple[tuple[str, ...], int, tuple[float, ...]]]:
        try:
            rows = decode_tf_cdr(raw)
        except _FAST_ERRORS:
            msg = bag.deserialize(topic, msgtype, raw)
            rows = [(_ns(tr.header.stamp), tr.header.frame_id, tr.child_frame_id, tr.transform.translation.x,
                     tr.transform.translation.y, tr.transform.rotation.x, tr.transform.rotation.y,
                     tr.transform.rotation.z, tr.transform.rotation.w) for tr in msg.transforms]
        return [((parent, child), stamp, (x, y, 0.0, qx, qy, qz, qw))
                for stamp, parent, child, x, y, qx, qy, qz, qw in rows]
    return decode


def read_tf_edges(bag: Bag) -> dict[tuple[str, str], _Edge]:
    """Every (parent, child) transform of /tf and /tf_static (frame names without a leading '/').

    A transform on /tf_static is static: its latest value holds for all times. Read once per open
    bag ("auto" may try tf-map and tf-odom).
    """
    if bag.tf_edges_cache is None:
        bag.tf_edges_cache = _read_tf_edges(bag)
    return bag.tf_edges_cache


def _read_tf_edges(bag: Bag) -> dict[tuple[str, str], _Edge]:
    chunks: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = defaultdict(list)
    static: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for topic in ("/tf", "/tf_static"):
        if not bag.has(topic):
            continue
        msgtype = bag.msgtype(topic) or schema.TF_MESSAGE
        batch = PoseBatch(tf_layout, _tf_full(bag, topic, msgtype))
        for _, _, _, raw in bag.raw_messages([topic]):
            batch.add(raw)
        for (parent, child), idx, stamps, vals in batch.result():
            key = (parent.lstrip("/"), child.lstrip("/"))
            if topic == "/tf_static":
                last = int(np.argmax(idx))
                if key not in static or int(idx[last]) > int(static[key][0][0]):
                    static[key] = (idx[last:last + 1], stamps[last:last + 1], vals[last:last + 1])
            else:
                chunks[key].append((idx, stamps, vals))
    edges: dict[tuple[str, str], _Edge] = {}
    for key, parts in chunks.items():
        idx = np.concatenate([p[0] for p in parts])
        order = np.argsort(idx, kind="stable")  # bag order (repeated stamps: the later wins)
        stamps = np.concatenate([p[1] for p in parts])[order]
        vals = np.concatenate([p[2] for p in parts])[order]
        edges[key] = _Edge(stamps, vals[:, 0], vals[:, 1], vals[:, 3:7])
    for key, (_, stamps, vals) in static.items():
        edges[key] = _Edge(stamps, vals[:, 0], vals[:, 1], vals[:, 3:7], static=True)
    return edges


def _frame_path(edges: Iterable[tuple[str, str]], root: str, leaf: str) -> list[tuple[str, str, bool]] | None:
    """Edges from root to leaf as (parent, child, forward) — forward False means use the inverse."""
    nbrs: dict[str, list[tuple[str, tuple[str, str, bool]]]] = defaultdict(list)
    for parent, child in edges:
        nbrs[parent].append((child, (parent, child, True)))
        nbrs[child].append((parent, (parent, child, False)))
    prev: dict[str, tuple[str, tuple[str, str, bool]] | None] = {root: None}
    todo = deque([root])
    while todo:
        frame = todo.popleft()
        if frame == leaf:
            path: list[tuple[str, str, bool]] = []
            while prev[frame] is not None:
                frame, step = prev[frame]  # type: ignore[misc]
                path.append(step)
            return path[::-1]
        for nxt, step in nbrs[frame]:
            if nxt not in prev:
                prev[nxt] = (frame, step)
                todo.append(nxt)
    return None


def compose_tf_chain(
    edges: dict[tuple[str, str], _Edge], root: str, leaf: str, source: str = "tf"
) -> Trajectory | None:
    """The pose of `leaf` in `root` through the tf tree, or None when they are not connected.

    Sampled at the stamps of the busiest dynamic edge of the chain (normally odom→base_link);
    the other dynamic edges (map→odom) are interpolated there and held at their first/last
    value outside their own stamps, as a slowly varying correction; static edges are constant.
    """
    path = _frame_path(edges, root, leaf)
    if not path:
        return None
    dynamic = [(p, c) for p, c, _ in path if not edges[(p, c)].static]
    if not dynamic:
        return None
    ref_key = max(dynamic, key=lambda k: len(edges[k].stamps))
    ref = edges[ref_key].trajectory(*ref_key)
    t = ref.stamps
    notes: list[str] = []
    pose = (np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t)))
    for parent, child, forward in path:
        edge = edges[(parent, child)]
        if (parent, child) == ref_key:
            step = (ref.x, ref.y, ref.yaw)
        else:
            traj = edge.trajectory(parent, child)
            if len(traj) == 0:
                return None
            step = traj.hold(t)
            held = max(traj.start_ns - t[0], t[-1] - traj.end_ns, 0) / NS_PER_S
            if not edge.static and held > HOLD_NOTE_S:
                notes.append(f"{parent}->{child} held {held:.1f} s beyond its stamps")
        pose = compose(pose, step if forward else invert(step))
    return Trajectory(t, pose[0], pose[1], pose[2], root, source, tuple(notes))


# How tf_trajectory's "odometry only" notes begin (dropped once the odometry is fused into map).
_ODOMETRY_ONLY_NOTES = (f"no {schema.MAP_FRAME}->", "odometry only (frame ")


def tf_trajectory(bag: Bag, roots: tuple[str, ...] = (schema.MAP_FRAME, schema.ODOM_FRAME)) -> Trajectory:
    """base_link in the first of `roots` that /tf connects it to.

    The default gives map→odom→base_link, or odom→base_link (with a note saying so) when the
    bag has no map→odom.
    """
    if not (bag.has("/tf") or bag.has("/tf_static")):
        raise BagError(f"bag {bag.path}: no /tf")
    edges = read_tf_edges(bag)
    for root in roots:
        for leaf in BASE_FRAME_CANDIDATES:
            name = "tf" if root == schema.MAP_FRAME else "tf-odom"
            traj = compose_tf_chain(edges, root, leaf, name)
            if traj is not None and len(traj):
                if root != schema.MAP_FRAME:
                    if _frame_path(edges, schema.MAP_FRAME, leaf) is None:
                        note = f"no {schema.MAP_FRAME}->{root} in /tf: poses are odometry only (frame {root})"
                    else:
                        note = f"odometry only (frame {root}), as asked, although /tf has {schema.MAP_FRAME}"
                    traj = Trajectory(traj.stamps, traj.x, traj.y, traj.yaw, traj.frame, traj.source,
                                      (note, *traj.notes))
                return traj
    have = ", ".join(f"{p}->{c}" for p, c in sorted(edges)) or "none"
    want = " or ".join(f"{r}->...->{schema.BASE_FRAME}" for r in roots)
    raise BagError(f"bag {bag.path}: /tf has no chain {want} (transforms: {have})")


def _tf_map(bag: Bag) -> Trajectory:
    return tf_trajectory(bag, (schema.MAP_FRAME,))


def _tf_odom(bag: Bag) -> Trajectory:
    return tf_trajectory(bag, (schema.ODOM_FRAME,))


def _tf_any(bag: Bag) -> Trajectory:
    return tf_trajectory(bag)


def _odom(bag: Bag) -> Trajectory:
    return pose_topic(bag, "/odom", "odom")


register_pose_source("tf", _tf_any, help="/tf map->odom->base_link (odom->base_link if no map->odom)")
register_pose_source("tf-map", _tf_map, auto_rank=20, help="/tf map->odom->base_link only")
register_pose_source("survey", _named_topic("/survey/pose", "survey"), auto_rank=30,
                     help="/survey/pose (PoseStamped, the live best pose)")
for _rank, _topic in enumerate(FOREIGN_POSE_TOPICS, start=40):
    register_pose_source(f"topic:{_topic}", _named_topic(_topic, f"topic:{_topic}"), auto_rank=_rank,
                         help=f"{_topic} (AMCL / slam_toolbox / cartographer)")
register_pose_source("tf-odom", _tf_odom, auto_rank=60, help="/tf odom->base_link (odometry only)")
register_pose_source("odom", _odom, auto_rank=70, help="/odom (nav_msgs/Odometry)")
register_pose_source(FUSED, _fused_first_map_pose,
                     help="a sparse map-frame pose (the slam sidecar, AMCL/slam_toolbox topics, "
                     "/survey/pose) fused with dense odometry; fused:/NAME fuses that topic (e.g. "
                     "motion capture)")
register_pose_source("ground_truth", _named_topic(GROUND_TRUTH_TOPIC, "ground_truth"),
                     help="/sim/ground_truth (simulator only; for scoring, never chosen by auto)")


def read_ground_truth(bag: Bag) -> Trajectory | None:
    """The simulator's true trajectory, or None when the bag has none."""
    return pose_topic(bag, GROUND_TRUTH_TOPIC, "ground_truth") if bag.has(GROUND_TRUTH_TOPIC) else None
