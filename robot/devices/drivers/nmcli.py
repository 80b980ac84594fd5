"""WiFi scans through NetworkManager's `nmcli` (the fallback when `iw` may not scan).

Lower fidelity than `iw`, and recorded as backend "nmcli" so exports can tell: NetworkManager
reports a 0-100 % quality (converted back to dBm, ±1 dB, saturated at -40 and -100 dBm), cannot
restrict the channels (its scans are full scans), rate-limits rescans, and keeps entries for
minutes with their last signal, with no per-entry age (research/hardware.md §3.5).
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Collection
from pathlib import Path

from pipeline.text import surrogates_to_escapes
from robot.config import Config
from robot.core.clock import Clock
from robot.devices import BssObservation, WifiScan
from robot.devices.drivers.iw import (
    PeriodicScanner,
    Runner,
    RunResult,
    WifiScanError,
    detect_interface,
    percent_to_dbm,
    run_command,
    validate_iface,
)

FIELDS = "BSSID,SSID,CHAN,FREQ,SIGNAL"
_MAC_RE = re.compile(r"[0-9A-Fa-f]{2}(?::[0-9A-Fa-f]{2}){5}")
_FREQ_RE = re.compile(r"(\d+)")


def nmcli_command(nmcli_path: str, iface: str | None, rescan: str = "yes") -> list[str]:
    """`nmcli -t -e yes -f BSSID,SSID,CHAN,FREQ,SIGNAL dev wifi list [ifname IFACE] --rescan yes`."""
    argv = [nmcli_path, "-t", "-e", "yes", "-f", FIELDS, "device", "wifi", "list"]
    if iface:
        argv += ["ifname", validate_iface(iface)]
    return [*argv, "--rescan", rescan]


def split_terse(line: str) -> list[str]:
    r"""Split one line of nmcli's terse output on unescaped ':' (`\:` is a colon, `\\` a backslash)."""
    fields: list[str] = []
    current: list[str] = []
    chars = iter(line)
    for ch in chars:
        if ch == "\\":
            current.append(next(chars, "\\"))
        elif ch == ":":
            fields.append("".join(current))
            current = []
        else:
            current.append(ch)
    fields.append("".join(current))
    return fields


def parse_list(
    text: str, now_ns: int, *, frequencies_mhz: Collection[int] | None = None
) -> list[BssObservation]:
    """Parse `nmcli -t -f BSSID,SSID,CHAN,FREQ,SIGNAL dev wifi list` output.

    Every entry is stamped `now_ns`: nmcli gives no age per entry (that is part of its lower
    fidelity). Lines that do not have the five fields are skipped.
    """
    wanted = set(frequencies_mhz) if frequencies_mhz else None
    found: dict[str, BssObservation] = {}
    for line in text.splitlines():
        parts = split_terse(line.rstrip("\r"))
        if len(parts) != 5:
            continue
        bssid, ssid, _chan, freq_text, signal = parts
        freq_match = _FREQ_RE.match(freq_text.strip())
        if not _MAC_RE.fullmatch(bssid) or not freq_match or not signal.strip().isdigit():
            continue
        freq = int(freq_match.group(1))
        if wanted is not None and freq not in wanted:
            continue
        bssid = bssid.lower()
        # Undecodable SSID bytes (stdout is decoded with surrogateescape) become \xNN text, as iw's
        # parser does: a surrogate would make the scan unserializable (UTF-8) and lose it.
        obs = BssObservation(bssid, surrogates_to_escapes(ssid), freq, percent_to_dbm(int(signal)), now_ns)
        if bssid not in found or obs.rssi_dbm > found[bssid].rssi_dbm:
            found[bssid] = obs
    return list(found.values())


def classify_failure(result: RunResult) -> WifiScanError | None:
    """nmcli's exit status and `Error: …` text → an error with a one-line fix (None on success)."""
    if result.returncode == 0:
        return None
    text = result.stderr.strip() or result.stdout.strip()
    first = text.splitlines()[0] if text else f"exit status {result.returncode}"
    low = first.lower()
    if "scanning not allowed" in low:
        # NetworkManager's rescan rate limit (or the device is unavailable): the next period may work.
        reason = first.removeprefix("Error: ")
        return WifiScanError("refused", f"NetworkManager refused a rescan: {reason}", True)
    if result.returncode == 8 or "networkmanager is not running" in low:
        return WifiScanError(
            "not_running", "NetworkManager is not running: `sudo systemctl start NetworkManager` (or use iw)"
        )
    if "not authorized" in low or "insufficient privileges" in low or "permission" in low:
        return WifiScanError(
            "permission", "NetworkManager (polkit) refused the rescan: run from a login session or as root"
        )
    if result.returncode == 10 or "no wi-fi device" in low or "not found" in low:
        return WifiScanError("no_device", f"nmcli: {first.removeprefix('Error: ')}: set [wifi] iface")
    return WifiScanError("unknown", f"nmcli failed: {first}")


class NmcliScanner(PeriodicScanner):
    """`robot.devices.WifiScanner` over `nmcli … dev wifi list --rescan yes` (backend "nmcli").

    Args:
        config: uses [wifi] iface ("auto" lets NetworkManager pick), frequencies_mhz (a filter only:
            NM scans every channel), period_s (NM rate-limits rescans, so expect repeats).
        clock: stamps.
        runner: how commands are run (tests inject fakes).
        nmcli_path: the nmcli executable.
    """

    backend = "nmcli"

    def __init__(
        self,
        config: Config,
        clock: Clock,
        *,
        runner: Runner = run_command,
        nmcli_path: str = "nmcli",
        sys_class_net: Path = Path("/sys/class/net"),
    ) -> None:
        wifi = config.wifi
        super().__init__(clock, wifi.period_s)
        self._auto = wifi.iface == "auto"
        self._iface = None if self._auto else validate_iface(wifi.iface)
        self._freqs = tuple(int(f) for f in wifi.frequencies_mhz)
        self._runner = runner
        self._nmcli = nmcli_path
        self._sys_class_net = sys_class_net
        # `--rescan yes` waits up to 15 s for NetworkManager (research/hardware.md §3.5).
        self.timeout_s = 20.0

    def scan_once(self) -> WifiScan:
        """Ask NetworkManager for a rescan and its list.

        Raises:
            WifiScanError: with a one-line fix (retryable when NM only rate-limited us).
        """
        if self._iface is None:  # "auto": name the card when sysfs shows one, else let NM choose
            self._iface = detect_interface("iw", self._runner, self._sys_class_net)
        argv = nmcli_command(self._nmcli, self._iface)
        start = self._clock.now_ns()
        try:
            result = self._runner(argv, self.timeout_s)
        except FileNotFoundError:
            message = f"{self._nmcli}: not found (install network-manager, or use iw)"
            raise WifiScanError("not_found", message) from None
        except subprocess.TimeoutExpired:
            raise WifiScanError("timeout", f"nmcli took over {self.timeout_s:g} s", True) from None
        end = self._clock.now_ns()
        failure = classify_failure(result)
        if failure is not None:
            if failure.kind == "no_device" and self._auto:
                self._iface = None
            raise failure
        bss = parse_list(result.stdout, end, frequencies_mhz=self._freqs)
        return WifiScan(start, end, self._iface or "auto", self.backend, self._freqs, tuple(bss))

