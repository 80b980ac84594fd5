"""The `wifi-survey` command line: one verb per module in `tui/commands/`.

Every verb: `--help`, exit 0 on success, exit 2 with one clear line on bad input, never a
traceback. Unexpected errors print one line and leave the traceback in a crash log.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
import traceback
from pathlib import Path
from typing import NoReturn

from pipeline.errors import InputError

# Verb name -> module under tui.commands (the module defines add_parser(subparsers) and run(args)).
VERBS: dict[str, str] = {
    "drive": "drive",
    "simulate": "simulate",
    "export": "export",
    "train": "train",
    "evaluate": "evaluate",
    "import": "import_dataset",
    "slam": "slam",
    "heatmap": "heatmap",
    "demo": "demo",
    "locate": "locate",
    "doctor": "doctor",
    "recover": "recover",
}

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def crash_log_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME", "~/.cache")).expanduser() / "wifi-survey"


def write_crash_log(text: str) -> Path:
    """A new file per crash, `crash-<local time>-<pid>[-n].log`, created exclusively: concurrent
    runs (and two crashes of one process in the same millisecond) never overwrite each other."""
    directory = crash_log_dir()
    directory.mkdir(parents=True, exist_ok=True)
    now = time.time()
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now)) + f".{int(now % 1 * 1000):03d}"
    for n in range(1, 1000):
        path = directory / f"crash-{stamp}-{os.getpid()}{'' if n == 1 else f'-{n}'}.log"
        try:
            with path.open("x", encoding="utf-8") as fh:
                fh.write(text)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"no free crash log name in {directory}")


OWN_PACKAGES = ("tui", "robot", "pipeline")


def missing_dependency(exc: ModuleNotFoundError) -> str | None:
    """The third-party package an import failed for (None: one of ours, a bug)."""
    top = (exc.name or "").split(".")[0]
    return None if not top or top in OWN_PACKAGES else top


def missing_dependency_line(package: str) -> str:
    hint = " (on the Jetson: NVIDIA's JetPack wheel)" if package == "torch" else ""
    return (f"needs the Python package {package!r}, which is not installed here: "
            f"pip install {package}{hint}; `wifi-survey doctor` checks every dependency")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every verb, or only verb `only` (verb modules import numpy/torch/...:
    a command should not pay for the others at start-up).

    Raises:
        InputError: verb `only` needs a package that is not installed. (Listing every verb
            leaves such verbs out and names them at the end of the help.)
    """
    parser = OneLineParser(
        prog="wifi-survey",
        description="Robot WiFi fingerprint surveys: drive, record, align, export, train.",
    )
    parser.add_argument("--config", help="config TOML (default: ~/.config/wifi-survey/config.toml)")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=OneLineParser)
    unavailable: dict[str, str] = {}
    for verb, module_name in VERBS.items():
        if only is not None and verb != only:
            continue
        try:
            module = importlib.import_module(f"tui.commands.{module_name}")
        except ModuleNotFoundError as exc:
            package = missing_dependency(exc)
            if package is None:
                raise
            if only is not None:
                raise InputError(missing_dependency_line(package)) from None
            unavailable[verb] = package
            continue
        module.add_parser(sub)
    if unavailable:
        parser.epilog = "unavailable here (a package is missing): " + ", ".join(
            f"{verb} (needs {package})" for verb, package in unavailable.items())
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    argv = sys.argv[1:] if argv is None else argv
    # Skip the global options (--config) to find the verb.
    i = 0
    while i < len(argv) and (argv[i] == "--config" or argv[i].startswith("--config=")):
        i += 1 if "=" in argv[i] else 2
    rest = argv[i:]
    if not rest or (rest[0].startswith("-") and rest[0] not in ("-h", "--help")
                    and not any(a in VERBS for a in rest)):
        # No verb: the TUI (`drive`), keeping --config before it and drive's own options
        # (`wifi-survey --sim`) after it.
        argv = [*argv[:i], "drive", *rest]
        rest = ["drive", *rest]
    verb = rest[0] if rest and rest[0] in VERBS else None  # None: top-level help or a bad verb
    try:
        parser = build_parser(only=verb)
    except InputError as exc:
        print(f"wifi-survey {verb}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        print(f"wifi-survey {args.verb}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"wifi-survey {args.verb}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_FAILURE
    except Exception as exc:  # a bug: one line for the user, the traceback in the log
        package = missing_dependency(exc) if isinstance(exc, ModuleNotFoundError) else None
        if package is not None:  # not a bug: an install without one of the dependencies
            print(f"wifi-survey {args.verb}: error: {missing_dependency_line(package)}", file=sys.stderr)
            return EXIT_USAGE
        try:
            log = write_crash_log(f"argv: {argv!r}\n{traceback.format_exc()}")
            where = f" (traceback in {log})"
        except OSError:
            where = ""
        print(f"wifi-survey {args.verb}: internal error: {exc!r}{where}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
