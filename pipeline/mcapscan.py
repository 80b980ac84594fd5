"""Every record that still reads in an MCAP file, and what does not (for `wifi-survey recover`).

`scan_mcap(data)` walks an MCAP file's bytes record by record (format: https://mcap.dev/spec)
and keeps the schemas, channels, messages and metadata records it can read. It checks what the
format lets one check, and names each failure in `McapScan.damage` (empty: a healthy file):

* the framing: magic, record lengths, opcodes, a Data End record, the footer and the end magic
  (a crashed recorder leaves neither summary nor footer);
* chunks: the compression, the uncompressed size and CRC (when the writer stored one) and the
  records inside;
* the indexes readers seek with: every message index must list exactly the messages of the
  chunk before it, every chunk index must point at a chunk of that length, the statistics must
  count the messages there are; the data section and summary CRCs when present.

After a break in the framing the chunks that follow are found again through the summary's chunk
index (when the footer survived); schemas and channels lost with a chunk are taken from the
summary's copies. Messages of unreadable chunks are counted from their message indexes (`lost`).

A changed byte inside a message of a chunk without a CRC (rosbags' writer, libmcap 0.8) cannot
be detected by any reader: such a file reads as healthy.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field

MAGIC = b"\x89MCAP0\r\n"
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _CHUNK_INDEX, _STATISTICS, _METADATA, _DATA_END = 0x07, 0x08, 0x0B, 0x0C, 0x0F
_OP_NAMES = {_HEADER: "header", _SCHEMA: "schema", _CHANNEL: "channel", _MESSAGE: "message", _CHUNK: "chunk",
             _MESSAGE_INDEX: "message index", _CHUNK_INDEX: "chunk index", _STATISTICS: "statistics",
             _METADATA: "metadata", _DATA_END: "data end"}
_MAX_OPCODE = 0x0F  # 0x10–0x7F are reserved: such a byte where a record starts is damage
_MAX_CHUNK = 1 << 30  # an uncompressed chunk claiming more is a damaged length field
_FOOTER_LEN = 1 + 8 + 20 + len(MAGIC)


class NotMcap(ValueError):
    """The bytes are not an MCAP file at all."""


class _Bad(Exception):
    """A record whose body does not parse."""


class _Body:
    """Little-endian field reader over one record body (raises _Bad past its end)."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise _Bad
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        try:
            return self.take(self.u32()).decode()
        except UnicodeDecodeError:
            raise _Bad from None

    def strings(self) -> dict[str, str]:
        inner = _Body(self.take(self.u32()))
        out: dict[str, str] = {}
        while inner.pos < len(inner.data):
            key = inner.string()
            out[key] = inner.string()
        return out

    def rest(self) -> bytes:
        return self.take(len(self.data) - self.pos)


Schema = tuple[str, str, str]  # name, encoding, definition text
Channel = tuple[str, str, int, dict[str, str]]  # topic, message encoding, schema id, metadata
Message = tuple[int, int, bytes]  # channel id, log time ns, data


@dataclass
class McapScan:
    """What an MCAP file still holds."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # Metadata records by name
    damage: list[str] = field(default_factory=list)
    lost: int = 0  # messages of unreadable chunks (as their message indexes count them)
    kept_bytes: int = 0  # bytes of the data section that were read
    data_end: int = 0  # where the data section ends (summary, footer or end of file)


@dataclass
class _Chunk:
    """A chunk as read: its length, and the messages it held (to check the indexes against)."""

    length: int
    ok: bool  # decoded and every record inside read
    index: dict[int, set[tuple[int, int]]] = field(default_factory=dict)  # channel -> {(log time, offset)}


def _records(data: bytes, pos: int, end: int) -> Iterator[tuple[int | None, bytes, int, int]]:
    """(opcode, body, start, next) of each record from `pos`; opcode None where the framing breaks."""
    while pos < end:
        if pos + 9 > end:
            yield None, b"", pos, end
            return
        op = data[pos]
        (n,) = struct.unpack_from("<Q", data, pos + 1)
        if op == 0 or (_MAX_OPCODE < op < 0x80) or pos + 9 + n > end:
            yield None, b"", pos, end
            return
        yield op, data[pos + 9:pos + 9 + n], pos, pos + 9 + n
        pos += 9 + n


def _definition(scan: McapScan, op: int, body: bytes, only_new: bool = False) -> None:
    """A schema or channel record into `scan` (`only_new`: keep one read before, e.g. the data
    section's over the summary's copy, which may be the damaged one)."""
    b = _Body(body)
    if op == _SCHEMA:
        sid = b.u16()
        name, encoding = b.string(), b.string()
        try:
            schema = (name, encoding, b.take(b.u32()).decode())
        except UnicodeDecodeError:
            raise _Bad from None
        if not (only_new and sid in scan.schemas):
            scan.schemas[sid] = schema
    else:
        cid, sid = b.u16(), b.u16()
        topic, encoding = b.string(), b.string()
        channel = (topic, encoding, sid, b.strings())
        if not (only_new and cid in scan.channels):
            scan.channels[cid] = channel


def _message(body: bytes) -> Message:
    m = _Body(body)
    cid, _sequence, log_time, _publish_time = m.u16(), m.u32(), m.u64(), m.u64()
    return cid, log_time, m.rest()


def _read_chunk(scan: McapScan, body: bytes, at: int) -> _Chunk:
    """The chunk's definitions and messages into `scan`, record by record: a damaged record costs
    itself, a break in the framing the rest of the chunk, a failed checksum or decoding all of it."""
    from rosbags.rosbag2.storage_mcap import decompress

    chunk = _Chunk(len(body) + 9, ok=False)
    try:
        b = _Body(body)
        _start, _end, size, crc = b.u64(), b.u64(), b.u64(), b.u32()
        compression = b.string()
        packed = b.take(b.u64())
        if size > _MAX_CHUNK:
            return chunk
        raw = decompress(packed, compression, size, crc)
    except Exception:  # _Bad, a checksum or size mismatch, a decompressor's own error: the chunk is lost
        return chunk
    chunk.ok = True
    for op, rec, start, _next in _records(raw, 0, len(raw)):
        if op is None:
            scan.damage.append(f"the records of the chunk at byte {at} are unreadable from its byte {start}")
            chunk.ok = False
            break
        try:
            if op in (_SCHEMA, _CHANNEL):
                _definition(scan, op, rec)
            elif op == _MESSAGE:
                message = _message(rec)
                scan.messages.append(message)
                chunk.index.setdefault(message[0], set()).add((message[1], start))
        except _Bad:
            scan.damage.append(f"a damaged {_OP_NAMES[op]} record in the chunk at byte {at}")
            chunk.ok = False
    return chunk


def _index_entries(body: bytes) -> tuple[int, set[tuple[int, int]]]:
    b = _Body(body)
    cid = b.u16()
    inner = _Body(b.take(b.u32()))
    entries = set()
    while inner.pos < len(inner.data):
        entries.add((inner.u64(), inner.u64()))
    return cid, entries


def _footer(data: bytes) -> tuple[int, int, int] | None:
    """(summary_start, summary_offset_start, summary_crc) when the file ends with a footer."""
    if len(data) < len(MAGIC) + _FOOTER_LEN or not data.endswith(MAGIC):
        return None
    at = len(data) - _FOOTER_LEN
    if data[at] != _FOOTER or struct.unpack_from("<Q", data, at + 1)[0] != 20:
        return None
    return struct.unpack_from("<QQI", data, at + 9)


def scan_mcap(data: bytes) -> McapScan:
    """Read every record of an MCAP file that still reads (see the module docstring).

    Raises:
        NotMcap: neither the start magic nor a header record: not an MCAP file.
    """
    scan = McapScan(kept_bytes=len(MAGIC))
    if not data.startswith(MAGIC):
        if len(data) <= len(MAGIC) or data[len(MAGIC)] != _HEADER:
            raise NotMcap("no MCAP magic at its start")
        scan.damage.append("the magic at the start of the file is damaged")
    footer = _footer(data)
    footer_at = len(data) - _FOOTER_LEN if footer else len(data)
    summary_start = footer[0] if footer else 0  # 0: the file has no summary section
    if summary_start and not len(MAGIC) < summary_start <= footer_at:
        scan.damage.append("the footer points outside the file")
        summary_start = 0
    scan.data_end = summary_start or footer_at
    chunks: dict[int, _Chunk] = {}
    last: _Chunk | None = None
    broken_at, data_end_seen, bad_chunks, bad_indexes = None, False, 0, 0
    for op, body, start, nxt in _records(data, len(MAGIC), scan.data_end):
        if op is None:
            broken_at = start
            break
        try:
            if op == _HEADER:
                profile = _Body(body).string()
                if profile != "ros2":
                    scan.damage.append(f"the header's profile is {profile!r}, not ros2")
            elif op in (_SCHEMA, _CHANNEL):
                _definition(scan, op, body)
            elif op == _MESSAGE:
                scan.messages.append(_message(body))
            elif op == _CHUNK:
                last = chunks[start] = _read_chunk(scan, body, start)
                if not last.ok and not last.index:
                    bad_chunks += 1
                    continue
            elif op == _MESSAGE_INDEX:
                cid, entries = _index_entries(body)
                have = last.index.get(cid, set()) if last is not None else set()
                if last is not None and not last.ok:
                    scan.lost += len(entries - have)  # listed, but not among what was read
                elif last is None or entries != have:
                    bad_indexes += 1
            elif op == _METADATA:
                b = _Body(body)
                name = b.string()
                scan.metadata[name] = b.strings()
            elif op == _DATA_END:
                data_end_seen = True
                expected = _Body(body).u32()
                if expected and zlib.crc32(data[:start]) != expected:
                    scan.damage.append("the data section's CRC does not match")
        except _Bad:
            scan.damage.append(f"a damaged {_OP_NAMES.get(op, f'0x{op:02x}')} record at byte {start}")
            continue
        scan.kept_bytes += nxt - start
        if data_end_seen:
            break
    if bad_chunks:
        scan.damage.append(f"{bad_chunks} chunk(s) unreadable (checksum or decoding failed)")
    if bad_indexes:
        scan.damage.append(f"{bad_indexes} message index record(s) that do not match their chunk")
    if broken_at is not None:
        scan.damage.append(f"records unreadable from byte {broken_at} of {len(data)}")
    if footer is None:
        scan.damage.append(f"no summary and footer (the file ends after {len(data)} bytes: a crash)")
    else:
        if not data_end_seen and broken_at is None:
            scan.damage.append("no data end record before the summary")
        _summary(scan, data, summary_start, footer, chunks, broken_at)
    return scan


def _summary(scan: McapScan, data: bytes, summary_start: int, footer: tuple[int, int, int],
             chunks: dict[int, _Chunk], broken_at: int | None) -> None:
    """Check the summary against the data section; read the chunks a broken record hid."""
    footer_at = len(data) - _FOOTER_LEN
    crc = footer[2]
    if crc and zlib.crc32(data[summary_start or footer_at:footer_at + 1 + 8 + 16]) != crc:
        scan.damage.append("the summary's CRC does not match")
    if not summary_start:
        return
    statistics: int | None = None
    for op, body, start, _next in _records(data, summary_start, footer_at):
        if op is None:
            scan.damage.append(f"summary records unreadable from byte {start}")
            return
        try:
            if op in (_SCHEMA, _CHANNEL):
                _definition(scan, op, body, only_new=True)
            elif op == _CHUNK_INDEX:
                b = _Body(body)
                b.u64(), b.u64()
                offset, length = b.u64(), b.u64()
                if offset in chunks:
                    if chunks[offset].length != length:
                        scan.damage.append(f"the chunk index entry for byte {offset} has a wrong length")
                elif broken_at is not None and broken_at < offset and offset + length <= scan.data_end:
                    _hidden_chunk(scan, data, offset, length, chunks)
                elif broken_at is None:
                    scan.damage.append(f"a chunk index entry points at byte {offset}, where no chunk is")
            elif op == _STATISTICS:
                statistics = _Body(body).u64()
        except _Bad:
            scan.damage.append(f"a damaged {_OP_NAMES.get(op, 'summary')} record at byte {start} (summary)")
    if statistics is not None and not scan.damage and statistics != len(scan.messages):
        scan.damage.append(f"the summary's statistics count {statistics} messages, the file holds "
                           f"{len(scan.messages)}")


def _hidden_chunk(scan: McapScan, data: bytes, offset: int, length: int, chunks: dict[int, _Chunk]) -> None:
    """The chunk record the chunk index places at `offset` (after a break in the framing)."""
    for op, body, _start, _next in _records(data, offset, offset + length):
        if op == _CHUNK:
            chunks[offset] = _read_chunk(scan, body, offset)
            if chunks[offset].index or chunks[offset].ok:
                scan.kept_bytes += length
                return
        break
    scan.damage.append(f"the chunk at byte {offset} unreadable")
