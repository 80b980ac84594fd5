"""WiFi scans with `iw` (nl80211): a pure parser of `iw dev IFACE scan` text and the scanner driver.

`iw` is run as a subprocess with an argument list (never a shell). Its output is "not stable" by
its own help text, so the parser accepts every variant seen in iw versions still shipped
(research/hardware.md §3.2): `freq: 2437` and `freq: 2437.0`, `signal: -52.00 dBm` and
`signal: N/100`, `last seen: N ms ago` and `last seen: S.mmms [boottime]`, escaped SSIDs, and
attributes indented with a tab or with spaces (old builds, captures copied from a terminal). Output
with BSS entries of which none can be read is a scan failure ("unparsed"), never an empty scan.

A scan's BSS list is the kernel's cache (cfg80211 keeps entries 30 s), so entries not heard
during this scan are dropped by their `last seen` age: a fingerprint must never carry a stale RSSI.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError
from pipeline.text import sanitize_for_terminal
from robot.config import IFACE_PATTERN, Config
from robot.core.clock import NS_PER_S, Clock
from robot.devices import BssObservation, LinkState, LinkStatus, WifiScan

NS_PER_MS = 1_000_000
log = logging.getLogger(__name__)

_IFACE_RE = re.compile(IFACE_PATTERN)

# Entries whose `last seen` is this much before the scan started still count as heard by this
# scan: "ms ago" is counted in jiffies (up to 10 ms off at HZ=100). It is printed before we read our
# clock, which only makes entries look newer. Kept small so back-to-back scans (period_s = 0) do not
# pass on the previous scan's last channel.
SEEN_SLACK_NS = 20 * NS_PER_MS


# ---------------------------------------------------------------- small shared helpers
def validate_iface(name: str) -> str:
    """Check a network interface name before it goes on a command line.

    Raises:
        InputError: when the name cannot be a Linux interface name.
    """
    if not isinstance(name, str) or not _IFACE_RE.fullmatch(name):
        raise InputError(f"invalid WiFi interface name {name!r} (expected e.g. wlan0)")
    return name


def percent_to_dbm(percent: int) -> int:
    """NetworkManager's signal quality (0-100 %) back to dBm, ±1 dB (inverse of NM's mapping).

    NM clamps dBm to [-100, -40] and maps linearly, so 100 % means "-40 dBm or better" and 0 %
    "-100 dBm or worse": values at the ends are saturated (lower fidelity than iw's dBm).
    """
    p = min(100, max(0, int(percent)))
    return round(-40 - 0.6 * (100 - p))


class WifiScanError(RuntimeError):
    """A scan failed; `str(exc)` is one line for the operator, ending with how to fix it.

    Attributes:
        kind: "busy", "aborted", "permission", "down", "no_device", "rfkill", "invalid",
            "no_nl80211", "not_found", "timeout", "refused", "not_running", "unparsed" (output
            not understood) or "unknown".
        retryable: True when trying again soon can succeed (busy, aborted, rate limited).
    """

    def __init__(self, kind: str, message: str, retryable: bool = False) -> None:
        super().__init__(message)
        self.kind = kind
        self.retryable = retryable


@dataclass(frozen=True)
class RunResult:
    """What a command printed and returned (stdout/stderr decoded, undecodable bytes kept)."""

    returncode: int
    stdout: str
    stderr: str


# runner(argv, timeout_s) -> RunResult; raises FileNotFoundError / subprocess.TimeoutExpired.
Runner = Callable[[Sequence[str], float], RunResult]


def run_command(argv: Sequence[str], timeout_s: float) -> RunResult:
    """Run a command without a shell, in the C locale (untranslated messages)."""
    env = {**os.environ, "LC_ALL": "C"}
    proc = subprocess.run(list(argv), capture_output=True, timeout=timeout_s, env=env, check=False)
    return RunResult(
        proc.returncode,
        proc.stdout.decode("utf-8", "surrogateescape"),
        proc.stderr.decode("utf-8", "surrogateescape"),
    )


# ---------------------------------------------------------------- the scan parser (pure)
# Attribute lines are matched without their indentation (see `_parse_blocks`).
_BSS_RE = re.compile(r"^BSS ([0-9a-fA-F]{2}(?::[0-9a-fA-F]{2}){5})(?:\s*\(on ([^)]*)\))?(?: -- (.*))?")
_FREQ_RE = re.compile(r"^freq: (\d+)(?:\.(\d+))?\s*$")
_SIGNAL_DBM_RE = re.compile(r"^signal: (-?\d+)(?:\.(-?\d+))? dBm\s*$")
_SIGNAL_UNSPEC_RE = re.compile(r"^signal: (\d+)/100\s*$")
_SEEN_MS_RE = re.compile(r"^last seen: (\d+) ms ago\s*$")
_SEEN_BOOT_RE = re.compile(r"^last seen: (\d+)\.(\d{3})s \[boottime\]\s*$")
_SSID_RE = re.compile(r"^SSID: ?(.*)$")
_INDENT_RE = re.compile(r"^[ \t]*")
_HEX_ESCAPE_RE = re.compile(r"\\x([0-9a-fA-F]{2})")


def unescape_ssid(text: str) -> str:
    r"""Undo iw's SSID escaping (`\xNN` for a byte) and decode the bytes as UTF-8.

    Literal characters are kept as they are (older iw printed spaces and non-ASCII bytes raw);
    bytes that are not UTF-8 come back as `\xNN` text so nothing is lost.
    """
    raw = bytearray()
    pos = 0
    for match in _HEX_ESCAPE_RE.finditer(text):
        raw += text[pos : match.start()].encode("utf-8", "surrogateescape")
        raw.append(int(match.group(1), 16))
        pos = match.end()
    raw += text[pos:].encode("utf-8", "surrogateescape")
    return raw.decode("utf-8", "backslashreplace")


def _signal_dbm(int_part: str, frac_part: str | None) -> int:
    # iw prints mBm as "%d.%.2d" of (s/100, s%100): -5250 mBm → "-52.-50", -50 mBm → "0.-50".
    frac_part = frac_part or "0"
    negative = int_part.startswith("-") or frac_part.startswith("-")
    value = abs(int(int_part)) + abs(int(frac_part)) / 100.0
    value = -value if negative else value
    return int(value + 0.5) if value >= 0 else -int(-value + 0.5)


@dataclass
class _Block:
    bssid: str
    freq: int | None = None
    rssi: int | None = None
    ms_ago: int | None = None
    boottime_ns: int | None = None
    ssid: str | None = None


def _parse_blocks(text: str) -> list[_Block]:
    """The BSS blocks of a scan, each with what its attribute lines say.

    iw indents a BSS's attributes with one tab and their details deeper; old iw builds and
    captures copied from a terminal or a web page indent with spaces instead (and a capture may
    be indented as a whole). So a block's attribute level is the indentation of its first line
    after the `BSS` line, tabs or spaces, and only lines at exactly that level are read: a detail
    line never stands in for an attribute.
    """
    blocks: list[_Block] = []
    current: _Block | None = None
    header_indent = level = ""
    for raw in text.splitlines():
        raw = raw.rstrip("\r")
        indent = _INDENT_RE.match(raw).group(0)  # type: ignore[union-attr]  # always matches
        line = raw[len(indent):]
        if line.startswith("BSS "):
            m = _BSS_RE.match(line)  # a BSS line without a MAC we can read starts an unreadable block
            current = _Block(bssid=m.group(1).lower() if m else "")
            blocks.append(current)
            header_indent, level = indent, ""
            continue
        if current is None or not line or len(indent) <= len(header_indent):
            continue
        if not level:
            level = indent
        if indent != level:
            continue
        if current.freq is None and (m := _FREQ_RE.match(line)):
            current.freq = int(m.group(1))  # the kHz offset ("2437.0") never changes a WiFi channel
        elif current.rssi is None and (m := _SIGNAL_DBM_RE.match(line)):
            current.rssi = _signal_dbm(m.group(1), m.group(2))
        elif current.rssi is None and (m := _SIGNAL_UNSPEC_RE.match(line)):
            current.rssi = percent_to_dbm(int(m.group(1)))
        elif m := _SEEN_MS_RE.match(line):
            current.ms_ago = int(m.group(1))
        elif m := _SEEN_BOOT_RE.match(line):
            current.boottime_ns = int(m.group(1)) * NS_PER_S + int(m.group(2)) * NS_PER_MS
        elif current.ssid is None and (m := _SSID_RE.match(line)):
            current.ssid = unescape_ssid(m.group(1))  # the first SSID element is the BSS's own
    return blocks


@dataclass(frozen=True)
class ParsedScan:
    """What `parse_scan_text` made of one scan output.

    Attributes:
        observations: one per BSSID heard in the scan window (see `parse_scan`).
        entries: `BSS` blocks in the text.
        unreadable: blocks without a MAC, a frequency or a signal line we understand.
        has_text: the output was not blank.
    """

    observations: list[BssObservation]
    entries: int
    unreadable: int
    has_text: bool

    @property
    def not_understood(self) -> bool:
        """Text that is not an empty scan, yet no entry could be read: the format is not understood
        (recording this as "no AP heard" would be a silently wrong fingerprint)."""
        return self.has_text and self.unreadable == self.entries


def parse_scan(
    text: str,
    now_ns: int,
    *,
    boottime_now_ns: int | None = None,
    not_before_ns: int | None = None,
    frequencies_mhz: Collection[int] | None = None,
) -> list[BssObservation]:
    """Parse `iw dev IFACE scan` (or `scan dump`) output into observations (`parse_scan_text`'s)."""
    return parse_scan_text(text, now_ns, boottime_now_ns=boottime_now_ns, not_before_ns=not_before_ns,
                           frequencies_mhz=frequencies_mhz).observations


def parse_scan_text(
    text: str,
    now_ns: int,
    *,
    boottime_now_ns: int | None = None,
    not_before_ns: int | None = None,
    frequencies_mhz: Collection[int] | None = None,
) -> ParsedScan:
    """Parse `iw dev IFACE scan` (or `scan dump`) output into observations, counting what was unreadable.

    Args:
        text: iw's stdout.
        now_ns: the caller's clock when iw finished printing; `last seen: N ms ago` is relative to it.
        boottime_now_ns: CLOCK_BOOTTIME read at the same moment; lets `last seen: S.mmms [boottime]`
            be used when an entry has no "ms ago" line. Without it such entries count as seen now.
        not_before_ns: drop entries last heard before this (stale cache entries).
        frequencies_mhz: keep only BSSs on these channels (the scan's own channel list).

    Returns:
        One observation per BSSID (the most recently heard if listed twice), in output order, and
        the counts of entries and of entries without a frequency or a signal (skipped).
    """
    wanted = set(frequencies_mhz) if frequencies_mhz else None
    by_bssid: dict[str, BssObservation] = {}
    blocks = _parse_blocks(text)
    unreadable = 0
    for block in blocks:
        if not block.bssid or block.freq is None or block.rssi is None:
            unreadable += 1
            continue
        if wanted is not None and block.freq not in wanted:
            continue
        if block.ms_ago is not None:
            seen = now_ns - block.ms_ago * NS_PER_MS
        elif block.boottime_ns is not None and boottime_now_ns is not None:
            seen = now_ns - max(0, boottime_now_ns - block.boottime_ns)
        else:
            seen = now_ns
        seen = min(seen, now_ns)
        if not_before_ns is not None and seen < not_before_ns:
            continue
        ssid = block.ssid or ""
        if ssid.strip("\x00") == "":
            ssid = ""  # hidden networks advertise an empty or all-zero SSID
        obs = BssObservation(block.bssid, ssid, block.freq, block.rssi, seen)
        old = by_bssid.get(block.bssid)
        if old is None or obs.seen_ns > old.seen_ns:
            by_bssid[block.bssid] = obs
    return ParsedScan(list(by_bssid.values()), len(blocks), unreadable, bool(text.strip()))


# ---------------------------------------------------------------- errors and exit codes (pure)
_FAILED_RE = re.compile(r"command failed: (.*?) \((-?\d+)\)")


# errno → (kind, retryable, one-line message with the fix); research/hardware.md §3.3.
_ERRNO_MESSAGES: dict[int, tuple[str, bool, str]] = {
    16: ("busy", True, "{iface}: a scan is already running (NetworkManager/wpa_supplicant)"),
    1: (
        "permission",
        False,
        "iw scan needs CAP_NET_ADMIN: run `sudo setcap cap_net_admin+ep {iw}` once (or run as root)",
    ),
    100: ("down", False, "{iface} is down: run `sudo ip link set {iface} up` (and check `rfkill list`)"),
    19: ("no_device", False, "no WiFi interface {iface!r}: see `iw dev`, set [wifi] iface (or \"auto\")"),
    132: ("rfkill", False, "{iface} is blocked by rfkill: run `rfkill unblock wifi`"),
    22: ("invalid", False, "{iface} rejected the scan (EINVAL): check [wifi] frequencies_mhz for this card"),
}


def classify_failure(result: RunResult, iw_path: str, iface: str) -> WifiScanError | None:
    """Turn an iw run into an error with a one-line fix, or None when it produced scan results.

    iw prints `command failed: <strerror> (-errno)` on stderr and exits with 256 - errno; a scan
    that was aborted prints `scan aborted!` on stdout and exits 0 (research/hardware.md §3.3).
    """
    stderr = result.stderr.strip()
    if result.returncode == 0:
        if result.stdout.lstrip().startswith("scan aborted!"):
            return WifiScanError("aborted", "scan aborted (another scan or a channel switch)", True)
        return None
    err: int | None = None
    if m := _FAILED_RE.search(stderr):
        err = -int(m.group(2))
    elif 2 <= result.returncode <= 255:  # iw returns -errno from main: exit status 256 - errno
        err = 256 - result.returncode
    if "nl80211 not found" in stderr:
        return WifiScanError("no_nl80211", "iw: nl80211 not found: no cfg80211 WiFi driver on this machine")
    if err in _ERRNO_MESSAGES:
        kind, retryable, template = _ERRNO_MESSAGES[err]
        iw_real = os.path.realpath(shutil.which(iw_path) or iw_path)
        return WifiScanError(kind, template.format(iface=iface, iw=iw_real), retryable)
    first = stderr.splitlines()[0] if stderr else f"exit status {result.returncode}"
    return WifiScanError("unknown", f"iw failed: {first}")


def not_understood_error(stdout: str, parsed: ParsedScan, iw_path: str, iface: str) -> WifiScanError:
    """The failure of a scan whose output could not be read (never recorded as an empty scan)."""
    if parsed.entries:
        entries = f"{parsed.entries} BSS entr{'y' if parsed.entries == 1 else 'ies'}"
        what = f"{entries}, none with a frequency and signal we can read"
    else:
        first = next(line for line in stdout.splitlines() if line.strip())
        what = f"no BSS entry in it (it starts {sanitize_for_terminal(first.strip(), max_len=40)!r})"
    return WifiScanError(
        "unparsed",
        f"iw output not understood: {what}; nothing recorded. "
        f"Save `{iw_path} dev {iface} scan dump` to a file and report it with `iw --version`",
    )


def scan_command(
    iw_path: str, iface: str, frequencies_mhz: Sequence[int], flush: bool = False
) -> list[str]:
    """The argument list of one scan: `iw dev IFACE scan [flush] [freq F...]`."""
    argv = [iw_path, "dev", validate_iface(iface), "scan"]
    if flush:
        argv.append("flush")
    if frequencies_mhz:
        argv += ["freq", *(str(int(f)) for f in frequencies_mhz)]
    return argv


# ---------------------------------------------------------------- interface discovery
@dataclass(frozen=True)
class WirelessInterface:
    """One line group of `iw dev`."""

    name: str
    phy: str = ""
    type: str = ""  # "managed", "monitor", "AP", "P2P-client", ...


def parse_iw_dev(text: str) -> list[WirelessInterface]:
    """Parse `iw dev` into its interfaces (non-netdev entries such as P2P-device are skipped)."""
    found: list[WirelessInterface] = []
    phy = ""
    name: str | None = None
    kind = ""
    for raw in text.splitlines():
        line = raw.strip()
        if raw.startswith("phy#"):
            if name:
                found.append(WirelessInterface(name, phy, kind))
            phy, name, kind = raw.strip(), None, ""
        elif line.startswith("Interface "):
            if name:
                found.append(WirelessInterface(name, phy, kind))
            name, kind = line.split(None, 1)[1], ""
        elif line.startswith("Unnamed/non-netdev interface"):
            if name:
                found.append(WirelessInterface(name, phy, kind))
            name, kind = None, ""
        elif line.startswith("type ") and name:
            kind = line.split(None, 1)[1]
    if name:
        found.append(WirelessInterface(name, phy, kind))
    return found


def sysfs_wireless_interfaces(sys_class_net: Path = Path("/sys/class/net")) -> list[str]:
    """Interfaces that have a `wireless` (or `phy80211`) entry in sysfs, sorted."""
    try:
        entries = sorted(sys_class_net.iterdir())
    except OSError:
        return []
    return [p.name for p in entries if (p / "wireless").exists() or (p / "phy80211").exists()]


def detect_interface(
    iw_path: str = "iw",
    runner: Runner = run_command,
    sys_class_net: Path = Path("/sys/class/net"),
) -> str | None:
    """The WiFi interface to scan with: the first managed one in `iw dev`, else the first in sysfs."""
    try:
        result = runner([iw_path, "dev"], 5.0)
    except (OSError, subprocess.TimeoutExpired):
        result = None
    if result is not None and result.returncode == 0:
        interfaces = parse_iw_dev(result.stdout)
        managed = [i.name for i in interfaces if i.type == "managed"]
        if managed or interfaces:
            return (managed or [i.name for i in interfaces])[0]
    names = sysfs_wireless_interfaces(sys_class_net)
    return names[0] if names else None


def boottime_ns() -> int | None:
    """CLOCK_BOOTTIME now (None where the platform has no such clock)."""
    clock_id = getattr(time, "CLOCK_BOOTTIME", None)
    return time.clock_gettime_ns(clock_id) if clock_id is not None else None


# ---------------------------------------------------------------- the scanner driver
class PeriodicScanner:
    """A daemon thread that calls `scan_once()` every `period_s` and hands each WifiScan to subscribers.

    Subclasses implement `scan_once()`; retryable failures are retried with backoff inside it,
    other failures are shown in `link()` and retried every `fatal_retry_s` (an interface may come up).
    """

    name = "wifi"
    backend = ""
    fatal_retry_s = 5.0

    def __init__(self, clock: Clock, period_s: float) -> None:
        self._clock = clock
        self._period_s = max(0.0, float(period_s))
        self._callbacks: list[Callable[[WifiScan], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._status = LinkStatus(LinkState.CONNECTING, None, "waiting for the first scan")
        self.scans_ok = 0
        self.scans_failed = 0

    def scan_once(self) -> WifiScan:
        """One complete scan (blocking). Raises WifiScanError."""
        raise NotImplementedError

    def subscribe(self, callback: Callable[[WifiScan], None]) -> None:
        """Register a callback, called from the scanner thread for every scan."""
        self._callbacks.append(callback)

    def start(self) -> None:
        """Start the scanning thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"{self.backend}-scan", daemon=True)
            self._thread.start()

    def link(self) -> LinkStatus:
        """Current link state: OK after a scan, FAILED with the fix after an error."""
        with self._lock:
            return self._status

    def close(self) -> None:
        """Stop scanning (waits for a running iw to finish, at most a few seconds)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=15.0)
        with self._lock:
            self._status = LinkStatus(LinkState.DISCONNECTED, self._status.last_data_ns, "closed")

    def _set_status(self, state: LinkState, last: int | None, detail: str) -> None:
        with self._lock:
            self._status = LinkStatus(state, last, detail)

    def _retry_wait(self, seconds: float) -> bool:
        """Sleep between attempts; False when closing."""
        return not self._stop.wait(seconds)

    def _run(self) -> None:
        while not self._stop.is_set():
            began = time.monotonic()
            wait = self._period_s
            try:
                scan = self.scan_once()
            except WifiScanError as exc:
                self.scans_failed += 1
                last = self.link().last_data_ns
                self._set_status(LinkState.STALE if exc.retryable else LinkState.FAILED, last, str(exc))
                if not exc.retryable:
                    wait = max(wait, self.fatal_retry_s)
            else:
                self.scans_ok += 1
                self._set_status(LinkState.OK, scan.end_ns, f"{scan.iface}: {len(scan.bss)} BSS")
                for callback in list(self._callbacks):
                    try:
                        callback(scan)
                    except Exception:  # a subscriber's bug must not stop the scanning
                        log.exception("WiFi scan subscriber failed")
            self._stop.wait(max(0.0, began + wait - time.monotonic()))


class IwScanner(PeriodicScanner):
    """`robot.devices.WifiScanner` over `iw dev IFACE scan freq …` (backend "iw").

    Args:
        config: the program config; uses [wifi] iface, frequencies_mhz, period_s, flush, max_age_s,
            iw_path.
        clock: stamps of the scans (start/end, per-BSS seen times).
        runner: how commands are run (tests inject fakes); default: subprocess, no shell.
        retry_delays_s: backoff between attempts when the radio is busy or a scan was aborted
            (3.1 s in all by default: long enough for NetworkManager's own full scan to finish).
    """

    backend = "iw"

    def __init__(
        self,
        config: Config,
        clock: Clock,
        *,
        runner: Runner = run_command,
        retry_delays_s: Sequence[float] = (0.1, 0.2, 0.4, 0.8, 1.6),
        sys_class_net: Path = Path("/sys/class/net"),
    ) -> None:
        wifi = config.wifi
        super().__init__(clock, wifi.period_s)
        self._iw = wifi.iw_path
        self._freqs = tuple(int(f) for f in wifi.frequencies_mhz)
        self._flush = wifi.flush
        self._max_age_ns = int(wifi.max_age_s * NS_PER_S)
        self._runner = runner
        self._retry_delays = tuple(retry_delays_s)
        self._sys_class_net = sys_class_net
        self._auto = wifi.iface == "auto"
        self._iface = None if self._auto else validate_iface(wifi.iface)
        self.timeout_s = 10.0

    @property
    def iface(self) -> str | None:
        """The interface in use (None until "auto" found one)."""
        return self._iface

    def _resolve_iface(self) -> str:
        if self._iface is None:
            found = detect_interface(self._iw, self._runner, self._sys_class_net)
            if found is None:
                raise WifiScanError("no_device", "no WiFi interface found: check `iw dev` / `ip link`")
            self._iface = validate_iface(found)
        return self._iface

    def _attempt(self, iface: str) -> WifiScan:
        argv = scan_command(self._iw, iface, self._freqs, self._flush)
        start = self._clock.now_ns()
        try:
            result = self._runner(argv, self.timeout_s)
        except FileNotFoundError:
            raise WifiScanError(
                "not_found", f"{self._iw}: not found: `sudo apt install iw` (or set [wifi] iw_path)"
            ) from None
        except PermissionError:
            raise WifiScanError("permission", f"{self._iw}: not executable (check its permissions)") from None
        except subprocess.TimeoutExpired:
            message = f"iw scan on {iface} took over {self.timeout_s:g} s"
            raise WifiScanError("timeout", message, True) from None
        end = self._clock.now_ns()
        boot = boottime_ns()
        failure = classify_failure(result, self._iw, iface)
        if failure is not None:
            raise failure
        # Heard during this scan, and not older than max_age_s: everything else is cfg80211's cache.
        not_before = max(start - SEEN_SLACK_NS, end - self._max_age_ns)
        parsed = parse_scan_text(
            result.stdout, end, boottime_now_ns=boot, not_before_ns=not_before, frequencies_mhz=self._freqs
        )
        if parsed.not_understood:
            raise not_understood_error(result.stdout, parsed, self._iw, iface)
        return WifiScan(start, end, iface, self.backend, self._freqs, tuple(parsed.observations))

    def scan_once(self) -> WifiScan:
        """Run one scan now, retrying with backoff while the radio is busy.

        Raises:
            WifiScanError: with a one-line fix when the scan cannot be done.
        """
        iface = self._resolve_iface()
        delays = iter(self._retry_delays)
        while True:
            try:
                return self._attempt(iface)
            except WifiScanError as exc:
                if exc.kind == "no_device" and self._auto:
                    self._iface = None  # a USB card re-plugged under another name: look again next time
                delay = next(delays, None) if exc.retryable else None
                if delay is None or not self._retry_wait(delay):
                    raise
