"""MCAP records: the magic, the opcodes and the byte encodings the writer and the reader share.

MCAP (https://mcap.dev/spec) is a sequence of records ``opcode u8, length u64, body``; strings are
``u32 length + UTF-8`` and maps ``u32 byte length + key/value pairs``, all little endian.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence

MAGIC = b"\x89MCAP0\r\n"
CDR_LE = b"\x00\x01\x00\x00"  # CDR encapsulation header, little endian

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

MSG_HDR = 31  # opcode u8 + length u64 + channel_id u16 + sequence u32 + log_time u64 + publish_time u64


def pstr(s: str) -> bytes:
    """An MCAP string: u32 byte length, UTF-8."""
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def pmap(d: Mapping[str, str]) -> bytes:
    """An MCAP map<string, string>: u32 byte length, then key/value strings."""
    body = b"".join(pstr(k) + pstr(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def record(op: int, body: bytes) -> bytes:
    """One record: opcode, body length, body."""
    return struct.pack("<BQ", op, len(body)) + body


def str_at(buf, p: int) -> tuple[str, int]:
    """The MCAP string at offset ``p`` of ``buf`` and the offset after it."""
    (n,) = struct.unpack_from("<I", buf, p)
    return bytes(buf[p + 4: p + 4 + n]).decode(), p + 4 + n


def map_at(buf, p: int) -> tuple[dict[str, str], int]:
    """The MCAP map at offset ``p`` of ``buf`` and the offset after it."""
    (n,) = struct.unpack_from("<I", buf, p)
    end = p + 4 + n
    p += 4
    out = {}
    while p < end:
        k, p = str_at(buf, p)
        v, p = str_at(buf, p)
        out[k] = v
    return out, end


def summary_and_footer(summary_start: int, groups: Sequence[tuple[int, Sequence[bytes]]]) -> bytes:
    """The summary section (each non-empty group of records, then one Summary Offset record per
    group), the footer (with the CRC of the summary) and the closing magic, for a summary that
    starts at byte ``summary_start`` of the file."""
    summary = bytearray()
    offsets = bytearray()
    for op, recs in groups:
        if not recs:
            continue
        start = summary_start + len(summary)
        blob = b"".join(recs)
        summary += blob
        offsets += record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, len(blob)))
    summary_offset_start = summary_start + len(summary)
    summary += offsets
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
    crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
    return bytes(summary) + footer_head + struct.pack("<I", crc) + MAGIC
