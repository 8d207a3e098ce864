"""Scanning an MCAP file from its first byte: channels, schemas, chunks and metadata records, found
without the summary, so a file cut short by a crash is read up to its last complete record.

Chunk data is reached through an mmap of the file (uncompressed chunks are zero-copy views).
"""

from __future__ import annotations

import json
import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.records import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    map_at,
    str_at,
)
from epsrig.log.ros2msg import payload_dtype, record_dtype


@dataclass
class _RChunk:
    pos: int
    lt_min: int
    lt_max: int
    usize: int
    compression: str
    data_off: int
    data_len: int
    channels: set[int] = field(default_factory=set)
    count: int = -1


@dataclass
class _RChan:
    id: int
    topic: str
    encoding: str
    meta: dict[str, str]
    schema_name: str = ""
    schema_encoding: str = ""
    schema: bytes = b""
    kind: str = ""
    fields: list[str] = field(default_factory=list)
    payload: np.dtype | None = None
    rec: np.dtype | None = None
    chunks: list[_RChunk] = field(default_factory=list)
    loose: list[int] = field(default_factory=list)  # offsets of messages outside chunks
    mixed: bool = False  # some of its messages are in chunks shared with other channels



class McapScan:
    """The records of an MCAP file as found by scanning it from the start (the base of LogReader).

    ``truncated`` is True when the file ends before DataEnd or without its footer; ``notes`` then
    says where it ends.  A file that is not MCAP raises EpsrigError naming the file.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.notes: list[str] = []
        self.truncated = False
        self.truncation = ""  # where and why the data ends early ('' when every data record is there)
        self._file = None
        self._mm = None
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except FileNotFoundError:
            raise EpsrigError(f"{self.path}: no such log file") from None
        except OSError as e:
            raise EpsrigError(f"{self.path}: cannot read: {e.strerror or e}") from None
        size = os.fstat(self._file.fileno()).st_size
        head = self._file.read(8)
        if head != MAGIC:
            self._file.close()
            what = "empty file" if size == 0 else "bad magic"
            raise EpsrigError(f"{self.path}: not an MCAP log ({what})")
        self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        self.size = size
        self._chans: dict[int, _RChan] = {}
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self._meta_records: list[tuple[str, dict[str, str]]] = []
        self._chunks: list[_RChunk] = []
        self._zd = None
        self._scan()

    # -- scanning ------------------------------------------------------------------------------------
    def _scan(self) -> None:
        mm, size = self._mm, self.size
        pos = 8
        data_end = False
        last_chunk: _RChunk | None = None
        u = struct.unpack_from
        while pos + 9 <= size:
            op, length = u("<BQ", mm, pos)
            body = pos + 9
            end = body + length
            if op == 0 or end > size:
                break
            if op == OP_CHUNK:
                lt0, lt1, usize, _crc, clen = u("<QQQII", mm, body)
                comp = bytes(mm[body + 32: body + 32 + clen]).decode()
                (dlen,) = u("<Q", mm, body + 32 + clen)
                c = _RChunk(pos, lt0, lt1, usize, comp, body + 40 + clen, dlen)
                self._chunks.append(c)
                last_chunk = c
            elif op == OP_MESSAGE_INDEX:
                cid, rlen = u("<HI", mm, body)
                if last_chunk is not None:
                    last_chunk.channels.add(cid)
                    last_chunk.count = rlen // 16 if len(last_chunk.channels) == 1 else -1
            elif op == OP_MESSAGE:
                (cid,) = u("<H", mm, body)
                if cid in self._chans:
                    self._chans[cid].loose.append(pos)
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._schema_or_channel(op, mm, body)
            elif op == OP_METADATA:
                name, p = str_at(mm, body)
                meta, p = map_at(mm, p)
                self._meta_records.append((name, meta))
            elif op == OP_DATA_END:
                data_end = True
                break
            elif op == OP_FOOTER:
                break
            pos = end
        if not data_end:
            self.truncated = True
            last_t = max((c.lt_max for c in self._chunks), default=0) / 1e9
            self.truncation = (f"truncated at byte {pos} of {size} (writer did not close the log); "
                               f"read {len(self._chunks)} complete chunks, data up to log time "
                               f"{last_t:.3f} s")
            self.notes.append(f"{self.path}: {self.truncation}")
        elif self._mm[size - 8:] != MAGIC:
            self.truncated = True
            self.notes.append(f"{self.path}: summary/footer incomplete (all data records present)")
        for c in self._chunks:
            # no message index (cut off), several channels, or a channel defined inside: look inside
            if len(c.channels) != 1 or not c.channels <= self._chans.keys():
                self._chunk_channels(c)
            for cid in c.channels:
                ch = self._chans.get(cid)
                if ch is not None:
                    ch.chunks.append(c)
                    if len(c.channels) > 1:
                        ch.mixed = True

    def _schema_or_channel(self, op: int, buf, body: int) -> None:
        u = struct.unpack_from
        if op == OP_SCHEMA:
            sid = u("<H", buf, body)[0]
            name, p = str_at(buf, body + 2)
            enc, p = str_at(buf, p)
            (dl,) = u("<I", buf, p)
            self._schemas.setdefault(sid, (name, enc, bytes(buf[p + 4: p + 4 + dl])))
        else:
            cid, sid = u("<HH", buf, body)
            topic, p = str_at(buf, body + 4)
            enc, p = str_at(buf, p)
            meta, p = map_at(buf, p)
            if cid not in self._chans:
                self._chans[cid] = self._make_chan(cid, sid, topic, enc, meta)

    def _make_chan(self, cid: int, sid: int, topic: str, enc: str, meta: dict[str, str]) -> _RChan:
        sname, senc, sdata = self._schemas.get(sid, ("", "", b""))
        ch = _RChan(cid, topic, enc, meta, sname, senc, sdata)
        kind = meta.get("epsrig.kind", "")
        if enc == "cdr" and senc == "ros2msg":
            try:
                given = json.loads(meta["signals"]) if "signals" in meta else None
            except ValueError:
                given = None
            pd = payload_dtype(sdata.decode(errors="replace"), ["t", *given] if given else None)
            if pd is not None:
                ch.payload, ch.rec = pd, record_dtype(pd)
                if not kind:
                    names = set(pd.names)
                    kind = "can" if {"id", "data"} <= names else (
                        "signals" if "t" in names and all(pd.fields[n][0] == np.float64 for n in pd.names)
                        else "fixed")
        if not kind:
            kind = "events" if topic == "/events" and enc == "json" else "other"
        ch.kind = kind
        if kind == "signals" and ch.payload is not None:
            ch.fields = [n for n in ch.payload.names if n != "t"]
        return ch

    def _zstd(self):
        if self._zd is None:
            import zstandard

            self._zd = zstandard.ZstdDecompressor()
        return self._zd

    def _chunk_data(self, c: _RChunk) -> bytes | memoryview:
        raw = memoryview(self._mm)[c.data_off: c.data_off + c.data_len]
        if c.compression == "":
            return raw
        if c.compression == "zstd":
            return self._zstd().decompress(raw, max_output_size=c.usize)
        if c.compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(bytes(raw))
        raise EpsrigError(f"{self.path}: chunk at byte {c.pos} uses unsupported compression {c.compression!r}")

    def _iter_records(self, data: bytes | memoryview):
        """(channel_id, log_time, payload memoryview) of every Message record in a chunk's data."""
        mv = memoryview(data)
        p, n = 0, len(mv)
        while p + 9 <= n:
            op, length = struct.unpack_from("<BQ", mv, p)
            if op == OP_MESSAGE and p + 9 + length <= n:
                cid, _seq, lt = struct.unpack_from("<HIQ", mv, p + 9)
                yield cid, lt, mv[p + 31: p + 9 + length]
            p += 9 + length

    def _chunk_channels(self, c: _RChunk) -> None:
        """Channels (and any Schema/Channel records) inside a chunk, and its message count."""
        data = memoryview(self._chunk_data(c))
        ids = set()
        count = 0
        p, n = 0, len(data)
        while p + 9 <= n:
            op, length = struct.unpack_from("<BQ", data, p)
            if p + 9 + length > n:
                break
            if op == OP_MESSAGE:
                ids.add(struct.unpack_from("<H", data, p + 9)[0])
                count += 1
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._schema_or_channel(op, data, p + 9)
            p += 9 + length
        c.channels = ids
        c.count = count if len(ids) == 1 else -1


    def _payloads(self, ch: _RChan) -> list[tuple[int, bytes]]:
        """(log_time, payload bytes) of every message of a channel, in file order (generic path)."""
        out: list[tuple[int, bytes]] = []
        for c in ch.chunks:
            for cid, lt, pl in self._iter_records(self._chunk_data(c)):
                if cid == ch.id:
                    out.append((lt, bytes(pl)))
        for p in ch.loose:
            (length,) = struct.unpack_from("<Q", self._mm, p + 1)
            (lt,) = struct.unpack_from("<Q", self._mm, p + 15)
            out.append((lt, bytes(self._mm[p + 31: p + 9 + length])))
        return out

    def close(self) -> None:
        if self._mm is not None:
            try:
                self._mm.close()
            except BufferError:  # a view is still alive somewhere: the mapping goes with it
                pass
            self._mm = None
        if self._file is not None:
            self._file.close()
            self._file = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass

