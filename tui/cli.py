"""The `wifi-survey` command line: one verb per module in `tui/commands/`.

Every verb: `--help`, exit 0 on success, exit 2 with one clear line on bad input, never a
traceback. Unexpected errors print one line and leave the traceback in a crash log.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import os
import re
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any, NamedTuple, NoReturn, TextIO

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal
from tui.safe_output import EscapingStream


class Verb(NamedTuple):
    module: str  # under tui.commands: defines add_parser(subparsers) and run(args)
    summary: str  # its line in the top-level help (the module registers the same; tested)
    needs: tuple[str, ...] = ()  # packages it cannot run without that an install may lack


# The top-level help is built from this table alone: it imports no verb module (and so no numpy,
# pandas, torch, matplotlib or textual); a verb's own module is imported only when it is used.
VERBS: dict[str, Verb] = {
    "drive": Verb("drive", "the operator TUI: drive, record, export, train (the default verb)", ("textual",)),
    "simulate": Verb("simulate", "headless survey in the simulator (autopilot covering the room) → bag"),
    "export": Verb("export", "bag(s) → fingerprint CSV (+NAME.aps.csv, NAME.survey.json)"),
    "train": Verb("train", "train a localisation model (auto, paper DNN, KNN, WKNN) from CSV(s)",
                   ("torch", "sklearn")),
    "evaluate": Verb("evaluate", "evaluate a trained model on fingerprint CSV(s)", ("torch", "matplotlib")),
    "import": Verb("import_dataset", "public dataset (UJIIndoorLoc/SURIMI CSV) → fingerprint CSV"),
    "slam": Verb("slam", "refine a bag's trajectory by scan matching; map PGM+YAML+PNG; ATE vs ground truth"),
    "site": Verb("site", "a building's site folder: floor maps, sessions, exports, models"),
    "heatmap": Verb("heatmap", "CSV → PNG heatmap of one AP (or the sample locations)", ("matplotlib",)),
    "demo": Verb("demo", "simulate → export → train → evaluate → report, headless", ("torch", "matplotlib")),
    "locate": Verb("locate", "estimate positions from WiFi scans with a trained model", ("torch",)),
    "doctor": Verb("doctor", "preflight on the robot: ports, permissions, WiFi, gamepad"),
    "recover": Verb("recover", "make a bag readable again after a crash or power loss"),
}

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit 2."""

    # argparse takes "-1e-05" (scientific notation, as printed by numpy/str(float)) for an option;
    # a negative number in any notation is a value (no option of ours starts with a digit).
    _NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE_NUMBER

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


def package_available(name: str) -> bool:
    """Whether `import name` can find the package (without importing it)."""
    if name in sys.modules:
        return sys.modules[name] is not None
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of verb `only` (its module imported), or, for the top-level help and a bad verb,
    every verb from the static table (no verb module imported: start-up stays fast).

    Raises:
        InputError: verb `only` cannot be imported for a missing package. (The top-level help
            leaves such verbs out and names them at the end.)
    """
    parser = OneLineParser(
        prog="wifi-survey",
        description="Robot WiFi fingerprint surveys: drive, record, align, export, train.",
    )
    parser.add_argument("--config", help="config TOML (default: ~/.config/wifi-survey/config.toml)")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=OneLineParser)
    if only is not None:
        try:
            module = importlib.import_module(f"tui.commands.{VERBS[only].module}")
        except ModuleNotFoundError as exc:
            package = missing_dependency(exc)
            if package is None:
                raise
            raise InputError(missing_dependency_line(package)) from None
        module.add_parser(sub)
        return parser
    unavailable: dict[str, str] = {}
    for verb, spec in VERBS.items():
        missing = [p for p in spec.needs if not package_available(p)]
        if missing:
            unavailable[verb] = missing[0]
            continue
        sub.add_parser(verb, help=spec.summary)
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
        if argv[i] == "--config" and i + 1 == len(argv):
            print(error_line(None, "--config needs a value: wifi-survey --config FILE [VERB ...]"),
                  file=sys.stderr)
            return EXIT_USAGE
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
    real_stdout = sys.stdout
    try:
        if args.verb != "drive":  # the Textual app needs the real terminal; every report is escaped
            sys.stdout = EscapingStream(real_stdout)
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
        try:
            log = write_crash_log(f"argv: {argv!r}\n{traceback.format_exc()}")
            where = f" (traceback in {log})"
        except OSError:
            where = ""
        print(error_line(args.verb, f"{exc!r}{where}", "internal error"), file=sys.stderr)
        return EXIT_FAILURE
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        sys.stdout = real_stdout


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
