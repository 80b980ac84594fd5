"""Bad input never crashes a parser: long random + mutation fuzzing of every byte/text decoder.

Targets (the check functions are shared with tests/reliability/test_reliability_fuzz.py, which
runs them under hypothesis for a few hundred cases each in the default run):

* `x3`: the X3 board codec (`robot.devices.drivers.x3_protocol`): `FrameDecoder` on both ends (board
  reports, host commands) over random chunking, `parse_report` / `parse_motion` on what it yields;
* `evdev`: `robot.devices.drivers.evdev.decode_events` and the gamepad's `PadState.feed` on the records;
* `iw`: `robot.devices.drivers.iw.parse_scan` and `parse_iw_dev` on mutated real `iw` output;
* `nmcli`: `robot.devices.drivers.nmcli.parse_list` / `split_terse` on mutated real `nmcli -t` output;
* `rplidar`: `robot.devices.drivers.rplidar_protocol` capsule/node streams, descriptors, requests, device
  info, health and configuration answers, and the revolution assembler.

Every check asserts: no exception escapes; every decoded item is well formed; and the decoder
resynchronises — valid input appended after the garbage is still decoded.

    /work/venv/bin/python -m benchmarks.reliability.fuzz_long [--cases 100000] [--seed 0]
        [--targets x3,evdev,iw,nmcli,rplidar]
"""

from __future__ import annotations

import argparse
import contextlib
import random
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

from robot.devices.drivers import evdev, iw, nmcli
from robot.devices.drivers import rplidar_protocol as rp
from robot.devices.drivers import x3_protocol as xp

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
MAC_RE = re.compile(r"[0-9a-f]{2}(:[0-9a-f]{2}){5}")


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    """Split `data` at the (clipped, sorted) cut positions."""
    points = sorted({max(0, min(len(data), c)) for c in cuts})
    out, prev = [], 0
    for p in [*points, len(data)]:
        out.append(data[prev:p])
        prev = p
    return out


# ------------------------------------------------------------------------------- X3 board codec
X3_VALID_REPORT = xp.encode_speed_report(0.12, -0.05, 0.3, 11.9)
X3_VALID_MOTION = xp.encode_motion(0.2, 0.0, -0.4)


def check_x3(data: bytes, cuts: list[int]) -> None:
    """Board and host decoders on garbage + valid frames, fed in arbitrary chunks.

    A torn header in the garbage may claim up to the longest frame length, so resync is only
    owed once that many bytes of valid frames have followed (then the last one must decode)."""
    for device, valid, parse, longest in (
        (xp.BOARD_ID, X3_VALID_REPORT, lambda f: xp.parse_report(f, 0), xp.BOARD_MAX_FRAME_LEN),
        (xp.HOST_ID, X3_VALID_MOTION, xp.parse_motion, xp.HOST_MAX_FRAME_LEN),
    ):
        dec = xp.FrameDecoder(device)
        frames = []
        tail = valid * (longest // len(valid) + 2)
        for chunk in _chunks(data + tail, cuts):
            frames.extend(dec.feed(chunk))
        for f in frames:
            assert xp.frame(f.func, f.payload, device)[-1] == xp.checksum(
                bytes((len(f.payload) + 3, f.func)) + f.payload)
            parse(f)  # never raises, whatever the payload
        assert frames, "the valid frames after the garbage were not decoded"
        assert xp.frame(frames[-1].func, frames[-1].payload, device) == valid, "no resync"
        assert dec.pending < 64
        xp.decode_detailed(data, device)


# ------------------------------------------------------------------------------- evdev
def check_evdev(data: bytes) -> None:
    """Whole 24-byte records out, the partial tail kept; the pad state machine takes any record."""
    from robot.config import Config
    from robot.devices.drivers.gamepad import PadState, profile_for, resolve_profile

    events, rest = evdev.decode_events(data)
    assert len(events) == len(data) // evdev.EVENT_SIZE and len(rest) == len(data) % evdev.EVENT_SIZE
    pad = PadState(resolve_profile(profile_for(Config())), 0.1)
    pad.feed(events)
    state = pad.state(0)
    for v in (state.x, state.y, state.yaw):
        assert -1.0 <= v <= 1.0, state
    pad.take_events()
    # Resync after a torn record: the tail plus fresh whole records still decode to whole records.
    more, _ = evdev.decode_events(rest + evdev.encode_event(evdev.EV_KEY, 0x130, 1) + rest)
    assert len(more) == (2 * len(rest) + evdev.EVENT_SIZE) // evdev.EVENT_SIZE
    evdev.decode_key_bitmap(data[:96])
    if len(data) >= evdev.ABSINFO_SIZE:
        info = evdev.decode_absinfo(data)
        x = evdev.normalise(info.value, info)
        assert -1.0 <= x <= 1.0
        assert -1.0 <= evdev.apply_deadzone(x, 0.1) <= 1.0


# ------------------------------------------------------------------------------- iw / nmcli
IW_VALID = (DATA / "iw" / "scan_modern.txt").read_text(encoding="utf-8", errors="surrogateescape")
IW_CORPUS = [p.read_text(encoding="utf-8", errors="surrogateescape")
             for p in sorted((DATA / "iw").glob("*.txt"))]
NM_VALID = (DATA / "nmcli" / "list_terse.txt").read_text(encoding="utf-8", errors="surrogateescape")
NM_CORPUS = [p.read_text(encoding="utf-8", errors="surrogateescape")
             for p in sorted((DATA / "nmcli").glob("*.txt"))]
_IW_VALID_BSS = {o.bssid for o in iw.parse_scan(IW_VALID, 10**12)}
_NM_VALID_BSS = {o.bssid for o in nmcli.parse_list(NM_VALID, 10**12)}


def _check_obs(obs: list) -> None:
    for o in obs:
        assert MAC_RE.fullmatch(o.bssid), o
        assert isinstance(o.rssi_dbm, int) and isinstance(o.frequency_mhz, int) and isinstance(o.ssid, str)


def check_iw(text: str) -> None:
    """parse_scan on garbage, then garbage followed by a real scan: the real BSSs all come back."""
    _check_obs(iw.parse_scan(text, 10**12, boottime_now_ns=10**12))
    iw.parse_iw_dev(text)
    got = {o.bssid for o in iw.parse_scan(text + "\n" + IW_VALID, 10**12)}
    assert got >= _IW_VALID_BSS, "a valid scan after garbage lost BSSs"


def check_nmcli(text: str) -> None:
    """parse_list on garbage, then garbage followed by real output: every real BSS comes back."""
    _check_obs(nmcli.parse_list(text, 10**12))
    for line in text.splitlines()[:20]:
        nmcli.split_terse(line)
    got = {o.bssid for o in nmcli.parse_list(text + "\n" + NM_VALID, 10**12)}
    assert got >= _NM_VALID_BSS, "valid lines after garbage were lost"


# ------------------------------------------------------------------------------- rplidar
RP_VALID = rp.encode_dense_capsule(12.5, list(range(1000, 1000 + rp.DENSE_SAMPLES)), new_scan=False)
RP_NODE = rp.encode_node(33.0, 1500.0, 47, start=False)


def check_rplidar(data: bytes, cuts: list[int]) -> None:
    """Capsule and node streams resync; every other decoder returns or rejects cleanly."""
    stream = rp.CapsuleStream()
    caps = []
    for chunk in _chunks(data + RP_VALID + RP_VALID, cuts):
        caps.extend(stream.feed(chunk))
    assert caps and caps[-1] == rp.decode_dense_capsule(RP_VALID), "capsule stream did not resync"
    asm = rp.ScanAssembler()
    asm.push_capsules(caps)
    nodes = list(rp.NodeStream().feed(data + RP_NODE * 2))
    assert nodes and nodes[-1] == rp.decode_node(RP_NODE), "node stream did not resync"
    rp.decode_request(data)
    rp.decode_descriptor(data[:7])
    for decoder in (rp.DeviceInfo.decode, rp.Health.decode):
        with contextlib.suppress(ValueError):  # a clean rejection of a short/invalid payload
            decoder(data)
    for conf in (0x70, 0x71, 0x75, 0x7F):
        with contextlib.suppress(ValueError):
            rp.conf_value(conf, rp.decode_conf_answer(data, conf))


# ------------------------------------------------------------------------------- the long run
def _mutate(rng: random.Random, seed: bytes) -> bytes:
    """Byte flips, insertions, deletions, duplications and splices of a valid seed."""
    b = bytearray(seed)
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(5)
        i = rng.randrange(len(b) + 1)
        if op == 0 and b:
            b[min(i, len(b) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 2 and b:
            del b[i:i + rng.randint(1, 8)]
        elif op == 3 and b:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randint(1, 32)]
        else:
            b[i:i] = bytes((0xFF, 0xFC, 0xA5, 0x5A, 0x0A, 0x13)[rng.randrange(6)] for _ in range(3))
    return bytes(b)


def _random_bytes(rng: random.Random, n: int) -> bytes:
    return rng.randbytes(rng.randint(0, n))


def _text(b: bytes) -> str:
    return b.decode("utf-8", "surrogateescape")


def case_generators() -> dict[str, Callable[[random.Random], None]]:
    """target → one random case (half random bytes, half mutations of valid input)."""
    x3_seeds = [X3_VALID_REPORT, X3_VALID_MOTION, xp.encode_encoder_report((1, -2, 3, -4)),
                xp.encode_imu_report((0.1, 0.2, 0.3), (0.0, 0.0, 9.8), (1.0, 2.0, 3.0)),
                xp.encode_version_reply(3, 5)]
    rp_seeds = [RP_VALID * 2, RP_NODE * 5, rp.encode_descriptor(84, 1, 0x84)]

    def x3(rng: random.Random) -> None:
        data = _random_bytes(rng, 96) if rng.random() < 0.5 else _mutate(rng, b"".join(
            rng.choice(x3_seeds) for _ in range(rng.randint(1, 4))))
        check_x3(data, [rng.randrange(len(data) + 1) for _ in range(rng.randint(0, 6))])

    def ev(rng: random.Random) -> None:
        if rng.random() < 0.5:
            data = _random_bytes(rng, 24 * 8)
        else:
            recs = b"".join(evdev.encode_event(rng.choice((0, 1, 3, 4)), rng.randrange(0x300),
                                               rng.randint(-2**31, 2**31 - 1))
                            for _ in range(rng.randint(1, 8)))
            data = _mutate(rng, recs)
        check_evdev(data)

    def iw_case(rng: random.Random) -> None:
        src = rng.choice(IW_CORPUS).encode("utf-8", "surrogateescape")
        data = _random_bytes(rng, 200) if rng.random() < 0.3 else _mutate(rng, src)
        check_iw(_text(data))

    def nm_case(rng: random.Random) -> None:
        src = rng.choice(NM_CORPUS).encode("utf-8", "surrogateescape")
        data = _random_bytes(rng, 200) if rng.random() < 0.3 else _mutate(rng, src)
        check_nmcli(_text(data))

    def rp_case(rng: random.Random) -> None:
        data = _random_bytes(rng, 200) if rng.random() < 0.5 else _mutate(rng, rng.choice(rp_seeds))
        check_rplidar(data, [rng.randrange(len(data) + 1) for _ in range(rng.randint(0, 4))])

    return {"x3": x3, "evdev": ev, "iw": iw_case, "nmcli": nm_case, "rplidar": rp_case}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=100_000, help="cases per target")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", default="x3,evdev,iw,nmcli,rplidar")
    args = ap.parse_args()
    gens = case_generators()
    failures = 0
    for name in args.targets.split(","):
        rng = random.Random(f"{args.seed}:{name}")
        t0 = time.perf_counter()
        bad = 0
        for i in range(args.cases):
            try:
                gens[name](rng)
            except Exception as exc:  # report the first few, with a way to replay them
                bad += 1
                if bad <= 3:  # replay: random.Random().setstate(state) before the case
                    print(f"  {name} case {i}: {type(exc).__name__}: {exc}", file=sys.stderr)
        failures += bad
        took = time.perf_counter() - t0
        print(f"{name:8s} {args.cases:8d} cases  {bad:5d} failures  {took:7.1f} s", flush=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
