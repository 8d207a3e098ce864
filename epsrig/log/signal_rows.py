"""Deferred rows of one signal channel: the engine's per-tick path into the log.

A tick appends its values as one tuple to a list (``SignalRows.append``); the rows become MCAP
message records a whole block at a time (``pack``: one numpy structured array, the channel's
fixed record layout) when the channel's chunk is written — full, flushed or closed. The records,
their message index and the chunk boundaries are byte for byte those of ``LogWriter.write`` per
sample: ``append`` keeps the per-record chunk-size rule (the chunk is written after the record that
fills it) and the writer's flush-interval rule (a flush after the record whose log time is a
flush interval past the last), so a flush happens after the same record as before.

What ``write`` checks per call (a value that is not a number, a wrong count) is checked when the
block is packed; a bad row then raises `EpsrigError` naming the channel and the row's time.
"""

from __future__ import annotations

import itertools
import math
import struct
from typing import TYPE_CHECKING

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.records import CDR_LE, OP_MESSAGE

#: rows packed at a time: ~0.1 ms of work per channel, as the per-sample path settles its records
BLOCK = 64

if TYPE_CHECKING:
    from epsrig.log.chunk_writer import ChunkWriter, _WChan


class SignalRows:
    """The pending rows of signal channel ``ch`` of writer ``w`` (see module docstring)."""

    def __init__(self, w: ChunkWriter, ch: _WChan):
        self._w, self._ch = w, ch
        self._k = len(ch.fields)
        self._size = ch.rec.itemsize
        self.t: list[float] = []
        self.values: list = []
        self._room = 1  # rows after which the chunk-size rule is checked exactly
        # t and the values are consecutive float64 in the record: one 2-D block, one assignment
        t_off = ch.rec.fields["t"][1]
        offs = [ch.rec.fields[f][1] for f in ["t", *ch.fields]]
        if offs != [t_off + 8 * j for j in range(self._k + 1)]:
            raise EpsrigError(f"{w.path}: {ch.topic}: the samples are not consecutive float64 in the record")
        self._payload = np.dtype({"names": ["p"], "formats": [("<f8", (self._k + 1,))], "offsets": [t_off],
                                  "itemsize": self._size})
        self._fill()

    def __len__(self) -> int:
        return len(self.t)

    def append(self, t: float, values) -> None:
        """One sample: ``t`` (s) and the channel's values in the order of its names."""
        self.t.append(t)
        self.values.append(values)
        if len(self.t) >= self._room:
            self._fill()
        w = self._w
        if not (w._fast_lo <= t < w._fast_hi and w._last_flush_lt == w._fast_last):
            w._flush_rule(t)

    def _fill(self) -> None:
        """The chunk-size rule of ``write``: the chunk is written once its records (with this one)
        reach ``chunk_size``; ``_room`` is the row count at which that happens next. Rows are packed
        BLOCK at a time, so no tick pays for more than that (a realtime tick has a deadline)."""
        ch, w = self._ch, self._w
        n = len(self.t)
        free = w._chunk_size - len(ch.buf) - ch.pend_bytes - n * self._size
        if free <= 0:
            w._write_chunk(ch)  # packs the rows first
            free = w._chunk_size - len(ch.buf) - ch.pend_bytes
        elif n >= BLOCK:
            self.pack()  # the bytes move from the rows into the chunk buffer: `free` stays
        n = len(self.t)
        self._room = n + max(1, min(BLOCK - n, -(-free // self._size)))

    def pack(self) -> None:
        """Move the rows into the channel's chunk buffer and message index as records."""
        n = len(self.t)
        if n == 0:
            return
        w, ch = self._w, self._ch
        w._settle(ch)  # records written per sample before these rows come first
        block = np.empty((n, self._k + 1))
        block[:, 0] = self.t
        block[:, 1:] = self._values(n)
        self.t, self.values = [], []
        rec = np.empty(n, dtype=ch.rec)
        rec["op"] = OP_MESSAGE
        rec["len"] = self._size - 9
        rec["ch"] = ch.id
        rec["seq"] = (ch.seq + np.arange(n, dtype=np.uint64)) & 0xFFFFFFFF
        lt = w._ns_array(block[:, 0])
        rec["lt"] = lt
        rec["pt"] = lt
        rec["enc"] = np.frombuffer(CDR_LE, dtype="u1")
        rec.view(self._payload)["p"] = block
        ch.seq = (ch.seq + n) & 0xFFFFFFFF
        ch.count += n
        lo, hi = int(lt.min()), int(lt.max())
        if ch.n_buf == 0:
            ch.lt_min, ch.lt_max = lo, hi
        else:
            ch.lt_min, ch.lt_max = min(ch.lt_min, lo), max(ch.lt_max, hi)
        if ch.idx_sorted and (int(lt[0]) < ch.lt_last or (n > 1 and bool(np.any(lt[1:] < lt[:-1])))):
            ch.idx_sorted = False
        ch.lt_last = int(lt[-1])
        idx = np.empty((n, 2), dtype="<u8")
        idx[:, 0] = lt
        idx[:, 1] = len(ch.buf) + self._size * np.arange(n, dtype=np.uint64)
        ch.idx += idx.tobytes()
        ch.buf += rec.tobytes()
        ch.n_buf += n
        self._room = 1

    def _values(self, n: int) -> np.ndarray:
        """The rows' values as an (n, k) float64 array: one struct pack of them all (what `write`
        packs per sample); None as NaN and the errors of `write` through numpy when that fails."""
        vals = self.values
        if len(set(map(len, vals))) == 1 and len(vals[0]) == self._k:
            try:
                return np.frombuffer(struct.pack(f"<{n * self._k}d", *itertools.chain.from_iterable(vals)),
                                     dtype="<f8").reshape(n, self._k)
            except struct.error:
                pass
        try:
            arr = np.array(vals, dtype=np.float64)
        except (TypeError, ValueError) as e:
            self._reject(f"a value is not a number ({e})")
        if arr.shape != (n, self._k):
            self._reject(f"has {self._k} signals {self._ch.fields}, got rows of shape {arr.shape[1:]}")
        return arr

    def mark_changed(self) -> None:
        """The chunk buffer grew by other writes: check the chunk-size rule at the next row."""
        self._room = 1

    def _reject(self, why: str) -> None:
        t_bad = self.t[0] if self.t else math.nan
        self.t, self.values = [], []
        raise EpsrigError(f"{self._w.path}: {self._ch.topic}: {why}; rows from t = {t_bad:.6g} s not logged") from None
