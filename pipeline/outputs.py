"""Where a command may write: never onto what it reads (issue 11, item 1).

Every verb that writes files calls `guard_outputs` before it reads or computes anything, with
the files (and directories) it will write and the files and bags it reads. It refuses, in one
line (`InputError`, exit 2), an output that

* is empty (`-o ""`) or holds a NUL byte;
* is one of the run's other outputs (`export -o DIR/aps.csv` would write the CSV and then
  overwrite it with aps.csv);
* is the same file as an input — by path, through a symlink, or as a hard link;
* lies in an input bag's directory (a bag's files are its storage, its metadata, SQLite's
  `-wal`/`-shm`/`-journal` and recover's `.crashed` originals). A verb that stores its results
  with the bag by design (`slam`) names that bag as `store_in_bag`; it may write new files
  there, but never onto one of the bag's own files;
* cannot be written: its nearest existing ancestor is a file, or creating a file there fails
  (probed with a temporary file, because `os.access` says yes to root on e.g. /sys).

`--force` (overwrite an earlier result) never reaches these checks: it is for outputs only.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from pipeline.errors import InputError

BAG_METADATA = "metadata.yaml"
# A bag's storage files: .db3/.mcap (optionally zstd-compressed), SQLite's companion files, and
# the originals `recover` keeps.
_BAG_FILE = re.compile(r"\.(db3|mcap)(\.zstd)?(-wal|-shm|-journal|\.crashed)?$")
SQLITE_COMPANIONS = ("-wal", "-shm", "-journal")


def output_path(value: str | Path, what: str = "output") -> Path:
    """An output option's value as a Path; InputError when it is empty or holds a NUL byte.

    (`Path("")` is ".", the current directory: the emptiness has to be caught on the text.)
    """
    text = os.fspath(value)
    if not text.strip():
        raise InputError(f"{what} path is empty")
    if "\x00" in text:
        raise InputError(f"{what} path contains a NUL byte")
    return Path(text).expanduser()


def is_bag_file(path: Path) -> bool:
    """Whether a file name is one a rosbag2 directory owns (storage, metadata, SQLite logs)."""
    return path.name == BAG_METADATA or bool(_BAG_FILE.search(path.name))


def bag_directory(bag: str | Path) -> Path | None:
    """The directory a bag lives in as a whole: the bag itself (a directory holding a metadata.yaml
    or a storage file), or the directory of a bare storage file that holds a metadata.yaml.
    None for a storage file lying among other files, or a directory that is no bag (reading it
    fails with its own message)."""
    p = Path(bag).expanduser()
    if p.is_dir():
        return p if any(is_bag_file(f) for f in p.iterdir()) else None
    if (p.parent / BAG_METADATA).is_file():
        return p.parent
    return None


def _bag_members(bag: Path) -> Iterator[Path]:
    """The files that make up a bag (for the same-file test: a hard link elsewhere is the same file).

    Other files in a bag directory (slam's sidecars, a README) are not the bag's: a verb that
    stores results with the bag may replace its own earlier results.
    """
    directory = bag_directory(bag)
    if directory is not None:
        yield from (p for p in directory.iterdir() if p.is_file() and is_bag_file(p))
    elif bag.is_file():
        yield bag
        for suffix in SQLITE_COMPANIONS:
            companion = bag.with_name(bag.name + suffix)
            if companion.exists():
                yield companion


def _same_file(a: Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _inside(path: Path, directory: Path) -> bool:
    p, d = path.resolve(), directory.resolve()
    return p == d or d in p.parents


def _check_writable(path: Path) -> None:
    """InputError naming `path` when no file can be created where it goes."""
    ancestor = path.parent
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"cannot write {path}: {ancestor} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".wifi-survey-probe-", dir=ancestor)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Turn an OSError while writing (disk full, permissions changed meanwhile) into one line
    naming the file it happened on (the error's own file name, else `path`)."""
    try:
        yield
    except OSError as exc:
        raise InputError(f"cannot write {exc.filename or path}: {exc.strerror or exc}") from None


def guard_outputs(
    files: Iterable[str | Path] = (),
    *,
    directories: Iterable[str | Path] = (),
    inputs: Iterable[str | Path | None] = (),
    bags: Iterable[str | Path | None] = (),
    store_in_bag: str | Path | None = None,
) -> list[Path]:
    """Refuse outputs that would destroy an input or cannot be written (see the module docstring).

    Args:
        files: every file the run writes.
        directories: directories the run creates or fills (model directories, plot folders).
        inputs: files the run reads (None entries are skipped: options not given).
        bags: bags the run reads (directories or bare .db3/.mcap files).
        store_in_bag: the one input bag whose directory the verb writes into by design.

    Returns:
        `files` as Paths, in order.

    Raises:
        InputError: one line naming the output and what it would have destroyed.
    """
    out_files = [output_path(f) for f in files]
    out_dirs = [output_path(d) for d in directories]
    bag_paths = [Path(b).expanduser() for b in bags if b is not None]
    read = [(Path(i).expanduser(), "the input") for i in inputs if i is not None]
    read += [(m, "a file of the input bag") for b in bag_paths for m in _bag_members(b)]
    home = bag_directory(store_in_bag) if store_in_bag is not None else None
    seen: dict[Path, Path] = {}
    for out in [*out_files, *out_dirs]:
        key = out.resolve()
        if key in seen:
            raise InputError(f"two outputs of this command are the same file: {seen[key]} and {out}")
        seen[key] = out
    for out in [*out_files, *out_dirs]:
        for bag in bag_paths:
            directory = bag_directory(bag)
            if directory is None or not _inside(out, directory):
                continue
            if home is not None and directory.resolve() == home.resolve():
                if is_bag_file(out) and out.parent.resolve() == home.resolve():
                    raise InputError(f"output {out} would replace a file of the bag {directory}; "
                                     "choose another name (--force never overwrites a bag)")
                continue
            raise InputError(f"output {out} is inside the input bag {directory}; write it elsewhere "
                             "(--force never overwrites a bag)")
        for src, what in read:
            if _same_file(out, src):
                raise InputError(f"output {out} is {what} {src}; choose another path "
                                 "(--force never overwrites an input)")
    for out in out_files:
        if out.is_dir():
            raise InputError(f"output is a directory: {out}")
    for out in out_dirs:
        if out.exists() and not out.is_dir():
            raise InputError(f"output {out} is a file, not a directory")
    for parent in dict.fromkeys(o.parent for o in out_files):
        _check_writable(next(o for o in out_files if o.parent == parent))
    for out in out_dirs:
        _check_writable(out / "x")
    return out_files
