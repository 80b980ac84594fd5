"""Bad input never crashes a parser (hypothesis, a few hundred cases each; the long run of 10^5 per
parser is benchmarks/reliability/fuzz_long.py). Each check also asserts resynchronisation."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.reliability.fuzz_long import (
    IW_CORPUS,
    NM_CORPUS,
    RP_NODE,
    RP_VALID,
    X3_VALID_MOTION,
    X3_VALID_REPORT,
    case_generators,
    check_evdev,
    check_iw,
    check_nmcli,
    check_rplidar,
    check_x3,
)
from robot.devices.drivers import evdev

FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
cuts = st.lists(st.integers(0, 400), max_size=6)


def mutated(seeds: list[bytes]) -> st.SearchStrategy[bytes]:
    """A valid seed with random slices replaced by random bytes (or plain random bytes)."""
    def build(seed: bytes, edits: list[tuple[int, int, bytes]]) -> bytes:
        b = bytearray(seed)
        for pos, length, junk in edits:
            i = pos % (len(b) + 1)
            b[i:i + length] = junk
        return bytes(b)

    edit = st.tuples(st.integers(0, 10_000), st.integers(0, 6), st.binary(max_size=6))
    return st.one_of(st.binary(max_size=200),
                     st.builds(build, st.sampled_from(seeds), st.lists(edit, min_size=1, max_size=6)))


@FAST
@given(mutated([X3_VALID_REPORT * 3, X3_VALID_MOTION * 3, X3_VALID_REPORT + X3_VALID_MOTION]), cuts)
def test_x3_codec(data: bytes, chunk_cuts: list[int]) -> None:
    check_x3(data, chunk_cuts)


@FAST
@given(mutated([evdev.encode_frame([(evdev.EV_ABS, 1, -20000), (evdev.EV_KEY, 0x136, 1)]) * 2]))
def test_evdev_reader(data: bytes) -> None:
    check_evdev(data)


@FAST
@given(mutated([t.encode("utf-8", "surrogateescape") for t in IW_CORPUS]))
def test_iw_parser(data: bytes) -> None:
    check_iw(data.decode("utf-8", "surrogateescape"))


@FAST
@given(st.one_of(st.text(max_size=300),
                 mutated([t.encode("utf-8", "surrogateescape") for t in NM_CORPUS]).map(
                     lambda b: b.decode("utf-8", "surrogateescape"))))
def test_nmcli_parser(text: str) -> None:
    check_nmcli(text)


@FAST
@given(mutated([RP_VALID * 2, RP_NODE * 4]), cuts)
def test_rplidar_codec(data: bytes, chunk_cuts: list[int]) -> None:
    check_rplidar(data, chunk_cuts)


@pytest.mark.slow
@pytest.mark.parametrize("target", ["x3", "evdev", "iw", "nmcli", "rplidar"])
def test_long_fuzz_run(target: str) -> None:
    """10^5 random + mutated cases per decoder (what benchmarks/reliability/fuzz_long.py runs)."""
    import random

    gen = case_generators()[target]
    rng = random.Random(f"slow:{target}")
    for _ in range(100_000):
        gen(rng)
