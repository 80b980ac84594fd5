"""`iw` scan text → BssObservation for every output variant of research/hardware.md §3.2."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.errors import InputError
from robot.devices.drivers.iw import (
    RunResult,
    classify_failure,
    parse_iw_dev,
    parse_scan,
    percent_to_dbm,
    scan_command,
    sysfs_wireless_interfaces,
    unescape_ssid,
    validate_iface,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "iw"
NOW = 1_700_000_000_000_000_000
MS = 1_000_000


def fixture(name: str) -> str:
    return (DATA / name).read_text(encoding="utf-8")


def by_bssid(text: str, **kwargs) -> dict:
    return {o.bssid: o for o in parse_scan(text, NOW, **kwargs)}


def test_modern_output_freq_with_offset_associated_and_ages() -> None:
    obs = by_bssid(fixture("scan_modern.txt"))
    assert sorted(obs) == [f"a0:b1:c2:d3:e4:0{i}" for i in range(1, 6)]  # uppercase MAC lowered
    assoc = obs["a0:b1:c2:d3:e4:01"]
    assert (assoc.ssid, assoc.frequency_mhz, assoc.rssi_dbm) == ("Office", 2437, -41)
    assert assoc.seen_ns == NOW - 120 * MS  # "ms ago" wins over boottime when both exist
    assert obs["a0:b1:c2:d3:e4:03"].frequency_mhz == 2462
    assert obs["a0:b1:c2:d3:e4:03"].rssi_dbm == -88
    assert obs["a0:b1:c2:d3:e4:04"].seen_ns == NOW - 22_465 * MS


def test_probe_response_ssid_wins_over_beacon_and_ie_lists() -> None:
    # The trap lines "* SSID List" and the beacon-frame SSID must not replace the BSS's SSID.
    names = {o.ssid for o in parse_scan(fixture("scan_modern.txt"), NOW)}
    assert names == {"Office", "Campus", "OldCache", "Office-5G"}


def test_stale_cache_entries_and_other_channels_are_dropped() -> None:
    kept = by_bssid(
        fixture("scan_modern.txt"), not_before_ns=NOW - 1500 * MS, frequencies_mhz=(2412, 2437, 2462)
    )
    # e4:04 was last heard 22.5 s ago (cfg80211 cache); e4:05 is a 5 GHz entry from another scan.
    assert sorted(kept) == ["a0:b1:c2:d3:e4:01", "a0:b1:c2:d3:e4:02", "a0:b1:c2:d3:e4:03"]


def test_stale_cut_is_exact_at_the_boundary() -> None:
    text = fixture("scan_modern.txt")
    assert "a0:b1:c2:d3:e4:03" in by_bssid(text, not_before_ns=NOW - 185 * MS)
    assert "a0:b1:c2:d3:e4:03" not in by_bssid(text, not_before_ns=NOW - 184 * MS)


def test_old_iw_integer_freq_literal_spaces_and_utf8() -> None:
    obs = by_bssid(fixture("scan_old_iw.txt"))
    assert obs["00:11:22:33:44:55"].ssid == "My Home Net"
    assert obs["00:11:22:33:44:55"].frequency_mhz == 2412
    assert obs["00:11:22:33:44:66"].ssid == "Café"
    assert obs["00:11:22:33:44:66"].seen_ns == NOW  # "0 ms ago"
    assert obs["00:11:22:33:44:77"].rssi_dbm == -90


def test_escaped_and_hidden_ssids() -> None:
    obs = by_bssid(fixture("scan_escaped_ssids.txt"))
    assert obs["10:00:00:00:00:01"].ssid == " lead and trail "
    assert obs["10:00:00:00:00:02"].ssid == "back\\slash"
    assert obs["10:00:00:00:00:03"].ssid == "Café"
    assert obs["10:00:00:00:00:04"].ssid == ""  # hidden: "SSID: " and nothing else
    assert obs["10:00:00:00:00:05"].ssid == ""  # hidden: zero-filled
    assert obs["10:00:00:00:00:06"].ssid == "bad\\xff"  # not UTF-8: kept as escape text


@pytest.mark.parametrize(
    ("escaped", "plain"),
    [(r"a\x20b", "a b"), (r"\x41\x42", "AB"), ("plain", "plain"), (r"\xe2\x82\xac", "€"), ("", "")],
)
def test_unescape_ssid(escaped: str, plain: str) -> None:
    assert unescape_ssid(escaped) == plain


def test_signal_variants() -> None:
    obs = by_bssid(fixture("scan_signal_variants.txt"))
    assert obs["20:00:00:00:00:01"].rssi_dbm == percent_to_dbm(60) == -64
    assert obs["20:00:00:00:00:02"].rssi_dbm == -53  # "-52.-50" = -52.5 dBm, rounded away from 0
    assert obs["20:00:00:00:00:03"].rssi_dbm == -61
    assert "20:00:00:00:00:04" not in obs  # no signal line: unusable for a fingerprint


def test_boottime_only_uses_the_boottime_clock() -> None:
    boot_now = 100_400 * MS  # CLOCK_BOOTTIME 100.400 s when iw finished
    obs = by_bssid(fixture("scan_boottime_only.txt"), boottime_now_ns=boot_now)
    assert obs["30:00:00:00:00:01"].seen_ns == NOW - 150 * MS
    assert obs["30:00:00:00:00:02"].seen_ns == NOW - 1400 * MS
    text = fixture("scan_boottime_only.txt")
    fresh = by_bssid(text, boottime_now_ns=boot_now, not_before_ns=NOW - 500 * MS)
    assert sorted(fresh) == ["30:00:00:00:00:01"]
    # Without the paired clock reading the age is unknown: counted as seen now.
    assert {o.seen_ns for o in parse_scan(fixture("scan_boottime_only.txt"), NOW)} == {NOW}


def test_duplicate_bssid_keeps_the_newest_and_garbage_is_ignored() -> None:
    text = (
        "BSS 01:02:03:04:05:06(on wlan0)\n\tfreq: 2412\n\tsignal: -70.00 dBm\n\tlast seen: 900 ms ago\n"
        "\tSSID: x\nnot a bss line\nBSS 01:02:03:04:05:06(on wlan1)\n\tfreq: 2412\n"
        "\tsignal: -60.00 dBm\n\tlast seen: 100 ms ago\n\tSSID: x\n"
    )
    (only,) = parse_scan(text, NOW)
    assert (only.rssi_dbm, only.seen_ns) == (-60, NOW - 100 * MS)
    assert parse_scan("", NOW) == []
    assert parse_scan("scan aborted!\n", NOW) == []


def test_bss_line_variants() -> None:
    body = "\tfreq: 2412\n\tsignal: -60.00 dBm\n\tlast seen: 10 ms ago\n\tSSID: x\n"
    for head in ("BSS 0a:0b:0c:0d:0e:0f(on wlan0)", "BSS 0a:0b:0c:0d:0e:0f (on wlan0)",
                 "BSS 0a:0b:0c:0d:0e:0f", "BSS 0a:0b:0c:0d:0e:0f(on wlan0) -- authenticated"):
        (obs,) = parse_scan(head + "\n" + body, NOW)
        assert obs.bssid == "0a:0b:0c:0d:0e:0f" and obs.seen_ns == NOW - 10 * MS


def test_crlf_lines_parse_the_same() -> None:
    text = fixture("scan_old_iw.txt")
    assert parse_scan(text.replace("\n", "\r\n"), NOW) == parse_scan(text, NOW)


@pytest.mark.parametrize(
    ("name", "errno", "kind", "retryable", "needle"),
    [
        ("err_ebusy.txt", 16, "busy", True, "already running"),
        ("err_eperm.txt", 1, "permission", False, "setcap cap_net_admin+ep"),
        ("err_enetdown.txt", 100, "down", False, "ip link set wlan0 up"),
        ("err_enodev.txt", 19, "no_device", False, "iw dev"),
        ("err_einval.txt", 22, "invalid", False, "frequencies_mhz"),
        ("err_erfkill.txt", 132, "rfkill", False, "rfkill unblock wifi"),
    ],
)
def test_error_outputs_and_exit_codes(name: str, errno: int, kind: str, retryable: bool, needle: str) -> None:
    result = RunResult(256 - errno, "", fixture(name))
    err = classify_failure(result, "/usr/sbin/iw", "wlan0")
    assert err is not None
    assert (err.kind, err.retryable) == (kind, retryable)
    assert needle in str(err)
    assert "\n" not in str(err)
    # Only the exit status (stderr lost or translated): the same classification.
    bare = classify_failure(RunResult(256 - errno, "", "kommando fehlgeschlagen"), "iw", "wlan0")
    assert bare is not None and bare.kind == kind


def test_nl80211_missing_aborted_success_and_unknown() -> None:
    err = classify_failure(RunResult(1, "", fixture("err_nl80211.txt")), "iw", "wlan0")
    assert err is not None and err.kind == "no_nl80211" and not err.retryable
    aborted = classify_failure(RunResult(0, fixture("scan_aborted.txt"), ""), "iw", "wlan0")
    assert aborted is not None and aborted.kind == "aborted" and aborted.retryable
    assert classify_failure(RunResult(0, fixture("scan_modern.txt"), ""), "iw", "wlan0") is None
    usage = classify_failure(RunResult(1, "", fixture("err_usage.txt")), "iw", "wlan0")
    assert usage is not None and usage.kind == "unknown" and not usage.retryable
    assert str(usage) == "iw failed: Usage:\tiw [options] command"  # one line, not the whole help


def test_permission_message_names_the_real_binary(tmp_path: Path) -> None:
    real = tmp_path / "iw-5.19"
    real.write_text("#!/bin/sh\n")
    real.chmod(0o755)
    link = tmp_path / "iw"
    link.symlink_to(real)
    err = classify_failure(RunResult(255, "", fixture("err_eperm.txt")), str(link), "wlan0")
    assert f"setcap cap_net_admin+ep {real}" in str(err)


def test_scan_command_is_an_argument_list() -> None:
    assert scan_command("iw", "wlan0", (2412, 2437, 2462)) == [
        "iw", "dev", "wlan0", "scan", "freq", "2412", "2437", "2462",
    ]
    assert scan_command("/usr/sbin/iw", "wlP1p1s0", (2412,), flush=True) == [
        "/usr/sbin/iw", "dev", "wlP1p1s0", "scan", "flush", "freq", "2412",
    ]
    assert scan_command("iw", "wlan0", ()) == ["iw", "dev", "wlan0", "scan"]


@pytest.mark.parametrize("bad", ["", "wlan0; reboot", "-x", "a/b", "wl an0", "x" * 16, "$(id)"])
def test_bad_interface_names_are_refused(bad: str) -> None:
    with pytest.raises(InputError):
        validate_iface(bad)


def test_good_interface_names() -> None:
    for name in ("wlan0", "wlP1p1s0", "wlx00c0ca123456", "wlan0.1", "mon0"):
        assert validate_iface(name) == name


def test_parse_iw_dev_and_sysfs(tmp_path: Path) -> None:
    interfaces = parse_iw_dev(fixture("iw_dev.txt"))
    assert [(i.name, i.type) for i in interfaces] == [("mon0", "monitor"), ("wlP1p1s0", "managed")]
    assert interfaces[1].phy == "phy#1"
    for name, wireless in (("eth0", False), ("wlan0", True), ("lo", False)):
        (tmp_path / name).mkdir()
        if wireless:
            (tmp_path / name / "wireless").mkdir()
    assert sysfs_wireless_interfaces(tmp_path) == ["wlan0"]
    assert sysfs_wireless_interfaces(tmp_path / "missing") == []


@pytest.mark.parametrize(
    ("percent", "dbm"), [(100, -40), (0, -100), (44, -74), (32, -81), (14, -92), (150, -40)]
)
def test_percent_to_dbm_inverts_networkmanager(percent: int, dbm: int) -> None:
    # NetworkManager's own test values: -74 dBm → 44 %, -81 → 32 %, -92 → 14 % (±1 dB back).
    assert abs(percent_to_dbm(percent) - dbm) <= 1
