"""SQLite's logs beside a bag's `.db3`: what rosbags' reader does not see, and a private copy that does.

rosbags opens every `.db3` with `immutable=1` (no locks, no log files). A database left by a
crash in WAL mode (our recorder's, or rosbag2's resilient preset) keeps every transaction
committed since the last checkpoint in `<db>-wal`; a torn transaction in rollback-journal mode
leaves a hot `<db>-journal` whose original pages must be written back. Read in place, the first
silently loses the tail of the survey (a killed 20-scan survey exported 10 scans) and the second
reads half-written pages.

* `pending_log(db)` — which of the two lies beside a database (None: the file is all there is).
* `applied_copy(db, into)` — the database and its log copied into a private directory, where
  SQLite applies the log (WAL checkpoint, or journal rollback) and leaves one self-contained file.
  The user's files are only read: the bag may be on a read-only medium, and `recover` is the one
  command that repairs a bag in place.
* `message_count(db)` — rows in `messages`, read the way rosbags reads (immutable).
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from pipeline.errors import BagError

WAL = "wal"
JOURNAL = "journal"
_WAL_HEADER_BYTES = 32  # a WAL holding no frame is just its header
_JOURNAL_MAGIC = bytes.fromhex("d9d505f920a163d7")  # a hot rollback journal starts with it


def log_path(db: Path, kind: str) -> Path:
    """`<db>-wal` or `<db>-journal`."""
    return db.with_name(f"{db.name}-{kind}")


def pending_log(db: Path) -> str | None:
    """WAL when `<db>-wal` holds frames, JOURNAL when `<db>-journal` is hot, else None."""
    wal = log_path(db, WAL)
    if wal.is_file() and wal.stat().st_size > _WAL_HEADER_BYTES:
        return WAL
    journal = log_path(db, JOURNAL)
    if journal.is_file():
        with journal.open("rb") as fh:
            if fh.read(len(_JOURNAL_MAGIC)) == _JOURNAL_MAGIC:
                return JOURNAL
    return None


def _connect_immutable(db: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"{db.resolve().as_uri()}?immutable=1", uri=True)


def message_count(db: Path) -> int:
    """Rows of the `messages` table as an immutable reader (rosbags) sees them."""
    conn = _connect_immutable(db)
    try:
        return int(conn.execute("SELECT count(*) FROM messages").fetchone()[0])
    finally:
        conn.close()


def applied_copy(db: Path, into: Path) -> Path:
    """Copy `db` and its pending log into directory `into` and let SQLite apply the log there.

    Returns the copy (a single file holding every committed transaction).

    Raises:
        OSError: the copy could not be written (e.g. no space in `into`).
        BagError: SQLite could not apply the log (a damaged database or log).
    """
    kind = pending_log(db)
    target = into / db.name
    shutil.copyfile(db, target)
    if kind is not None:
        shutil.copyfile(log_path(db, kind), log_path(target, kind))
    try:
        conn = sqlite3.connect(target)
        try:
            if kind == WAL:
                # TRUNCATE: every committed frame into the database file, the WAL emptied.
                conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
            else:  # any read makes SQLite roll a hot journal back first
                conn.execute("SELECT count(*) FROM sqlite_master").fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        raise BagError(f"{db}: SQLite cannot apply its {kind} ({exc})") from None
    return target
