"""An MCAP writer that keeps one pending chunk per channel and flushes them all on a log-time clock.

Chunks hold messages of *one* channel each, so a reader can view a chunk of fixed-size records as a
numpy structured array.  A channel's pending chunk is written when it reaches ``chunk_size`` bytes,
and all pending chunks are written (and the file flushed) at least every ``flush_interval`` s of log
time, so a killed writer loses at most that much.  A chunk is followed by its message index;
``_finish`` writes the summary section (schemas, channels, statistics, chunk indexes, metadata
indexes, summary offsets) and the footer, so standard readers use the index.

The writer has two sides. The calling side (the public methods) checks its arguments, decides
when the chunks are flushed and hands everything else over as jobs: encoding the records, the
chunk buffers and their cuts, compression, checksums, the file. The jobs run at once, or, after
``start_thread``, on a thread of their own (``epsrig.log.background``) in the order they were
handed over; the calling side never reads what the jobs change, so the file is byte for byte the
same either way, and a realtime tick that logs only stores its values.

Time: MCAP ``log_time``/``publish_time`` are ``round((t - log_time_origin) * 1e9)`` ns (clamped at
0), where ``t`` is the float64 time in s that the payload carries.
"""

from __future__ import annotations

import itertools
import math
import os
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.background import MAX_JOBS, BackgroundWriter, run_jobs
from epsrig.log.metadata import dumps
from epsrig.log.records import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_HEADER,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    pmap,
    pstr,
    record,
    summary_and_footer,
)
from epsrig.log.schema import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_COMPRESSION,
    DEFAULT_RAW_COMPRESSION,
    FLUSH_INTERVAL,
    LIBRARY,
    PROFILE,
    RAW_KINDS,
)

SETTLE_N = 64  # variable-size records moved into a channel's chunk buffer at a time
#: jobs collected on the calling side before they go to the writer thread as one (and at every
#: flush): a queue hand-over (lock, wake-up) per tick would cost the tick more than the values it
#: logs, and every hand-over wakes the thread, which then takes the interpreter lock from the tick
#: loop. A 1 kHz run's jobs between two flushes (a block per signal channel, a raw block per
#: RAW_TICKS ticks: epsrig/log/writer.py only keeps those) fit into one, so it hands over once per
#: flush; what the jobs do until then is small enough for the sleep of a realtime tick
JOBS_PER_HANDOVER = 64


@dataclass
class _WChan:
    id: int
    topic: str
    kind: str  # "signals" | "can" | "serial" | "events"
    fields: list[str] = field(default_factory=list)
    rec: np.dtype | None = None
    buf: bytearray = field(default_factory=bytearray)
    idx: bytearray = field(default_factory=bytearray)  # (log_time u64, offset u64) pairs
    n_buf: int = 0
    lt_min: int = 0
    lt_max: int = 0
    lt_last: int = -1
    idx_sorted: bool = True
    seq: int = 0
    count: int = 0
    # records of variable size (serial chunks, events) are collected in lists with their log times
    # and moved into buf/idx SETTLE_N at a time (_settle); pend_bytes counts their bytes
    pend: list = field(default_factory=list)
    pend_lt: list = field(default_factory=list)
    pend_bytes: int = 0



class ChunkWriter:
    """The MCAP file under a LogWriter: channels, per-channel chunks, metadata, summary, footer.

    ``compression``: "none" or "zstd" for channels of every kind but RAW_KINDS, which use
    ``raw_compression``.  ``chunk_size``: upper bound in bytes of one chunk's uncompressed records.
    ``flush_interval``: all pending chunks are written and the file flushed at least this often in
    log time (s).  ``log_time_origin``: subtracted from ``t`` before it becomes the MCAP log_time.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = DEFAULT_COMPRESSION,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, flush_interval: float = FLUSH_INTERVAL,
                 zstd_level: int = 1, log_time_origin: float = 0.0,
                 raw_compression: str = DEFAULT_RAW_COMPRESSION):
        for c in (compression, raw_compression):
            if c not in ("zstd", "none", ""):
                raise EpsrigError(f"{path}: unknown log compression {c!r} (zstd or none)")
        self.path = Path(path)
        self._compression = "" if compression in ("none", "") else "zstd"
        self._raw_compression = "" if raw_compression in ("none", "") else "zstd"
        if self._compression or self._raw_compression:
            import zstandard

            self._zc = zstandard.ZstdCompressor(level=zstd_level)
        self._chunk_size = int(chunk_size)
        self._flush_interval = float(flush_interval)
        self._origin = float(log_time_origin)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")  # noqa: SIM115 - closed in _finish()
        except OSError as e:
            raise EpsrigError(f"{self.path}: cannot write the log: {e.strerror or e}") from None
        self._pos = 0
        self._chans: dict[str, _WChan] = {}
        self._schemas: list[bytes] = []  # schema records, for the summary
        self._channel_recs: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._metadata_count = 0
        self._flush_t = math.inf  # log time (s) of the last flush; +inf: none yet
        self._lt_range: list[int] | None = None
        self._n_chunks = 0
        self._closed = False
        self._bg: BackgroundWriter | None = None
        self._jobs: list = []  # handed over, not yet given to the writer thread (in order)
        self._emit(MAGIC)
        self._emit(record(OP_HEADER, pstr(PROFILE) + pstr(LIBRARY)))

    # -- low level -----------------------------------------------------------------------------------
    def _emit(self, data: bytes | bytearray | memoryview) -> int:
        pos = self._pos
        self._f.write(data)
        self._pos += len(data)
        return pos

    def _ns(self, t: float) -> int:
        x = (t - self._origin) * 1e9
        return int(round(x)) if x > 0 and math.isfinite(x) else 0

    def _ns_array(self, t: np.ndarray) -> np.ndarray:
        x = np.rint((t - self._origin) * 1e9)
        x = np.where(np.isfinite(x) & (x > 0), x, 0.0)
        return x.astype(np.uint64)

    def _register(self, topic: str, kind: str, schema_name: str, schema_encoding: str,
                  schema_data: bytes, message_encoding: str, meta: dict[str, str]) -> _WChan:
        if self._closed:
            raise EpsrigError(f"{self.path}: log is closed")
        if topic in self._chans:
            raise EpsrigError(f"{self.path}: channel {topic} already exists")
        cid = len(self._chans) + 1
        schema = record(OP_SCHEMA, struct.pack("<H", cid) + pstr(schema_name) + pstr(schema_encoding)
                         + struct.pack("<I", len(schema_data)) + schema_data)
        meta = {"epsrig.kind": kind, **meta}
        chan = record(OP_CHANNEL, struct.pack("<HH", cid, cid) + pstr(topic) + pstr(message_encoding)
                       + pmap(meta))
        self._emit(schema + chan)
        self._schemas.append(schema)
        self._channel_recs.append(chan)
        ch = _WChan(cid, topic, kind)
        self._chans[topic] = ch
        return ch

    def _append(self, ch: _WChan, lt: int, rec: bytes) -> None:
        ch.pend.append(rec)
        ch.pend_lt.append(lt)
        ch.pend_bytes += len(rec)
        ch.seq = (ch.seq + 1) & 0xFFFFFFFF
        ch.count += 1
        if len(ch.buf) + ch.pend_bytes >= self._chunk_size:
            self._write_chunk(ch)
        elif len(ch.pend_lt) >= SETTLE_N:
            self._settle(ch)

    def _append_fixed(self, ch: _WChan, data, lts: np.ndarray, size: int) -> None:
        """Records of `size` bytes each (`data`, one after the other) with their log times `lts`
        (uint64) into the chunks of `ch` (`_append_records`)."""
        self._append_records(ch, data, np.arange(1, len(lts) + 1, dtype=np.int64) * size, lts)

    def _append_records(self, ch: _WChan, data, ends: np.ndarray, lts: np.ndarray) -> None:
        """Records (`data`, one after the other, record k ending at byte `ends[k]`) with their log
        times `lts` (uint64) into the chunks of `ch`, cut at the chunk size: the chunks appending
        them one by one makes (the record that fills a chunk is its last)."""
        self._settle(ch)
        data = memoryview(data).cast("B")
        n, i, base = len(lts), 0, 0
        while i < n:
            # the first record that reaches the room left in the chunk is its last (at least one)
            j = min(n, max(i, int(np.searchsorted(ends, base + self._chunk_size - len(ch.buf)))) + 1)
            end = int(ends[j - 1])
            start = len(ch.buf)
            offsets = np.empty(j - i, dtype=np.int64)
            offsets[0] = start
            offsets[1:] = ends[i:j - 1] + (start - base)
            self._add_packed(ch, data[base:end], lts[i:j], offsets)
            i, base = j, end
            if len(ch.buf) >= self._chunk_size:
                self._write_chunk(ch)

    def _add_packed(self, ch: _WChan, data, lts: np.ndarray, offsets: np.ndarray) -> None:
        """Records packed one after the other (`data`) with their log times `lts` (uint64) and their
        byte `offsets` in the chunk buffer into the chunk buffer and message index of `ch` (the
        caller cuts the chunk)."""
        lo, hi = int(lts.min()), int(lts.max())
        if ch.n_buf == 0:
            ch.lt_min, ch.lt_max = lo, hi
        else:
            ch.lt_min, ch.lt_max = min(ch.lt_min, lo), max(ch.lt_max, hi)
        if ch.idx_sorted and (int(lts[0]) < ch.lt_last or bool(np.any(lts[1:] < lts[:-1]))):
            ch.idx_sorted = False
        ch.lt_last = int(lts[-1])
        pairs = np.empty((len(lts), 2), dtype="<u8")  # (log_time, offset) pairs of the message index
        pairs[:, 0] = lts
        pairs[:, 1] = offsets
        ch.idx += pairs.data.cast("B")
        ch.buf += data
        ch.n_buf += len(lts)

    def _settle(self, ch: _WChan) -> None:
        """Move the deferred records of ``ch`` into its chunk buffer and message index (the same
        bytes as appending them one by one)."""
        lts = ch.pend_lt
        if not lts:
            return
        recs = ch.pend
        offsets = np.fromiter(itertools.accumulate(map(len, recs[:-1]), initial=len(ch.buf)), dtype=np.int64,
                              count=len(recs))
        self._add_packed(ch, b"".join(recs), np.asarray(lts, dtype=np.uint64), offsets)
        ch.pend = []
        ch.pend_lt = []
        ch.pend_bytes = 0

    def _check_flush(self, t: float) -> None:
        """Calling side, after a write at log time `t` (s): every pending chunk is written when
        `flush_interval` has passed since the last flush (a time before it restarts the clock)."""
        d = t - self._flush_t
        if d >= self._flush_interval:
            self.flush()
            self._flush_t = t
        elif d < 0:
            self._flush_t = t

    def _write_chunk(self, ch: _WChan) -> None:
        """Cut the pending chunk of `ch` and write it."""
        if ch.pend_lt:
            self._settle(ch)
        if ch.n_buf == 0:
            return
        method = self._raw_compression if ch.kind in RAW_KINDS else self._compression
        self._emit_chunk(ch.id, ch.buf, ch.idx, ch.idx_sorted, ch.lt_min, ch.lt_max, method)
        self._stats_chunk(ch)
        ch.buf = bytearray()
        ch.idx = bytearray()
        ch.n_buf = 0
        ch.idx_sorted = True
        ch.lt_last = -1

    def _emit_chunk(self, cid: int, data: bytearray, idx: bytearray, idx_sorted: bool, lt_min: int,
                    lt_max: int, method: str) -> None:
        """Chunk record, message index and chunk index of one cut chunk; the file flushed."""
        if not idx_sorted:
            a = np.frombuffer(bytes(idx), dtype="<u8").reshape(-1, 2)
            idx = a[np.argsort(a[:, 0], kind="stable")].tobytes()
        comp = self._zc.compress(data) if method else data
        crc = zlib.crc32(data)
        body_head = (struct.pack("<QQQI", lt_min, lt_max, len(data), crc) + pstr(method)
                     + struct.pack("<Q", len(comp)))
        head = struct.pack("<BQ", OP_CHUNK, len(body_head) + len(comp)) + body_head
        chunk_start = self._emit(head)
        self._emit(comp)
        chunk_len = self._pos - chunk_start
        mi = record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(idx)) + bytes(idx))
        mi_start = self._emit(mi)
        self._chunk_indexes.append(record(
            OP_CHUNK_INDEX,
            struct.pack("<QQQQ", lt_min, lt_max, chunk_start, chunk_len)
            + struct.pack("<I", 10) + struct.pack("<HQ", cid, mi_start)
            + struct.pack("<Q", len(mi)) + pstr(method)
            + struct.pack("<QQ", len(comp), len(data))))
        self._f.flush()

    def _stats_chunk(self, ch: _WChan) -> None:
        if self._lt_range is None:
            self._lt_range = [ch.lt_min, ch.lt_max]
        else:
            self._lt_range[0] = min(self._lt_range[0], ch.lt_min)
            self._lt_range[1] = max(self._lt_range[1], ch.lt_max)
        self._n_chunks += 1

    def _flush_chunks(self) -> None:
        """Job: every pending chunk written, in channel order, and the file flushed."""
        for ch in list(self._chans.values()):
            self._write_chunk(ch)
        self._f.flush()

    # -- the calling side's hand-over ------------------------------------------------------------------
    def _job(self, fn, *args) -> None:
        """`fn(*args)` now, or on the writer thread after every job handed over before it."""
        if self._bg is None:
            fn(*args)
            return
        jobs = self._jobs
        jobs.append((fn, args))
        if len(jobs) >= JOBS_PER_HANDOVER:
            self._submit()

    def _submit(self) -> None:
        """The collected jobs to the writer thread, as one."""
        jobs = self._jobs
        if jobs and self._bg is not None:
            self._jobs = []
            self._bg.submit(run_jobs, jobs)

    def _idle(self) -> None:
        """Every job handed over so far done (the calling side may then read and change what jobs
        change: declaring a channel)."""
        if self._bg is not None:
            self._submit()
            self._bg.wait_idle()

    # -- public API ----------------------------------------------------------------------------------
    def start_thread(self, wait_when_full: bool = True, max_jobs: int = MAX_JOBS) -> None:
        """From now on the jobs run on a thread (epsrig.log.background), in the same order, with the
        same bytes. `wait_when_full`: a full queue makes the caller wait (lockstep), else the jobs
        are kept in memory and `backlog` says so (realtime). Started once; `close` ends it."""
        if self._bg is None and not self._closed:
            self._bg = BackgroundWriter(f"log-writer {self.path.name}", max_jobs, wait_when_full)

    @property
    def backlog(self) -> str | None:
        """Why the writer thread fell behind (its queue was full), or None."""
        bg = self._bg
        return None if bg is None else bg.backlog

    def add_metadata(self, metadata: Mapping[str, Any], name: str = "run") -> None:
        """A Metadata record (values stored as JSON strings).  Several ``run`` records are merged by
        the reader in order, so a writer may add keys later."""
        rec = record(OP_METADATA, pstr(name) + pmap({str(k): dumps(v) for k, v in metadata.items()}))
        self._job(self._emit_metadata, rec, name)

    def _emit_metadata(self, rec: bytes, name: str) -> None:
        self._metadata_count += 1
        off = self._emit(rec)
        self._metadata_indexes.append(record(OP_METADATA_INDEX, struct.pack("<QQ", off, len(rec))
                                              + pstr(name)))

    def flush(self) -> None:
        """Write every pending chunk and flush the file (no fsync)."""
        self._job(self._flush_chunks)
        self._submit()

    def _finish(self) -> None:
        """DataEnd, the summary section and the footer; closes the file (pending chunks first)."""
        self.flush()
        bg, self._bg = self._bg, None
        if bg is not None:
            try:
                bg.close()
            except BaseException:
                self._f.close()
                self._closed = True
                raise
        self._emit(record(OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self._pos
        counts = b"".join(struct.pack("<HQ", c.id, c.count) for c in self._chans.values())
        lt0, lt1 = self._lt_range or (0, 0)
        stats = record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", sum(c.count for c in self._chans.values()), len(self._schemas), len(self._chans),
            0, self._metadata_count, self._n_chunks, lt0, lt1)
            + struct.pack("<I", len(counts)) + counts)
        groups: list[tuple[int, list[bytes]]] = [
            (OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channel_recs), (OP_STATISTICS, [stats]),
            (OP_CHUNK_INDEX, self._chunk_indexes), (OP_METADATA_INDEX, self._metadata_indexes)]
        self._emit(summary_and_footer(summary_start, groups))
        self._f.close()
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed
