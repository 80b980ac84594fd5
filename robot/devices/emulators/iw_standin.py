"""An `iw` stand-in: an executable that prints real `iw` scan output made by the simulator's radio.

The real `robot.devices.drivers.iw.IwScanner` runs it as a subprocess exactly as it runs `/usr/sbin/iw`,
so its command line, parser, stale-entry filter and error handling are exercised end to end
against the simulator:

    config2, standin = start_iw_standin(sim, config)   # config2: [wifi] backend "iw", iw_path = stand-in
    scanner = IwScanner(config2, clock)                # or build_real_devices(config2, ...)
    ...
    standin.close()

`start_iw_standin` starts a server thread in this process (Unix socket in a private temp dir) and
writes an executable `iw` next to it: a few lines of stdlib Python (`python -I -S`, no project
imports, so it starts fast) that forward their arguments and print the answer. For
`iw dev IFACE scan [flush] [freq F…]` the server notes the simulated time at the trigger, waits
until the simulator has run past the scan window (≈ 0.37 s for three channels, like a real card),
asks the simulator's radio what was heard during that window at the robot's true poses, and
answers like iw 5.19 on a recent kernel from an emulated cfg80211 cache: every entry heard in
the last 30 s, each with its `last seen: N ms ago`, `freq: 2437.0`, escaped SSIDs. `iw dev`
lists the interface; failures can be injected (`fail_next`) to exercise busy retries.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import shutil
import socketserver
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.channels import channel_of
from robot.config import Config, replace_section
from robot.devices import BssObservation, WifiScan

NS_PER_MS = 1_000_000
CACHE_EXPIRE_NS = 30 * 1_000_000_000  # cfg80211 IEEE80211_SCAN_RESULT_EXPIRE
_ERRNO_TEXT = {
    16: "Device or resource busy",
    1: "Operation not permitted",
    100: "Network is down",
    19: "No such device",
    22: "Invalid argument",
    132: "Operation not possible due to RF-kill",
}


# ---------------------------------------------------------------- iw's text format (pure)
def escape_ssid(ssid: str) -> str:
    r"""iw's `print_ssid_escaped`: printable bytes as-is except space and backslash; a space only
    when not first or last; everything else as `\xNN`."""
    raw = ssid.encode("utf-8")
    out = []
    for i, byte in enumerate(raw):
        if 0x21 <= byte <= 0x7E and byte != 0x5C:
            out.append(chr(byte))
        elif byte == 0x20 and 0 < i < len(raw) - 1:
            out.append(" ")
        else:
            out.append(f"\\x{byte:02x}")
    return "".join(out)




def format_bss(obs: BssObservation, iface: str, now_ns: int, associated: bool = False) -> str:
    """One BSS block as iw 5.19 prints it (research/hardware.md §3.2)."""
    age_ms = max(0, (now_ns - obs.seen_ns) // NS_PER_MS)
    tsf_us = (obs.seen_ns // 1000) % (10**12)
    days, rem = divmod(tsf_us // 1_000_000, 86400)
    tsf = f"{tsf_us} usec ({days}d, {rem // 3600:02d}:{rem % 3600 // 60:02d}:{rem % 60:02d})"
    lines = [
        f"BSS {obs.bssid}(on {iface})" + (" -- associated" if associated else ""),
        f"\tTSF: {tsf}",
        f"\tfreq: {obs.frequency_mhz}.0",
        "\tbeacon interval: 100 TUs",
        "\tcapability: ESS Privacy ShortSlotTime (0x0411)",
        f"\tsignal: {obs.rssi_dbm}.00 dBm",
        f"\tlast seen: {age_ms} ms ago",
        "\tInformation elements from Probe Response frame:",
        f"\tSSID: {escape_ssid(obs.ssid)}",
        "\tSupported rates: 1.0* 2.0* 5.5* 11.0* 6.0 9.0 12.0 18.0 ",
        f"\tDS Parameter set: channel {channel_of(obs.frequency_mhz)}",
    ]
    return "\n".join(lines) + "\n"


def iw_dev_text(iface: str, phy: int = 0) -> str:
    """`iw dev` for one managed interface."""
    return (
        f"phy#{phy}\n\tInterface {iface}\n\t\tifindex 3\n\t\twdev 0x1\n"
        "\t\taddr 02:00:00:00:00:01\n\t\ttype managed\n\t\ttxpower 22.00 dBm\n"
    )


def failure_text(err: int) -> str:
    """iw's stderr line for a failed nl80211 command."""
    return f"command failed: {_ERRNO_TEXT.get(err, 'Unknown error')} (-{err})\n"


@dataclass(frozen=True)
class IwRequest:
    """A parsed iw command line (only what the stand-in answers)."""

    kind: str  # "scan" | "dev" | "usage"
    iface: str = ""
    frequencies_mhz: tuple[int, ...] = ()
    flush: bool = False


def parse_iw_args(argv: Sequence[str]) -> IwRequest:
    """Understand `dev IFACE scan [flush|lowpri|…] [freq F…]` and `dev` like iw does."""
    args = list(argv)
    if args == ["dev"]:
        return IwRequest("dev")
    if len(args) < 3 or args[0] != "dev" or args[2] != "scan":
        return IwRequest("usage")
    freqs: list[int] = []
    flush = False
    parsing_freq = False
    for token in args[3:]:
        if parsing_freq and token.isdigit():
            freqs.append(int(token))
            continue
        parsing_freq = False
        if token == "freq":
            parsing_freq = True
        elif token == "flush":
            flush = True
        elif token not in ("lowpri", "ap-force", "passive", "-u"):
            return IwRequest("usage")
    return IwRequest("scan", args[1], tuple(freqs), flush)


# ---------------------------------------------------------------- the client (runs as `iw`)
def client_main(socket_path: str, argv: list[str]) -> int:
    """Forward iw's arguments to the stand-in server and print its answer (stdlib only: this
    function's source is copied into the generated executable)."""
    import json
    import socket
    import sys

    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
            conn.settimeout(60.0)
            conn.connect(socket_path)
            conn.sendall(json.dumps({"argv": argv}).encode() + b"\n")
            chunks = []
            while True:
                chunk = conn.recv(65536)
                if not chunk:
                    break
                chunks.append(chunk)
        answer = json.loads(b"".join(chunks).decode())
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"nl80211 not found. (iw stand-in unreachable: {exc})\n")
        return 1
    sys.stdout.write(answer.get("stdout", ""))
    sys.stderr.write(answer.get("stderr", ""))
    return int(answer.get("rc", 1))


def client_script(socket_path: str, python: str = sys.executable) -> str:
    """The executable `iw` stand-in: `client_main` plus its call, for `python -I -S`."""
    return (
        f"#!{python} -IS\n"
        '"""iw stand-in (wifi-survey robot/devices/emulators/iw_standin.py): answers from the simulator."""\n'
        "import sys\n\n\n"
        f"{inspect.getsource(client_main)}\n\n"
        f"sys.exit(client_main({socket_path!r}, sys.argv[1:]))\n"
    )


# ---------------------------------------------------------------- the server (in the harness)
@dataclass
class _Answer:
    rc: int = 0
    stdout: str = ""
    stderr: str = ""


@dataclass
class IwStandin:
    """The running stand-in: the simulator side of the fake `iw`.

    Attributes:
        iw_path: the executable to put in [wifi] iw_path.
        iface: the interface it answers for.
        requests: every argv received, in order.
        served: every scan as the simulator produced it (WifiScan, backend "sim"), in order.
        texts: the iw text of each served scan (what the real parser got).
    """

    sim: Any
    iface: str
    workdir: Path
    associated: str | None = None
    wait_timeout_s: float = 10.0
    requests: list[list[str]] = field(default_factory=list)
    served: list[WifiScan] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    record_dir: Path | None = None

    def __post_init__(self) -> None:
        self._cache: dict[str, BssObservation] = {}
        self._faults: list[int] = []
        self._lock = threading.Lock()
        self._server: socketserver.ThreadingUnixStreamServer | None = None
        self._thread: threading.Thread | None = None
        self.socket_path = str(self.workdir / "iw.sock")
        self.iw_path = str(self.workdir / "iw")

    # -- control
    def fail_next(self, err: int, times: int = 1) -> None:
        """Answer the next `times` scans with `command failed: … (-err)` (e.g. 16 = EBUSY)."""
        with self._lock:
            self._faults.extend([err] * times)

    def start(self) -> IwStandin:
        standin = self

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                try:
                    request = json.loads(self.rfile.readline().decode() or "{}")
                    answer = standin.answer([str(a) for a in request.get("argv", [])])
                except Exception as exc:  # never leave the client hanging; report like iw would
                    answer = _Answer(1, "", f"iw stand-in error: {exc!r}\n")
                self.wfile.write(json.dumps(answer.__dict__).encode())

        Path(self.iw_path).write_text(client_script(self.socket_path), encoding="utf-8")
        os.chmod(self.iw_path, 0o755)
        self._server = socketserver.ThreadingUnixStreamServer(self.socket_path, Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(
            target=self._server.serve_forever, args=(0.05,), name="iw-standin", daemon=True
        )
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and remove the temp dir (idempotent)."""
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> IwStandin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- answering
    def answer(self, argv: list[str]) -> _Answer:
        """What `iw ARGV` prints and returns."""
        with self._lock:
            self.requests.append(list(argv))
        request = parse_iw_args(argv)
        if request.kind == "dev":
            return _Answer(0, iw_dev_text(self.iface))
        if request.kind == "usage":
            usage = "Usage:\tiw [options] command\n(iw stand-in: only `dev` and `dev IFACE scan`)\n"
            return _Answer(1, "", usage)
        if request.iface != self.iface:
            return _Answer(237, "", failure_text(19))
        with self._lock:
            fault = self._faults.pop(0) if self._faults else None
        if fault is not None:
            return _Answer(256 - fault, "", failure_text(fault))
        return self._scan(request)

    def _scan(self, request: IwRequest) -> _Answer:
        wifi = self.sim.wifi
        start = self.sim.now_ns()
        windows = wifi.windows(start)
        end = (windows[-1][2] if windows else start) + round(wifi.timing.results_s * 1e9)
        deadline = time.monotonic() + self.wait_timeout_s
        while self.sim.now_ns() < end:  # a real scan blocks while the card dwells on each channel
            if time.monotonic() > deadline:
                return _Answer(0, "scan aborted!\n")
            time.sleep(0.002)
        # The radio is read under the simulator's lock, like its own sensors are fired.
        with getattr(self.sim, "_lock", None) or contextlib.nullcontext():
            scan = wifi.scan_at(start, end)
            now = self.sim.now_ns()
        wanted = set(request.frequencies_mhz) or None
        heard = [b for b in scan.bss if wanted is None or b.frequency_mhz in wanted]
        with self._lock:
            entries = self._update_cache(heard, start, now, request.flush)
            text = "".join(format_bss(o, self.iface, now, o.bssid == self.associated) for o in entries)
            self.served.append(WifiScan(start, end, wifi.iface, "sim", scan.frequencies_mhz, tuple(heard)))
            self.texts.append(text)
            if self.record_dir is not None:
                self.record_dir.mkdir(parents=True, exist_ok=True)
                (self.record_dir / f"scan_{len(self.texts):05d}.txt").write_text(text, encoding="utf-8")
        return _Answer(0, text)


    def _update_cache(
        self, heard: list[BssObservation], start: int, now: int, flush: bool
    ) -> list[BssObservation]:
        """cfg80211's cache: `flush` drops entries not refreshed by this scan, entries expire after 30 s,
        the associated BSS is held."""

        def keep(obs: BssObservation, oldest: int) -> bool:
            return obs.seen_ns >= oldest or obs.bssid == self.associated

        if flush:
            self._cache = {k: v for k, v in self._cache.items() if keep(v, start)}
        self._cache.update({obs.bssid: obs for obs in heard})
        self._cache = {k: v for k, v in self._cache.items() if keep(v, now - CACHE_EXPIRE_NS)}
        return sorted(self._cache.values(), key=lambda o: o.bssid)


def start_iw_standin(
    sim: Any,
    config: Config,
    *,
    iface: str = "wlan0",
    associated: str | None = None,
    record_dir: str | os.PathLike[str] | None = None,
) -> tuple[Config, IwStandin]:
    """Start an `iw` stand-in backed by `sim` (a running SimRobot).

    Args:
        sim: the simulator; its radio produces the scans, its clock times them.
        config: the config to adapt.
        iface: the interface name the stand-in answers for.
        associated: a BSSID to print as `-- associated` (cfg80211 never expires it).
        record_dir: also write each scan's iw text there (`scan_00001.txt`, …) as fixtures.

    Returns:
        (config with [wifi] backend "iw", iface and iw_path pointing at the stand-in, the handle).
        Call `handle.close()` when done.
    """
    workdir = Path(tempfile.mkdtemp(prefix="iw-standin-"))
    standin = IwStandin(
        sim, iface, workdir, associated=associated, record_dir=Path(record_dir) if record_dir else None
    ).start()
    new_config = replace_section(config, "wifi", backend="iw", iface=iface, iw_path=standin.iw_path)
    return new_config, standin


def main(argv: list[str] | None = None) -> int:
    """`python -m robot.devices.emulators.iw_standin SOCKET IW-ARGS…`: talk to a running stand-in by hand."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        sys.stderr.write("usage: python -m robot.devices.emulators.iw_standin SOCKET [iw arguments]\n")
        return 2
    return client_main(args[0], args[1:])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

