"""The `wifi-survey` command line: one verb per module in `tui/commands/`.

Every verb: `--help`, exit 0 on success, exit 2 with one clear line on bad input, never a
traceback. Unexpected errors print one line and leave the traceback in a crash log.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
import warnings
from pathlib import Path
from typing import NoReturn, TextIO

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal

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
        self.exit(EXIT_USAGE, f"{self.prog}: error: {sanitize_for_terminal(message)} (see --help)\n")


def error_line(verb: str | None, message: object, kind: str = "error") -> str:
    """`wifi-survey VERB: error: MESSAGE` with every control byte of the message escaped: the last
    line of defence for text from data (a topic name, an SSID, a path, a library's error)."""
    prefix = f"wifi-survey {verb}" if verb else "wifi-survey"
    return f"{prefix}: {kind}: {sanitize_for_terminal(str(message))}"


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None) -> None:
    """warnings.showwarning that escapes control bytes (a library's warning may quote data)."""
    text = warnings.formatwarning(message, category, filename, lineno, line)
    out = sys.stderr if file is None else file
    with contextlib.suppress(OSError):
        out.write("".join(sanitize_for_terminal(ln) + "\n" for ln in text.splitlines()))


def crash_log_path() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", "~/.cache")).expanduser()
    return base / "wifi-survey" / "crash.log"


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
        print(error_line(verb, exc), file=sys.stderr)
        return EXIT_USAGE
    warnings.showwarning = _show_warning
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        print(error_line(args.verb, exc), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"wifi-survey {args.verb}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_FAILURE
    except Exception as exc:  # a bug: one line for the user, the traceback in the log
        package = missing_dependency(exc) if isinstance(exc, ModuleNotFoundError) else None
        if package is not None:  # not a bug: an install without one of the dependencies
            print(error_line(args.verb, missing_dependency_line(package)), file=sys.stderr)
            return EXIT_USAGE
        log = crash_log_path()
        try:
            log.parent.mkdir(parents=True, exist_ok=True)
            with log.open("a", encoding="utf-8") as fh:
                traceback.print_exc(file=fh)
            where = f" (traceback in {log})"
        except OSError:
            where = ""
        print(error_line(args.verb, f"{exc!r}{where}", "internal error"), file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
