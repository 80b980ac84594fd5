"""The bag recorder: rosbag2 (sqlite3 or MCAP) written by one writer thread, crash tolerant.

Sensor callbacks call `BagRecorder.write`, which serializes the message (microseconds) and puts
the bytes on an unbounded queue: callbacks never wait for the disk, and no message is dropped
(`counts()` reports enqueued vs written per topic). The writer thread owns the rosbags `Writer`
(sqlite3 connections are bound to their thread) and makes what it wrote durable every
`commit_period_s`:

* sqlite3 (default): rosbags keeps one transaction open until close, so a kill would lose the
  whole survey. The writer switches the database to WAL with `synchronous=FULL` and commits
  through the writer's own connection every period; at close it returns to the rollback journal
  (`journal_mode=DELETE`) so the finished `.db3` is exactly what rosbags/ROS 2 Humble expect.
* MCAP: rosbags closes a chunk only every 1 MiB; the writer closes the chunk and flushes + fsyncs
  every period, so a crash loses at most the last period and the footer/summary.

Either way a crash leaves no `metadata.yaml`: `robot.core.recovery.recover_bag` rebuilds it (and, for
MCAP, rewrites the file with a proper summary). See docs/recording.md for the why.
"""

from __future__ import annotations

import collections
import contextlib
import os
import sqlite3
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from pipeline import schema
from pipeline.errors import BagError, InputError

STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
DEFAULT_VERSION = 8  # ROS 2 Humble reads v8 (v9 QoS lists break its yaml-cpp parser)
DEFAULT_COMMIT_PERIOD_S = 0.5

# ROS 2 writes "infinite" QoS durations like this (seen in Humble-recorded bags).
_INFINITE = QosTime(9223372036, 854775807)


def _qos(durability: QosDurability) -> Qos:
    return Qos(
        QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, durability, _INFINITE, _INFINITE,
        QosLiveliness.AUTOMATIC, _INFINITE, False,
    )


VOLATILE_QOS = _qos(QosDurability.VOLATILE)
# /tf_static is latched in ROS (transient local): late subscribers of `ros2 bag play` get it.
TRANSIENT_LOCAL_QOS = _qos(QosDurability.TRANSIENT_LOCAL)


def topic_qos(topic: str) -> list[Qos]:
    """The QoS profile our recorder offers for a topic (as a ROS 2 publisher would)."""
    return [TRANSIENT_LOCAL_QOS if topic == "/tf_static" else VOLATILE_QOS]


@dataclass
class RecorderCounts:
    """Enqueued vs written messages per topic (equal after a clean close: nothing dropped)."""

    enqueued: dict[str, int] = field(default_factory=dict)
    written: dict[str, int] = field(default_factory=dict)
    bytes_enqueued: int = 0
    commits: int = 0
    rejected: int = 0  # handed over after the writer had failed (never queued)

    @property
    def total_enqueued(self) -> int:
        return sum(self.enqueued.values())

    @property
    def total_written(self) -> int:
        return sum(self.written.values())


_POLL_S = 0.01  # writer thread: how long to wait for new messages when the queue is empty


class BagRecorder:
    """Record messages to a new rosbag2 directory from any thread.

    Args:
        path: The bag directory to create (must not exist).
        storage: "sqlite3" (default, Humble's default storage) or "mcap".
        version: rosbag2 metadata version (8 by default, for ROS 2 Humble).
        commit_period_s: Durability period in wall seconds (commit / chunk flush + fsync).
        topics: topic → type to register up front (default: every DESIGN.md topic).
        fsync: fsync on every period (power-cut tolerance); tests on tmpfs may turn it off.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "sqlite3",
        version: int = DEFAULT_VERSION,
        commit_period_s: float = DEFAULT_COMMIT_PERIOD_S,
        topics: dict[str, str] | None = None,
        fsync: bool = True,
    ) -> None:
        if storage not in STORAGES:
            raise InputError(f"unknown bag storage {storage!r} (use sqlite3 or mcap)")
        self.path = Path(path).expanduser()
        if self.path.exists():
            raise InputError(f"{self.path} exists already; not overwriting")
        self.storage = storage
        self.version = version
        self.commit_period_s = commit_period_s
        self.topics = dict(schema.TOPICS if topics is None else topics)
        self.fsync = fsync
        self._store = schema.typestore()
        # A deque, not a Queue: appends never wake the writer (which polls), so a producer
        # pays no thread hand-off per message at full sensor rates.
        self._queue: collections.deque[tuple[str, int, bytes]] = collections.deque()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._counts = RecorderCounts(
            enqueued=dict.fromkeys(self.topics, 0), written=dict.fromkeys(self.topics, 0)
        )
        self._thread: threading.Thread | None = None
        self._opened = threading.Event()
        self._error: BaseException | None = None
        self._closed = False

    # ------------------------------------------------------------ producer side
    def open(self) -> BagRecorder:
        """Create the bag and start the writer thread (returns when the bag exists)."""
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        self._opened.wait()
        if self._error is not None:
            raise BagError(f"cannot create bag {self.path}: {self._error}") from self._error
        return self

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize `msg` (a rosbags message of the topic's type) and queue it. Never blocks."""
        data = self._store.serialize_cdr(msg, self.topics[topic])
        self.write_raw(topic, t_ns, bytes(data))

    def write_raw(self, topic: str, t_ns: int, data: bytes) -> None:
        """Queue already serialized CDR bytes."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        if self._error is not None:
            # The writer failed (disk full, I/O error): queueing more would only grow memory.
            # The session sees `error` and stops the recording; callbacks never raise for it.
            with self._lock:
                self._counts.enqueued[topic] += 1
                self._counts.rejected += 1
            return
        with self._lock:
            self._counts.enqueued[topic] += 1
            self._counts.bytes_enqueued += len(data)
        self._queue.append((topic, int(t_ns), data))

    def counts(self) -> RecorderCounts:
        """A copy of the enqueued/written counters."""
        with self._lock:
            return RecorderCounts(
                dict(self._counts.enqueued), dict(self._counts.written),
                self._counts.bytes_enqueued, self._counts.commits, self._counts.rejected,
            )

    @property
    def error(self) -> BaseException | None:
        """Why the writer thread stopped writing (e.g. OSError ENOSPC), or None while healthy."""
        return self._error

    def backlog(self) -> int:
        """Messages queued but not yet written."""
        c = self.counts()
        return c.total_enqueued - c.total_written - c.rejected

    def size_bytes(self) -> int:
        """Bytes on disk in the bag directory now."""
        return bag_size(self.path)

    def close(self) -> RecorderCounts:
        """Write everything queued, close the storage, write metadata.yaml (idempotent)."""
        if self._thread is None or self._closed:
            self._closed = True
            return self.counts()
        self._closed = True
        self._stop.set()
        self._thread.join()
        if self._error is not None:
            raise BagError(f"writing bag {self.path} failed: {self._error}") from self._error
        return self.counts()

    # ------------------------------------------------------------ writer thread
    def _run(self) -> None:
        try:
            writer = Writer(self.path, version=self.version, storage_plugin=STORAGES[self.storage])
            writer.open()
        except Exception as exc:  # reported by open()
            self._error = exc
            self._opened.set()
            return
        try:
            durable = _Durability(writer, self.storage, self.fsync)
            conns = {
                topic: writer.add_connection(
                    topic, msgtype, typestore=self._store, offered_qos_profiles=topic_qos(topic)
                )
                for topic, msgtype in self.topics.items()
            }
            durable.commit()  # topics and definitions are on disk before the first message
            self._opened.set()
            self._loop(writer, conns, durable)
            durable.finish()
            writer.close()
            if self.fsync:  # metadata.yaml and the final database/summary survive a power cut too
                fsync_tree(self.path)
        except BaseException as exc:
            self._error = exc
            self._opened.set()
            with contextlib.suppress(Exception):
                writer.abort()
            with self._lock:  # what could not be written is counted, not kept in memory
                self._counts.rejected += len(self._queue)
                self._queue.clear()

    def _loop(self, writer: Writer, conns: dict[str, Any], durable: _Durability) -> None:
        last_commit = time.monotonic()
        pending = self._queue
        while True:
            stopping = self._stop.is_set()  # read before draining: nothing queued before close is lost
            rows = [pending.popleft() for _ in range(min(len(pending), 2048))]
            if rows:
                write_rows(writer, conns, rows)
                batch: dict[str, int] = {}
                for topic, _, _ in rows:
                    batch[topic] = batch.get(topic, 0) + 1
                with self._lock:
                    for topic, k in batch.items():
                        self._counts.written[topic] += k
            if stopping and not pending:
                return
            if time.monotonic() - last_commit >= self.commit_period_s:
                durable.commit()
                last_commit = time.monotonic()
                with self._lock:
                    self._counts.commits += 1
            if not pending:
                self._stop.wait(_POLL_S)


def write_rows(writer: Writer, conns: dict[str, Any], rows: list[tuple[str, int, bytes]]) -> None:
    """`writer.write` of each (topic, t_ns, data) row, in order. sqlite3 without compression:
    one `executemany` for all rows (the same INSERTs as rosbags' `Sqlite3Writer.write`, a third
    of the writer thread's CPU), with the `Writer`'s own bookkeeping (counts, first/last stamp)
    updated as its `write` would; anything else row by row through `writer.write`."""
    store = writer.storage
    if not (isinstance(store, Sqlite3Writer) and writer.compression_mode == CompressionMode.NONE):
        for topic, t_ns, data in rows:
            writer.write(conns[topic], t_ns, data)
        return
    ids = [conns[topic].id for topic, _, _ in rows]
    store.cursor.executemany(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
        [(cid, t_ns, data) for cid, (_, t_ns, data) in zip(ids, rows, strict=True)],
    )
    counts = writer.counts
    for cid in ids:
        counts[cid] += 1
    stamps = [t_ns for _, t_ns, _ in rows]
    writer.min_timestamp = min(writer.min_timestamp, min(stamps))
    writer.max_timestamp = max(writer.max_timestamp, max(stamps))


class _Durability:
    """Periodic durability for the two storages (uses the rosbags writer's own storage objects)."""

    def __init__(self, writer: Writer, storage: str, fsync: bool) -> None:
        self.writer = writer
        self.storage = storage
        self.fsync = fsync
        self._dir_synced = False
        if storage == "sqlite3":
            conn: sqlite3.Connection = writer.storage.conn  # type: ignore[union-attr]
            conn.commit()
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute(f"PRAGMA synchronous={'FULL' if fsync else 'OFF'}")

    def commit(self) -> None:
        store: Any = self.writer.storage
        if self.fsync and not self._dir_synced:
            # The bag's directory entries (new directory, new files) must be durable too, or a
            # power cut soon after the start could leave fsynced data that no name points to.
            fsync_path(self.writer.path)
            fsync_path(self.writer.path.parent)
            self._dir_synced = True
        if self.storage == "sqlite3":
            store.conn.commit()
        else:
            if store.chunk.bio.tell():
                store.close_chunk()
            store.bio.flush()
            if self.fsync:
                os.fsync(store.bio.fileno())

    def finish(self) -> None:
        """Before rosbags' close: leave WAL so the finished .db3 is a plain rollback-journal file."""
        if self.storage == "sqlite3":
            conn: sqlite3.Connection = self.writer.storage.conn  # type: ignore[union-attr]
            conn.commit()
            conn.execute("PRAGMA journal_mode=DELETE")


def fsync_path(path: Path) -> None:
    """fsync a file, or a directory (its entries: files created or renamed in it). Best effort."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def fsync_tree(path: Path) -> None:
    """fsync every file of a bag directory, then the directory itself (after a clean close)."""
    for p in path.iterdir():
        if p.is_file():
            fsync_path(p)
    fsync_path(path)


def bag_size(path: Path) -> int:
    """Total bytes of the files in a bag directory (0 if it does not exist)."""
    if not path.is_dir():
        return 0
    total = 0
    for p in path.iterdir():
        with contextlib.suppress(OSError):
            total += p.stat().st_size
    return total


def recorded_topics(path: str | Path) -> Iterable[str]:
    """Topics with at least one message in a (closed or recovered) bag."""
    from rosbags.rosbag2 import Reader

    with Reader(Path(path)) as reader:
        return [c.topic for c in reader.connections if c.msgcount]


__all__ = [
    "DEFAULT_COMMIT_PERIOD_S",
    "DEFAULT_VERSION",
    "BagRecorder",
    "RecorderCounts",
    "bag_size",
    "recorded_topics",
    "topic_qos",
]
