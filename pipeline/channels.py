"""WiFi centre frequency ↔ IEEE channel number (2.4, 5 and 6 GHz bands)."""

from __future__ import annotations


def channel_of(frequency_mhz: int) -> int:
    """IEEE channel number of a centre frequency; 0 if it is in no known band."""
    f = int(frequency_mhz)
    if f == 2484:
        return 14
    if 2412 <= f <= 2472:
        return (f - 2407) // 5
    if 5000 < f < 5900:
        return (f - 5000) // 5
    if 5950 <= f <= 7125:
        return (f - 5950) // 5
    return 0


def is_channel_frequency(frequency_mhz: int) -> bool:
    """True for the exact centre frequency of a 2.4, 5 or 6 GHz channel (2412, 2437, 5180, ...)."""
    f = int(frequency_mhz)
    if f == 2484:
        return True
    base = 2407 if f < 3000 else 5000 if f < 5925 else 5950
    return channel_of(f) != 0 and (f - base) % 5 == 0
