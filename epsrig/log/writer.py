"""The realtime log writer: the epsrig channels (signals, raw CAN, raw serial, events) on top of the
chunked MCAP writer.

A sample written with ``write`` is packed into its channel's preallocated block of float64 rows
(``struct.pack_into``: the record payload as it will be stored) and nothing else happens on the
calling side until the block is handed over, at the latest with the next flush. A run's engine
packs its ticks itself, several channels to a row (epsrig/log/tick_rows.py), and gives ``write_rows``
the packed batches, which are kept and handed over the same way. Raw frames, serial chunks and
events are handed over as they come. Encoding the records (a block at a time with
numpy; raw frames and serial chunks are kept by the jobs and encoded a flush's worth at a time,
epsrig/log/raw_records.py), the chunks and the file are the jobs of ``epsrig.log.chunk_writer``:
on a run's writer thread, a tick only stores its values (benchmarks/bench_engine.py).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from operator import itemgetter
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.chunk_writer import ChunkWriter, _WChan
from epsrig.log.metadata import dumps, git_commit, utc_now, version
from epsrig.log.raw_records import CDR_BYTES, can_records, grouped, on_channel, serial_records
from epsrig.log.records import OP_MESSAGE
from epsrig.log.ros2msg import payload_dtype, record_dtype, ros2_field_names
from epsrig.log.schema import (
    CAN_DATA_MAX,
    CAN_SCHEMA,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_COMPRESSION,
    DEFAULT_RAW_COMPRESSION,
    EVENT_SCHEMA,
    FLUSH_INTERVAL,
    SERIAL_SCHEMA,
    topic_type,
)
from epsrig.log.tick_rows import RowLayout, channel_samples
from epsrig.signals import unit_of

_BUS = itemgetter(0)  # the bus of a raw CAN frame tuple, the device of a serial chunk
_DATA = itemgetter(4)  # the data of a raw CAN frame tuple
_CAN_RECORD = record_dtype(payload_dtype(CAN_SCHEMA))
_T = struct.Struct("<d").unpack_from  # the t of a packed row
#: raw CAN frames and serial chunks kept for encoding at most: more than a 0.5 s flush holds at
#: 1 kHz (about 8 frames and 1 chunk per tick on the protocol rig), so a run encodes at its flushes
RAW_KEPT = 8192
#: rows of a signal channel's block: more than a 0.5 s flush holds at 1 kHz, so a run hands each
#: channel's samples over once per flush
BLOCK_ROWS = 512


class _Rows:
    """The samples of one signal channel not yet handed over: float64 rows (t, then the values in
    the channel's name order) packed into a preallocated block."""

    __slots__ = ("ch", "pack_into", "size", "buf", "off", "end")

    def __init__(self, ch: _WChan, n_values: int):
        st = struct.Struct(f"<{n_values + 1}d")
        self.ch, self.pack_into, self.size = ch, st.pack_into, st.size
        self.end = st.size * BLOCK_ROWS
        self.buf = bytearray(self.end)
        self.off = 0  # byte offset of the next row


class LogWriter(ChunkWriter):
    """Write an epsrig run log (MCAP).  Also a context manager (close on exit; exit_reason
    "completed", or "error: ..." / "interrupted" when the block raised).

    ``compression``: "none" (default: fastest to read, see benchmarks/bench_log_read.py) or "zstd",
    for signal and event channels; ``raw_compression`` the same for raw CAN and serial channels
    (default "zstd", see DEFAULT_RAW_COMPRESSION).
    ``chunk_size``: upper bound in bytes of one chunk's uncompressed records.  ``flush_interval``:
    all pending chunks are written and the file flushed at least this often in log time (s).
    ``log_time_origin``: subtracted from ``t`` before it becomes the MCAP log_time (imports with
    negative times).  ``metadata`` becomes the ``run`` Metadata record, with the epsrig version,
    the start time and the git commit added unless given.
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Any] | None = None, *,
                 compression: str = DEFAULT_COMPRESSION, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval: float = FLUSH_INTERVAL, zstd_level: int = 1,
                 log_time_origin: float = 0.0, raw_compression: str = DEFAULT_RAW_COMPRESSION):
        self._rows: dict[str, _Rows] = {}
        # tick rows (write_rows) not yet handed over: their layout, the channels' part in it, the blocks
        self._tick_layout: RowLayout | None = None
        self._tick_plan: list[tuple[_WChan, int, np.ndarray]] = []
        self._tick_blocks: list = []
        self._tick_n = 0
        self._tick_topics: set[str] = set()  # the channels written with write_rows
        # raw traffic handed over, not yet encoded (_keep_raw), and the buses / devices with a channel
        self._raw_can: list[list[tuple]] = []
        self._raw_serial: list[list[tuple]] = []
        self._raw_kept = 0
        self._can_buses: set = set()
        self._serial_devices: set = set()
        super().__init__(path, compression=compression, chunk_size=chunk_size,
                         flush_interval=flush_interval, zstd_level=zstd_level,
                         log_time_origin=log_time_origin, raw_compression=raw_compression)
        meta = dict(metadata or {})
        meta.setdefault("epsrig_version", version())
        meta.setdefault("started_utc", utc_now())
        if "git_commit" not in meta:
            meta["git_commit"] = git_commit()
        self.add_metadata(meta)
        self._f.flush()

    def add_signals(self, topic: str, names: Sequence[str], units: Mapping[str, str] | None = None) -> None:
        """A channel of fixed-layout float64 samples: fields ``t`` then ``names`` (units default to
        the contract's, epsrig.signals). With the writer thread running, waits until it is idle."""
        names = [str(n) for n in names]
        if "t" in names:
            names.remove("t")
        bad = [n for n in names if not n.strip() or not n.isprintable()]
        if bad:
            raise EpsrigError(f"{self.path}: signal name {bad[0]!r} on {topic} is empty or not printable")
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise EpsrigError(f"{self.path}: signal {dup!r} given twice for {topic}")
        self._idle()  # the channels are the jobs' (raw channels appear as their first frame comes)
        for other in self._chans.values():
            clash = set(other.fields) & set(names)
            if clash:
                raise EpsrigError(f"{self.path}: signal {sorted(clash)[0]!r} is already on {other.topic}")
        u = {n: (units or {}).get(n) or unit_of(n) for n in names}
        u["t"] = "s"
        text = "".join(f"float64 {n}\n" for n in ros2_field_names(["t", *names]))
        ch = self._register(topic, "signals", f"epsrig/msg/{topic_type(topic)}", "ros2msg",
                            text.encode(), "cdr", {"signals": json.dumps(names), "units": json.dumps(u)})
        ch.fields = names
        ch.rec = record_dtype(payload_dtype(text, ["t", *names]))
        self._rows[topic] = _Rows(ch, len(names))

    def _can_chan(self, bus: str) -> _WChan:
        topic = f"/can/{bus}"
        ch = self._chans.get(topic)
        if ch is None:
            ch = self._register(topic, "can", "epsrig/msg/CanFrame", "ros2msg", CAN_SCHEMA.encode(),
                                "cdr", {"bus": str(bus)})
            ch.rec = _CAN_RECORD
        return ch

    def _serial_chan(self, device: str) -> _WChan:
        topic = f"/serial/{device}"
        ch = self._chans.get(topic)
        if ch is None:
            ch = self._register(topic, "serial", "epsrig/msg/SerialChunk", "ros2msg",
                                SERIAL_SCHEMA.encode(), "cdr", {"device": str(device)})
        return ch

    def _event_chan(self) -> _WChan:
        ch = self._chans.get("/events")
        if ch is None:
            ch = self._register("/events", "events", "epsrig.Event", "jsonschema",
                                json.dumps(EVENT_SCHEMA).encode(), "json", {})
        return ch

    # -- signals ---------------------------------------------------------------------------------------
    def write(self, topic: str, t: float, values: Sequence[float]) -> None:
        """One sample on a channel made with add_signals (values in the order of its names)."""
        rows = self._rows.get(topic)
        if rows is None:
            raise self._no_channel(topic)
        off = rows.off
        try:
            rows.pack_into(rows.buf, off, t, *values)
        except (struct.error, TypeError):
            rows.pack_into(rows.buf, off, float(t), *self._numbers(topic, rows.ch, values))
        rows.off = off = off + rows.size
        if off == rows.end:
            self._hand_over(rows)
        d = t - self._flush_t  # self._check_flush(t), its common case inline: this runs every tick
        if d >= self._flush_interval or d < 0:
            self._check_flush(t)

    def _no_channel(self, topic: str) -> EpsrigError:
        if topic in self._tick_topics:
            return EpsrigError(f"{self.path}: {topic} takes its samples from write_rows only")
        return EpsrigError(f"{self.path}: no signal channel {topic} (call add_signals first)")

    def _numbers(self, topic: str, ch: _WChan, values: Iterable) -> list[float]:
        """The values of a sample that did not pack as they are: None as NaN, or the error."""
        try:
            vals = [math.nan if v is None else float(v) for v in values]
        except (TypeError, ValueError) as e:
            raise EpsrigError(f"{self.path}: {topic}: a value is not a number ({e})") from None
        if len(vals) != len(ch.fields):
            raise EpsrigError(f"{self.path}: {topic} has {len(ch.fields)} signals "
                              f"{ch.fields}, got {len(vals)} values") from None
        return vals

    def _hand_over(self, rows: _Rows) -> None:
        """The block of `rows` to the jobs (which own it from now on); a new block for the next rows."""
        if rows.off:
            self._job(self._put_rows, rows.ch, rows.buf, rows.off // rows.size)
            rows.buf = bytearray(rows.end)
            rows.off = 0

    def _put_rows(self, ch: _WChan, buf: bytearray, n: int) -> None:
        """Job: `n` packed rows of `ch` into its records."""
        self._put_signals(ch, np.frombuffer(buf, dtype="<f8", count=n * (len(ch.fields) + 1)).reshape(n, -1))

    def _put_signals(self, ch: _WChan, rows: np.ndarray) -> None:
        """Job: samples `rows` (n, 1 + k: t, then the values in the name order of `ch`) into its
        records. Their payload is the row as it is (CDR float64s, each aligned), copied at once."""
        n = len(rows)
        rec = np.empty(n, dtype=ch.rec)
        rec["op"] = OP_MESSAGE
        rec["len"] = ch.rec.itemsize - 9
        lt = self._ns_array(rows[:, 0])
        rec["lt"] = lt
        rec["pt"] = lt
        rec["enc"] = CDR_BYTES
        payload = ch.rec.fields["t"][1]
        rec.view("u1").reshape(n, -1)[:, payload:] = np.ascontiguousarray(rows, dtype="<f8").view("u1")
        on_channel(rec, ch.id, ch.seq)
        ch.seq = (ch.seq + n) & 0xFFFFFFFF
        ch.count += n
        self._append_fixed(ch, rec.view("u1"), lt, ch.rec.itemsize)

    def write_block(self, topic: str, t: Any, values: Any) -> None:
        """Many samples at once: ``t`` (n,), ``values`` a (n, k) array in the channel's name order, a
        sequence of k arrays of length n, or a mapping name → array (n,)."""
        rows = self._rows.get(topic)
        if rows is None:
            raise self._no_channel(topic)
        fields = rows.ch.fields
        t = np.array(t, dtype=np.float64).ravel()  # copies: the job may run after the caller moved on
        n, k = len(t), len(fields)
        if n == 0:
            return
        if isinstance(values, Mapping):
            missing = [f for f in fields if f not in values]
            if missing:
                raise EpsrigError(f"{self.path}: write_block {topic}: no values for {missing[0]!r}")
            cols = [np.asarray(values[f], dtype=np.float64).ravel() for f in fields]
            if any(len(c) != n for c in cols):
                raise EpsrigError(f"{self.path}: write_block {topic}: values and t differ in length")
            arr = np.column_stack(cols) if cols else np.empty((n, 0))
        else:
            arr = np.array(values, dtype=np.float64)
            if arr.ndim == 1 and k == 1:
                arr = arr[:, None]
            if arr.ndim != 2:
                raise EpsrigError(f"{self.path}: write_block {topic}: values must be 2-D")
            if arr.shape == (k, n) and n != k:
                arr = arr.T
            if arr.shape != (n, k):
                raise EpsrigError(f"{self.path}: write_block {topic}: values shape {arr.shape}, "
                                  f"expected ({n}, {k})")
        self._hand_over(rows)  # the samples written before these
        self._job(self._put_signals, rows.ch, np.column_stack((t, arr)))
        self._check_flush(float(t[-1]))

    def write_rows(self, layout: RowLayout, rows: bytes | bytearray | memoryview, n: int) -> None:
        """`n` tick rows of `layout` (epsrig.log.tick_rows) packed one after the other in `rows`: the
        samples of its channels, each made with add_signals and written this way only from the first
        call on. The buffer is the log's from now on; its rows are handed over with the next ones,
        BLOCK_ROWS or more at a time and at every flush."""
        if n <= 0:
            return
        if layout is not self._tick_layout:
            self._tick_rows_of(layout)
        size = layout.row.size
        self._tick_blocks.append(rows if len(rows) == n * size else memoryview(rows)[:n * size])
        self._tick_n += n
        if self._tick_n >= BLOCK_ROWS:
            self._hand_over_ticks()
        t = _T(rows, (n - 1) * size)[0]
        d = t - self._flush_t  # self._check_flush(t), its common case inline
        if d >= self._flush_interval or d < 0:
            self._check_flush(t)

    def _tick_rows_of(self, layout: RowLayout) -> None:
        """From now on the tick rows are of `layout`: each of its channels is written this way only
        (what `write` gave it before is handed over first, so its samples stay in order)."""
        plan = []
        for topic in layout.channels:
            ch = self._chans.get(topic)
            if ch is None or ch.kind != "signals":
                raise EpsrigError(f"{self.path}: no signal channel {topic} (call add_signals first)")
            try:
                idx = layout.indices(ch.fields)
            except ValueError as e:
                raise EpsrigError(f"{self.path}: {topic}: {e}") from None
            plan.append((ch, layout.bit(topic), idx))
        self._hand_over_ticks()
        for topic in layout.channels:
            rows = self._rows.pop(topic, None)
            if rows is not None:
                self._hand_over(rows)
            self._tick_topics.add(topic)
        self._tick_layout, self._tick_plan = layout, plan

    def _hand_over_ticks(self) -> None:
        """The tick rows kept so far to the jobs."""
        if self._tick_n:
            self._job(self._put_tick_rows, self._tick_plan, self._tick_blocks, self._tick_n,
                      self._tick_layout.width)
            self._tick_blocks = []
            self._tick_n = 0

    def _put_tick_rows(self, plan: list[tuple[_WChan, int, np.ndarray]], blocks: list, n: int, width: int) -> None:
        """Job: `n` tick rows (in `blocks`) into the records of the channels of `plan`."""
        data = blocks[0] if len(blocks) == 1 else b"".join(blocks)
        rows = np.frombuffer(data, dtype="<f8", count=n * width).reshape(n, width)
        for ch, bit, idx in plan:
            samples = channel_samples(rows, bit, idx)
            if len(samples):
                self._put_signals(ch, samples)

    def flush(self) -> None:
        """Write every pending chunk (the signal blocks first) and flush the file (no fsync)."""
        for rows in self._rows.values():
            self._hand_over(rows)
        self._hand_over_ticks()
        super().flush()

    # -- raw traffic and events ------------------------------------------------------------------------
    def write_can(self, bus: str, t: float, arbitration_id: int, is_extended: bool, data: bytes,
                  is_rx: bool = True) -> None:
        """One raw CAN frame on ``/can/<bus>`` (``is_rx`` False for frames the PC sent)."""
        data = bytes(data)
        if len(data) > CAN_DATA_MAX:
            raise EpsrigError(f"{self.path}: CAN frame 0x{arbitration_id:x} on {bus}: {len(data)} data bytes")
        self.write_can_batch([(bus, t, arbitration_id, is_extended, data, is_rx)])

    def write_can_batch(self, frames: Iterable[tuple]) -> None:
        """Many raw CAN frames ``(bus, t, arbitration_id, is_extended, data, is_rx)`` at once: the
        same records as calling write_can for each in order (the engine logs its raw traffic this
        way; the frames' data must not change afterwards). A frame with more than 64 data bytes is
        not logged and raises after the others of the batch are."""
        frames = list(frames)
        if not frames:
            return
        bad = None
        if max(map(len, map(_DATA, frames))) > CAN_DATA_MAX:  # logged: the others; reported: the first
            bus, _t, aid, _ext, data, _rx = next(f for f in frames if len(f[4]) > CAN_DATA_MAX)
            bad = f"{self.path}: CAN frame 0x{aid:x} on {bus}: {len(data)} data bytes"
            frames = [f for f in frames if len(f[4]) <= CAN_DATA_MAX]
        if frames:
            self._job(self._put_can, frames)
            self._check_flush(frames[-1][1])
        if bad is not None:
            raise EpsrigError(bad)

    def _put_can(self, frames: list[tuple]) -> None:
        """Job: `frames` (at most 64 data bytes each) kept for `_encode_raw`."""
        self._keep_raw(self._raw_can, frames, self._can_buses, self._can_chan)

    def write_serial(self, device: str, t: float, data: bytes) -> None:
        """One raw chunk of bytes received from (or sent to) a serial device, ``/serial/<device>``."""
        self._job(self._put_serial, device, t, bytes(data))
        self._check_flush(t)

    def write_serial_batch(self, chunks: Iterable[tuple]) -> None:
        """Many raw serial chunks ``(device, t, data)`` at once: the same records as calling
        write_serial for each in order (the chunks' data must not change afterwards)."""
        chunks = list(chunks)
        if chunks:
            self._job(self._put_serial_batch, chunks)
            self._check_flush(chunks[-1][1])

    def _put_serial(self, device: str, t: float, data: bytes) -> None:
        self._put_serial_batch([(device, t, data)])

    def _put_serial_batch(self, chunks: list[tuple]) -> None:
        """Job: `chunks` kept for `_encode_raw`."""
        self._keep_raw(self._raw_serial, chunks, self._serial_devices, self._serial_chan)

    def _keep_raw(self, batches: list[list[tuple]], items: list[tuple], known: set,
                  declare: Callable[[str], _WChan]) -> None:
        """Raw frames or chunks are encoded a chunk's worth at a time (epsrig/log/raw_records.py):
        `items` kept in `batches` until the next flush or until RAW_KEPT of them wait. The channel
        of a bus or device (the items' first field) not in `known` is declared now, so that
        channels get their ids in the order they appear."""
        if not known.issuperset(map(_BUS, items)):
            for key in dict.fromkeys(map(_BUS, items)):
                if key not in known:
                    declare(key)
                    known.add(key)
        batches.append(items)
        self._raw_kept += len(items)
        if self._raw_kept >= RAW_KEPT:
            self._encode_raw()

    def _encode_raw(self) -> None:
        """The kept raw frames and chunks into the records of their channels, in their order."""
        can, serial = self._raw_can, self._raw_serial
        self._raw_can, self._raw_serial, self._raw_kept = [], [], 0
        if can:
            self._encode_can(can[0] if len(can) == 1 else list(itertools.chain.from_iterable(can)))
        if serial:
            self._encode_serial(serial[0] if len(serial) == 1 else list(itertools.chain.from_iterable(serial)))

    def _encode_can(self, frames: list[tuple]) -> None:
        spans, rec = can_records(frames, _CAN_RECORD, self._ns_array)
        for bus, start, stop in spans:
            ch = self._chans[f"/can/{bus}"]
            part = on_channel(rec[start:stop], ch.id, ch.seq)
            ch.seq = (ch.seq + len(part)) & 0xFFFFFFFF
            ch.count += len(part)
            self._append_fixed(ch, part.view("u1"), part["lt"], part.itemsize)

    def _encode_serial(self, chunks: list[tuple]) -> None:
        dev, t, datas = zip(*chunks, strict=True)
        order, spans = grouped(dev)
        t = np.fromiter(t, dtype=np.float64, count=len(t))
        if order is not None:
            t, datas = t[order], [datas[k] for k in order.tolist()]
        lt = self._ns_array(t)
        for d, start, stop in spans:
            ch = self._chans[f"/serial/{d}"]
            data, ends = serial_records(ch.id, ch.seq, t[start:stop], lt[start:stop], datas[start:stop])
            ch.seq = (ch.seq + stop - start) & 0xFFFFFFFF
            ch.count += stop - start
            self._append_records(ch, data, ends, lt[start:stop])

    def _flush_chunks(self) -> None:
        """Job: the kept raw traffic encoded, then every pending chunk written (ChunkWriter)."""
        self._encode_raw()
        super()._flush_chunks()

    def write_event(self, t: float, kind: str, detail: str = "", **params: Any) -> None:
        """A procedure event on ``/events`` (kinds: step, fault, abort, safe_state, ...)."""
        payload = dumps({"t": float(t), "kind": str(kind), "detail": str(detail), "params": params}).encode()
        self._job(self._put_event, t, payload)
        self._check_flush(t)

    def _put_event(self, t: float, payload: bytes) -> None:
        ch = self._event_chan()
        lt = self._ns(t)
        rec = struct.pack("<BQHIQQ", OP_MESSAGE, 22 + len(payload), ch.id, ch.seq, lt, lt) + payload
        self._append(ch, lt, rec)

    def close(self, exit_reason: str = "completed", metadata: Mapping[str, Any] | None = None) -> None:
        """Write pending chunks, the ``run_end`` metadata (exit reason and `metadata`, e.g. a realtime
        run's timing), the summary and the footer."""
        if self._closed:
            return
        self.flush()
        self.add_metadata({**(metadata or {}), "exit_reason": str(exit_reason), "ended_utc": utc_now()},
                          name="run_end")
        self._finish()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, et, ev, tb) -> None:
        if self._closed:
            return
        if et is None:
            self.close("completed")
        elif issubclass(et, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close(f"error: {et.__name__}: {ev}")

