"""The realtime log writer: the epsrig channels (signals, raw CAN, raw serial, events) on top of the
chunked MCAP writer.

The per-sample paths (``write``, ``write_can_batch``) pack a record with one precompiled
``struct.Struct`` and defer the chunk bookkeeping (see ChunkWriter._settle): they run several times
per engine tick, so their call overhead is part of the realtime budget (benchmarks/bench_engine.py).
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.chunk_writer import SETTLE_N, ChunkWriter, _WChan
from epsrig.log.metadata import dumps, git_commit, utc_now, version
from epsrig.log.records import CDR_LE, OP_MESSAGE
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
from epsrig.signals import unit_of

_SERIAL_HEAD = struct.Struct("<BQHIQQ4sdI")  # message record header + CDR header + t + data length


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
        the contract's, epsrig.signals)."""
        names = [str(n) for n in names]
        if "t" in names:
            names.remove("t")
        bad = [n for n in names if not n.strip() or not n.isprintable()]
        if bad:
            raise EpsrigError(f"{self.path}: signal name {bad[0]!r} on {topic} is empty or not printable")
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise EpsrigError(f"{self.path}: signal {dup!r} given twice for {topic}")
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
        ch.st = struct.Struct(f"<BQHIQQ4s{len(names) + 1}d")

    def _can_chan(self, bus: str) -> _WChan:
        topic = f"/can/{bus}"
        ch = self._chans.get(topic)
        if ch is None:
            ch = self._register(topic, "can", "epsrig/msg/CanFrame", "ros2msg", CAN_SCHEMA.encode(),
                                "cdr", {"bus": str(bus)})
            ch.rec = record_dtype(payload_dtype(CAN_SCHEMA))
            ch.st = struct.Struct("<BQHIQQ4sdI??B64s")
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


    def write(self, topic: str, t: float, values: Sequence[float]) -> None:
        """One sample on a channel made with add_signals (values in the order of its names)."""
        ch = self._chans.get(topic)
        if ch is None or ch.kind != "signals":
            raise EpsrigError(f"{self.path}: no signal channel {topic} (call add_signals first)")
        x = (t - self._origin) * 1e9  # self._ns(t), inline: this runs several times per tick
        lt = int(round(x)) if x > 0 and math.isfinite(x) else 0
        st = ch.st
        try:
            rec = st.pack(OP_MESSAGE, st.size - 9, ch.id, ch.seq, lt, lt, CDR_LE, t, *values)
        except struct.error:
            try:
                vals = [float("nan") if v is None else float(v) for v in values]
            except (TypeError, ValueError) as e:
                raise EpsrigError(f"{self.path}: {topic}: a value is not a number ({e})") from None
            if len(vals) != len(ch.fields):
                raise EpsrigError(f"{self.path}: {topic} has {len(ch.fields)} signals "
                                  f"{ch.fields}, got {len(vals)} values") from None
            rec = st.pack(OP_MESSAGE, st.size - 9, ch.id, ch.seq, lt, lt, CDR_LE, float(t), *vals)
        # self._append(ch, lt, rec), inline
        ch.pend.append(rec)
        ch.pend_lt.append(lt)
        ch.pend_bytes += st.size
        ch.seq = (ch.seq + 1) & 0xFFFFFFFF
        ch.count += 1
        if len(ch.buf) + ch.pend_bytes >= self._chunk_size:
            self._write_chunk(ch)
        elif len(ch.pend_lt) >= SETTLE_N:
            self._settle(ch)
        last = self._last_flush_lt
        if last is None or lt < last:
            self._last_flush_lt = lt
        elif lt - last >= self._flush_interval * 1e9:
            self.flush()
            self._last_flush_lt = lt

    def write_block(self, topic: str, t: Any, values: Any) -> None:
        """Many samples at once: ``t`` (n,), ``values`` a (n, k) array in the channel's name order, a
        sequence of k arrays of length n, or a mapping name → array (n,)."""
        ch = self._chans.get(topic)
        if ch is None or ch.kind != "signals":
            raise EpsrigError(f"{self.path}: no signal channel {topic} (call add_signals first)")
        t = np.ascontiguousarray(t, dtype=np.float64).ravel()
        n, k = len(t), len(ch.fields)
        if n == 0:
            return
        if isinstance(values, Mapping):
            missing = [f for f in ch.fields if f not in values]
            if missing:
                raise EpsrigError(f"{self.path}: write_block {topic}: no values for {missing[0]!r}")
            cols = [np.asarray(values[f], dtype=np.float64).ravel() for f in ch.fields]
        else:
            arr = np.asarray(values, dtype=np.float64)
            if arr.ndim == 1 and k == 1:
                arr = arr[:, None]
            if arr.ndim != 2:
                raise EpsrigError(f"{self.path}: write_block {topic}: values must be 2-D")
            if arr.shape == (k, n) and n != k:
                arr = arr.T
            if arr.shape != (n, k):
                raise EpsrigError(f"{self.path}: write_block {topic}: values shape {arr.shape}, "
                                  f"expected ({n}, {k})")
            cols = [arr[:, j] for j in range(k)]
        if any(len(c) != n for c in cols):
            raise EpsrigError(f"{self.path}: write_block {topic}: values and t differ in length")
        self._settle(ch)
        rec = np.empty(n, dtype=ch.rec)
        rec["op"] = OP_MESSAGE
        rec["len"] = ch.rec.itemsize - 9
        rec["ch"] = ch.id
        rec["seq"] = (ch.seq + np.arange(n, dtype=np.uint64)) & 0xFFFFFFFF
        lt = self._ns_array(t)
        rec["lt"] = lt
        rec["pt"] = lt
        rec["enc"] = np.frombuffer(CDR_LE, dtype="u1")
        rec["t"] = t
        for name, c in zip(ch.fields, cols, strict=True):
            rec[name] = c
        ch.seq = int((ch.seq + n) & 0xFFFFFFFF)
        ch.count += n
        size = ch.rec.itemsize
        i = 0
        while i < n:
            room = max(1, (self._chunk_size - len(ch.buf)) // size)
            j = min(n, i + room)
            part_lt = lt[i:j]
            offs = len(ch.buf) + size * np.arange(j - i, dtype=np.uint64)
            lo, hi = int(part_lt.min()), int(part_lt.max())
            if ch.n_buf == 0:
                ch.lt_min, ch.lt_max = lo, hi
            else:
                ch.lt_min, ch.lt_max = min(ch.lt_min, lo), max(ch.lt_max, hi)
            if int(part_lt[0]) < ch.lt_last or (j - i > 1 and bool(np.any(np.diff(part_lt.astype(np.int64)) < 0))):
                ch.idx_sorted = False
            ch.lt_last = int(part_lt[-1])
            ch.idx += np.column_stack([part_lt, offs]).astype("<u8").tobytes()
            ch.buf += rec[i:j].tobytes()
            ch.n_buf += j - i
            if len(ch.buf) >= self._chunk_size:
                self._write_chunk(ch)
            i = j
        self._maybe_flush(int(lt[-1]))

    def write_can(self, bus: str, t: float, arbitration_id: int, is_extended: bool, data: bytes,
                  is_rx: bool = True) -> None:
        """One raw CAN frame on ``/can/<bus>`` (``is_rx`` False for frames the PC sent)."""
        ch = self._can_chan(bus)
        data = bytes(data)
        if len(data) > CAN_DATA_MAX:
            raise EpsrigError(f"{self.path}: CAN frame 0x{arbitration_id:x} on {bus}: {len(data)} data bytes")
        lt = self._ns(t)
        rec = ch.st.pack(OP_MESSAGE, ch.st.size - 9, ch.id, ch.seq, lt, lt, CDR_LE, float(t),
                         int(arbitration_id), bool(is_extended), bool(is_rx), len(data), data)
        self._append(ch, lt, rec)

    def write_can_batch(self, frames: Iterable[tuple]) -> None:
        """Many raw CAN frames ``(bus, t, arbitration_id, is_extended, data, is_rx)`` at once: the
        same records as calling write_can for each in order, with less per-frame work (the engine
        logs each tick's frames this way).  A frame with more than 64 data bytes is not logged and
        raises after the others of the batch are."""
        chans = self._chans
        origin = self._origin
        chunk_size = self._chunk_size
        flush_ns = self._flush_interval * 1e9
        isfinite = math.isfinite
        t_prev = lt = None
        bus_prev = ch = None
        bad = None
        for bus, t, aid, ext, data, rx in frames:
            if bus != bus_prev:
                ch = chans.get(f"/can/{bus}")
                if ch is None:
                    ch = self._can_chan(bus)
                bus_prev = bus
                pack, size, cid = ch.st.pack, ch.st.size, ch.id
            if type(data) is not bytes and type(data) is not bytearray:  # struct packs both as is
                data = bytes(data)
            n = len(data)
            if n > CAN_DATA_MAX:  # logged: the other frames of the batch; reported: the first bad one
                if bad is None:
                    bad = f"{self.path}: CAN frame 0x{aid:x} on {bus}: {n} data bytes"
                continue
            if t != t_prev:
                x = (t - origin) * 1e9
                lt = int(round(x)) if x > 0 and isfinite(x) else 0
                t_prev = t
            # '?' packs the truth value, like bool(); ints and floats need no conversion
            ch.pend.append(pack(OP_MESSAGE, size - 9, cid, ch.seq, lt, lt, CDR_LE, float(t),
                                aid if type(aid) is int else int(aid), ext, rx, n, data))
            ch.pend_lt.append(lt)
            ch.pend_bytes += size
            ch.seq = (ch.seq + 1) & 0xFFFFFFFF
            ch.count += 1
            if len(ch.buf) + ch.pend_bytes >= chunk_size:
                self._write_chunk(ch)
            elif len(ch.pend_lt) >= SETTLE_N:
                self._settle(ch)
            last = self._last_flush_lt
            if last is None or lt < last:
                self._last_flush_lt = lt
            elif lt - last >= flush_ns:
                self.flush()
                self._last_flush_lt = lt
        if bad is not None:
            raise EpsrigError(bad)

    def write_serial(self, device: str, t: float, data: bytes) -> None:
        """One raw chunk of bytes received from (or sent to) a serial device, ``/serial/<device>``."""
        ch = self._chans.get(f"/serial/{device}") or self._serial_chan(device)
        data = bytes(data)
        lt = self._ns(t)
        n = len(data)
        rec = _SERIAL_HEAD.pack(OP_MESSAGE, 38 + n, ch.id, ch.seq, lt, lt, CDR_LE, float(t), n) + data
        self._append(ch, lt, rec)

    def write_event(self, t: float, kind: str, detail: str = "", **params: Any) -> None:
        """A procedure event on ``/events`` (kinds: step, fault, abort, safe_state, ...)."""
        ch = self._event_chan()
        lt = self._ns(t)
        payload = dumps({"t": float(t), "kind": str(kind), "detail": str(detail), "params": params}).encode()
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

