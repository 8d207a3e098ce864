"""The truncation-tolerant log reader: signals as numpy arrays, raw CAN frames, serial chunks,
events and metadata of an epsrig log (or any MCAP file with fixed-layout CDR or JSON channels).

The file is scanned from the start (McapScan), never through the summary, so a log cut short by a
crash reads up to its last complete chunk.  Chunks hold messages of one channel each, so a chunk of
a fixed-layout channel is viewed as a numpy structured array with a fixed stride (record = opcode
u8, length u64, channel_id u16, sequence u32, log_time u64, publish_time u64, data) and its float64
columns come out in one strided copy per chunk, with no Python per message.  Other MCAP files
(channels mixed in chunks) are read too, message by message.

Why not the ``mcap`` library: it yields one Python object per message.  On the 5-minute benchmark
log (300 000 messages of 10 float64 signals) its fastest use (``make_reader(f).iter_messages``,
payloads joined and viewed as one numpy record array) took 3.2-6.2 s and its ROS 2 decoder 16.7 s;
``signals`` returns the same arrays in 0.014-0.07 s, 90-230x faster over four runs on a shared 2-core
machine (``python -m benchmarks log_read``, entry ``log_read_vs_mcap``).  And on a file cut short
``make_reader`` raises before the first message (it seeks to a footer that is not there), while
this reader returns every complete chunk and says where the data ends.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.metadata import loads
from epsrig.log.records import OP_MESSAGE
from epsrig.log.scan import McapScan, _RChan, _RChunk
from epsrig.log.schema import CAN_DATA_MAX
from epsrig.notes import tell_once
from epsrig.signals import unit_of


class LogReader(McapScan):
    """Read an epsrig log (or any MCAP file with fixed-layout CDR or JSON channels).

    The file is scanned from the start (not through the summary), so a file cut short by a crash
    reads up to its last complete record: ``truncated`` is then True and ``notes`` says where it
    ends; each note is said on stderr when the file is first opened (epsrig.notes), so every
    command that reads a log says it once.  A file that is not MCAP raises EpsrigError naming the file.
    """

    def __init__(self, path: str | os.PathLike):
        self._events: list[dict] | None = None
        super().__init__(path)
        for note in self.notes:
            tell_once(note)

    # -- decoding ------------------------------------------------------------------------------------
    def _fixed_ok(self, ch: _RChan, c: _RChunk, data) -> bool:
        """Whether a chunk's records are all this channel's fixed-size Message records: the chunk holds
        this channel only (message index), its size is a multiple of the record size, the message
        index counts as many messages, and the first and last records have the expected header."""
        size = ch.rec.itemsize
        n = len(data)
        if len(c.channels) != 1 or n % size:
            return False
        m = n // size
        if m == 0:
            return True
        if c.count >= 0 and c.count != m:
            return False
        for p in (0, n - size):
            op, length, cid = struct.unpack_from("<BQH", data, p)
            if op != OP_MESSAGE or length != size - 9 or cid != ch.id:
                return False
        return True

    def _decode_fixed(self, ch: _RChan, names: Sequence[str]) -> dict[str, np.ndarray]:
        """Fields of a fixed-layout CDR channel for all its messages (chunk at a time, no per-message
        Python when every chunk holds only this channel)."""
        if ch.rec is None:
            raise EpsrigError(f"{self.path}: channel {ch.topic} has no fixed layout")
        size = ch.rec.itemsize
        simple = not ch.mixed and not ch.loose and all(
            c.compression in ("", "zstd", "lz4") and c.usize % size == 0 for c in ch.chunks)
        if simple:
            total = sum(c.usize // size for c in ch.chunks)
            # float64 fields at consecutive offsets (every signal channel): copy one 2-D block per
            # chunk (strided records → contiguous rows), which is far faster than field by field.
            offs = [ch.rec.fields[n][1] for n in names]
            block = (all(ch.rec.fields[n][0] == np.float64 for n in names) and names
                     and len(set(offs)) == len(offs))
            if block:
                lo, hi = min(offs), max(offs)
                span = (hi - lo) // 8 + 1
                block = len(names) * 2 >= span and all((o - lo) % 8 == 0 for o in offs) and all(
                    ch.rec.fields[n][0] == np.float64 for n in ch.rec.names
                    if lo <= ch.rec.fields[n][1] <= hi) and len(
                    [n for n in ch.rec.names if lo <= ch.rec.fields[n][1] <= hi]) == span
            if block:
                mat = np.empty((span, total), dtype=np.float64)
                out = {n: mat[(ch.rec.fields[n][1] - lo) // 8] for n in names}
            else:
                out = {n: np.empty((total,) + ch.rec.fields[n][0].shape, dtype=ch.rec.fields[n][0].base)
                       for n in names}
            i = 0
            for c in ch.chunks:
                data = self._chunk_data(c)
                m = len(data) // size
                if not self._fixed_ok(ch, c, data):
                    simple = False
                    break
                if block:
                    v = np.ndarray((m, span), dtype="<f8", buffer=data, offset=lo, strides=(size, 8))
                    mat[:, i: i + m] = v.T
                else:
                    v = np.frombuffer(data, dtype=ch.rec)
                    for n in names:
                        out[n][i: i + m] = v[n]
                i += m
            if simple:
                return out
        # generic path: per-message payload parse
        msgs = self._payloads(ch)
        msgs.sort(key=lambda m: m[0])
        pls = [pl for _lt, pl in msgs]
        psize = ch.payload.itemsize
        buf = b"".join(pl[4: 4 + psize].ljust(psize, b"\0") for pl in pls)
        arr = np.frombuffer(buf, dtype=ch.payload)
        return {n: np.array(arr[n]) for n in names}

    # -- public API ----------------------------------------------------------------------------------
    def _merged_metadata(self, record: str) -> dict[str, Any]:
        """Every Metadata record called `record` merged in file order, values JSON-decoded."""
        out: dict[str, Any] = {}
        for name, meta in self._meta_records:
            if name == record:
                out.update({k: loads(v) for k, v in meta.items()})
        return out

    @property
    def metadata(self) -> dict[str, Any]:
        """The run metadata (every ``run`` Metadata record merged in order; values JSON-decoded)."""
        return self._merged_metadata("run")

    @property
    def exit_reason(self) -> str | None:
        """Why the run ended (``completed``, ``abort: ...``, ...), None if the log was not closed."""
        return self.run_end.get("exit_reason")

    @property
    def run_end(self) -> dict[str, Any]:
        """What the writer recorded on close (``run_end`` records: exit reason, counts, ...)."""
        return self._merged_metadata("run_end")

    @property
    def events(self) -> list[dict]:
        """Procedure events [{"t", "kind", "detail", "params"}] in time order."""
        if self._events is None:
            evs = []
            for ch in self._chans.values():
                if ch.kind != "events":
                    continue
                for _lt, pl in self._payloads(ch):
                    try:
                        d = json.loads(pl)
                    except ValueError:
                        continue
                    evs.append({"t": d.get("t"), "kind": d.get("kind", ""), "detail": d.get("detail", ""),
                                "params": d.get("params") or {}})
            evs.sort(key=lambda e: (e["t"] is None, e["t"] or 0.0))
            self._events = evs
        return [dict(e) for e in self._events]

    def _channel_count(self, ch: _RChan) -> int:
        n = 0
        for c in ch.chunks:
            if len(c.channels) == 1 and c.count >= 0:
                n += c.count
            elif ch.rec is not None and len(c.channels) == 1 and c.usize % ch.rec.itemsize == 0:
                n += c.usize // ch.rec.itemsize
            else:
                n += sum(1 for cid, _lt, _p in self._iter_records(self._chunk_data(c)) if cid == ch.id)
        return n + len(ch.loose)

    def channels(self) -> list[dict]:
        """[{"topic", "kind", "count", "rate" (Hz), "t_start", "t_end" (log time s), "signals",
        "units", "schema", "encoding"}] in channel-id order."""
        out = []
        for ch in self._chans.values():
            count = self._channel_count(ch)
            t0 = min((c.lt_min for c in ch.chunks), default=None)
            t1 = max((c.lt_max for c in ch.chunks), default=None)
            rate = (count - 1) / ((t1 - t0) / 1e9) if count > 1 and t1 and t1 > t0 else 0.0
            units = {}
            if "units" in ch.meta:
                try:
                    units = json.loads(ch.meta["units"])
                except ValueError:
                    units = {}
            out.append({"topic": ch.topic, "kind": ch.kind, "count": count, "rate": rate,
                        "t_start": None if t0 is None else t0 / 1e9,
                        "t_end": None if t1 is None else t1 / 1e9,
                        "signals": list(ch.fields), "units": units,
                        "schema": ch.schema_name, "encoding": ch.encoding})
        return out

    @property
    def duration(self) -> float:
        """Log-time span of all messages (s)."""
        if not self._chunks:
            return 0.0
        return (max(c.lt_max for c in self._chunks) - min(c.lt_min for c in self._chunks)) / 1e9

    def signal_names(self) -> list[str]:
        """Names of all float64 signals (every signal channel, without ``t``), channel order."""
        names: list[str] = []
        for ch in self._chans.values():
            if ch.kind == "signals":
                names += [n for n in ch.fields if n not in names]
        return names

    def units(self) -> dict[str, str]:
        """Unit of every signal as logged (the contract's unless the writer gave another)."""
        out: dict[str, str] = {}
        for ch in self._chans.values():
            if ch.kind == "signals":
                try:
                    u = json.loads(ch.meta.get("units", "{}"))
                except ValueError:
                    u = {}
                for n in ["t", *ch.fields]:
                    out.setdefault(n, u.get(n) or unit_of(n))
        return out

    def signal_topic(self, name: str) -> str:
        """The channel that carries a signal (EpsrigError naming a missing signal)."""
        return self._find(name).topic

    def _find(self, name: str) -> _RChan:
        for ch in self._chans.values():
            if ch.kind == "signals" and name in ch.fields:
                return ch
        have = ", ".join(self.signal_names()) or "none"
        raise EpsrigError(f"{self.path}: no signal '{name}' in the log (signals: {have})")

    def signals(self, names: Iterable[str] | None = None, topic: str | None = None) -> dict[str, np.ndarray]:
        """Signals by name as float64 arrays, plus ``t``.

        ``names`` None means every signal (of ``topic`` when given).  When the names live on
        different channels (e.g. ``/signals`` and ``/estimator``), every signal is linearly
        resampled (np.interp) onto the time base of the *first* name's channel and ``t`` is that
        channel's time; signals of that first channel are returned exactly as logged.
        A name that is not in the log raises EpsrigError naming it; so does a truncated log with
        fewer than 2 samples on the base channel (naming the file and where it ends: nothing can be
        computed from it, and "too few samples" alone would hide why).
        """
        if names is None:
            if topic is not None:
                chs = [c for c in self._chans.values() if c.topic == topic and c.kind == "signals"]
                if not chs:
                    raise EpsrigError(f"{self.path}: no signal channel {topic}")
                names = list(chs[0].fields)
            else:
                names = self.signal_names()
        names = [n for n in dict.fromkeys(names) if n != "t"]
        if topic is not None:
            base = next((c for c in self._chans.values() if c.topic == topic), None)
            if base is None:
                raise EpsrigError(f"{self.path}: no signal channel {topic}")
        else:
            base = self._find(names[0]) if names else next(
                (c for c in self._chans.values() if c.kind == "signals"), None)
        if base is None:
            raise EpsrigError(f"{self.path}: the log has no signals")
        groups: dict[int, list[str]] = {base.id: []}
        for n in names:
            ch = base if n in base.fields else self._find(n)
            groups.setdefault(ch.id, []).append(n)
        out: dict[str, np.ndarray] = {}
        tb = None
        for cid, ns in groups.items():
            ch = self._chans[cid]
            d = self._decode_fixed(ch, ["t", *ns])
            if cid == base.id:
                tb = d["t"]
                if len(tb) < 2 and self.truncation:
                    raise EpsrigError(f"{self.path}: {len(tb)} sample(s) on {base.topic}, the log is "
                                      f"{self.truncation}")
                out["t"] = tb
                for n in ns:
                    out[n] = d[n]
            else:
                for n in ns:
                    out[n] = np.interp(tb, d["t"], d[n]) if len(d["t"]) else np.full(len(tb), np.nan)
        return {"t": out["t"], **{n: out[n] for n in names}}

    def can_frames(self, bus: str | None = None) -> np.ndarray:
        """Raw CAN frames as a structured array (t, bus, id, is_extended, is_rx, dlc, data[64]) in time
        order; ``bus`` selects one bus."""
        chans = [c for c in self._chans.values() if c.kind == "can" and (
            bus is None or c.meta.get("bus") == bus or c.topic == f"/can/{bus}")]
        dt = np.dtype([("t", "<f8"), ("bus", "U32"), ("id", "<u4"), ("is_extended", "?"), ("is_rx", "?"),
                       ("dlc", "u1"), ("data", "u1", (CAN_DATA_MAX,))])
        parts = []
        for ch in chans:
            d = self._decode_fixed(ch, [n for n in ("t", "id", "is_extended", "is_rx", "dlc", "data")
                                        if n in ch.rec.names])
            a = np.zeros(len(d["t"]), dtype=dt)
            for n, v in d.items():
                if n == "data":
                    a["data"][:, : v.shape[1]] = v
                else:
                    a[n] = v
            a["bus"] = ch.meta.get("bus", ch.topic.removeprefix("/can/"))
            parts.append(a)
        if not parts:
            return np.zeros(0, dtype=dt)
        a = np.concatenate(parts)
        return a[np.argsort(a["t"], kind="stable")] if len(parts) > 1 else a

    def serial_chunks(self, device: str | None = None) -> list[tuple[float, str, bytes]]:
        """Raw serial data [(t, device, bytes)] in time order."""
        out = []
        for ch in self._chans.values():
            if ch.kind != "serial":
                continue
            dev = ch.meta.get("device", ch.topic.removeprefix("/serial/"))
            if device is not None and dev != device:
                continue
            for _lt, pl in self._payloads(ch):
                t, n = struct.unpack_from("<dI", pl, 4)
                out.append((t, dev, bytes(pl[16: 16 + n])))
        out.sort(key=lambda x: x[0])
        return out

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
