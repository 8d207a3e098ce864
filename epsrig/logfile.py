"""The epsrig run log: one MCAP file per run, written and read only through this module.

Layout (see docs/sections/20-logs-import-export.md for the full description):

* Signal channels (``/signals``, ``/estimator``, ...) use message encoding ``cdr`` with a ``ros2msg``
  schema ``float64 t\\nfloat64 T_sen\\n...``: every message has the same byte layout, a 4-byte CDR
  encapsulation header ``00 01 00 00`` (little endian) followed by float64 fields, ``t`` first.
* Raw CAN frames (``/can/<bus>``): ``cdr``, schema ``epsrig/msg/CanFrame``::

      float64 t          # s, time since start of the run
      uint32 id          # arbitration id
      bool is_extended   # 29-bit id
      bool is_rx         # True: received by the PC, False: sent by the PC
      uint8 dlc          # number of valid data bytes (0..64)
      uint8[64] data     # payload, zero padded (fixed array: fixed record size, CAN FD ready)

* Raw serial chunks (``/serial/<device>``): ``cdr``, ``float64 t\\nuint8[] data`` (variable size).
* Procedure events (``/events``): ``json`` with a jsonschema schema,
  ``{"t": .., "kind": .., "detail": .., "params": {..}}``.
* Run metadata: MCAP Metadata record ``run`` (every value a JSON string); on close a Metadata
  record ``run_end`` with ``exit_reason`` and ``ended_utc``.

Chunks hold messages of *one* channel each, so the reader views a decompressed chunk as a numpy
structured array with a fixed stride (record = opcode u8, length u64, channel_id u16, sequence u32,
log_time u64, publish_time u64, data) with no per-message Python.  A channel's pending chunk is
written when it reaches ``chunk_size`` bytes, and all pending chunks are written (and the file
flushed) at least every ``flush_interval`` = 0.5 s of log time, so a killed writer loses at most
that much.  ``close()`` writes the summary section (schemas, channels, statistics, chunk indexes,
metadata indexes, summary offsets) and the footer, so standard readers (``mcap`` make_reader,
Foxglove) use the index.  The reader never needs the summary: it scans the records from the start,
which is how it reads a truncated file up to the last complete chunk.

Time: ``t`` (float64 s since start of the run) is the payload's first field and is what the reader
returns; MCAP ``log_time``/``publish_time`` are ``round((t - log_time_origin) * 1e9)`` ns (clamped
at 0), used by Foxglove's timeline.
"""

from __future__ import annotations

import datetime as _dt
import itertools
import json
import math
import mmap
import os
import re
import struct
import subprocess
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.signals import unit_of

MAGIC = b"\x89MCAP0\r\n"
CDR_LE = b"\x00\x01\x00\x00"
PROFILE = ""
LIBRARY = "epsrig-logfile/1"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

MSG_HDR = 31  # opcode u8 + length u64 + channel_id u16 + sequence u32 + log_time u64 + publish_time u64
CAN_DATA_MAX = 64
DEFAULT_COMPRESSION = "none"  # measured in benchmarks/bench_log_read.py: zstd reads 2.5x slower
#: raw CAN frames and serial chunks: zstd by default. A CanFrame record is 114 bytes for ~8 bytes of
#: payload (the zero-padded 64-byte data field), so these chunks shrink ~10x and make up most of an
#: uncompressed run log; they are read rarely (debugging, re-decoding), signals stay uncompressed.
DEFAULT_RAW_COMPRESSION = "zstd"
DEFAULT_CHUNK_SIZE = 4 << 20  # bytes of uncompressed message records per chunk (upper bound)
FLUSH_INTERVAL = 0.5  # s of log time between forced chunk writes (crash safety)
SETTLE_N = 64  # deferred online records moved into a channel's chunk buffer at a time

CAN_SCHEMA = (
    "float64 t\nuint32 id\nbool is_extended\nbool is_rx\nuint8 dlc\nuint8[64] data\n"
)
SERIAL_SCHEMA = "float64 t\nuint8[] data\n"
EVENT_SCHEMA = {
    "title": "epsrig.Event",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "s since start of the run"},
        "kind": {"type": "string", "description": "step, fault, abort, safe_state, ..."},
        "detail": {"type": "string"},
        "params": {"type": "object"},
    },
    "required": ["t", "kind"],
}

_SERIAL_HEAD = struct.Struct("<BQHIQQ4sdI")  # message record header + CDR header + t + data length

_REC_HDR_FIELDS = [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("lt", "<u8"),
                   ("pt", "<u8")]
_PRIM = {  # ros2msg primitive → (numpy dtype, size)
    "float64": ("<f8", 8), "float32": ("<f4", 4), "int64": ("<i8", 8), "uint64": ("<u8", 8),
    "int32": ("<i4", 4), "uint32": ("<u4", 4), "int16": ("<i2", 2), "uint16": ("<u2", 2),
    "int8": ("i1", 1), "uint8": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "bool": ("?", 1),
}


# ---------------------------------------------------------------------------------------------------
# small helpers
def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "__fspath__"):
        return os.fspath(o)
    if hasattr(o, "model_dump"):
        return o.model_dump()
    if isinstance(o, set | frozenset):
        return sorted(o)
    return str(o)


def _finite(o: Any) -> Any:
    """JSON for Foxglove: non-finite floats become null (JSON has no NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def _dumps(o: Any) -> str:
    return json.dumps(_finite(json.loads(json.dumps(o, default=_json_default))), allow_nan=False)


def _pstr(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _pmap(d: Mapping[str, str]) -> bytes:
    body = b"".join(_pstr(k) + _pstr(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


_GIT_COMMIT: str | None = None


def git_commit() -> str:
    """The epsrig source tree's git commit ('' when unknown); computed once per process."""
    global _GIT_COMMIT
    if _GIT_COMMIT is None:
        try:
            root = Path(__file__).resolve().parent.parent
            out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                 text=True, timeout=5)
            _GIT_COMMIT = out.stdout.strip() if out.returncode == 0 else ""
        except (OSError, subprocess.SubprocessError):
            _GIT_COMMIT = ""
    return _GIT_COMMIT


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def parse_ros2msg(text: str) -> tuple[list[tuple[str, str, int | None]], bool]:
    """Fields of a flat ros2msg schema: [(name, primitive, array_len or None)], and whether the layout
    is fixed (no strings, no unbounded arrays, no nested types)."""
    fields: list[tuple[str, str, int | None]] = []
    fixed = True
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or "=" in line.split()[-1]:  # blank, comment or constant
            continue
        parts = line.split()
        if len(parts) < 2:
            continue
        typ, name = parts[0], parts[1]
        n: int | None = None
        if "[" in typ:
            base, rest = typ.split("[", 1)
            rest = rest.rstrip("]")
            if rest.isdigit():
                n = int(rest)
            else:
                fixed = False
                n = -1
            typ = base
        if typ not in _PRIM:
            fixed = False
        fields.append((name, typ, n))
    return fields, fixed


_ROS_FIELD = re.compile(r"^[a-z](?:_?[a-z0-9]+)*$")


def ros2_field_names(names: Sequence[str]) -> list[str]:
    """Schema field names that ROS 2 tools (Foxglove's ros2msg parser) accept: lowercase letters,
    digits and single inner underscores (``T_sen`` → ``t_sen``), made unique.  The signal names as
    given are kept in the channel metadata ``signals``."""
    out: list[str] = []
    for n in names:
        f = re.sub(r"_+", "_", re.sub(r"[^a-z0-9]", "_", n.lower())).strip("_") or "x"
        if not f[0].isalpha():
            f = "s" + f if f[0].isdigit() else "s_" + f
        base, k = f, 2
        while f in out or not _ROS_FIELD.match(f):
            f = f"{base}_{k}" if _ROS_FIELD.match(f"{base}_{k}") else f"s{k}"
            k += 1
        out.append(f)
    return out


def payload_dtype(text: str, names: Sequence[str] | None = None) -> np.dtype | None:
    """numpy dtype of a fixed-layout CDR payload (after the 4-byte encapsulation header), with CDR
    alignment (each primitive aligned to its size from the payload start); None if not fixed.
    ``names`` renames the fields (same order)."""
    fields, fixed = parse_ros2msg(text)
    if not fixed or not fields:
        return None
    if names is not None and len(names) == len(fields):
        fields = [(str(nm), typ, n) for nm, (_f, typ, n) in zip(names, fields, strict=True)]
    names, formats, offsets = [], [], []
    off = 0
    for name, typ, n in fields:
        fmt, size = _PRIM[typ]
        off = (off + size - 1) // size * size
        names.append(name)
        formats.append((fmt, (n,)) if n else fmt)
        offsets.append(off)
        off += size * (n or 1)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})


def record_dtype(payload: np.dtype) -> np.dtype:
    """dtype of a whole MCAP Message record (opcode ... publish_time, CDR header, payload)."""
    names = [n for n, _ in _REC_HDR_FIELDS] + ["enc"]
    formats = [f for _, f in _REC_HDR_FIELDS] + [("u1", (4,))]
    offsets = [0, 1, 9, 11, 15, 23, 31]
    for n in payload.names:
        fmt, off = payload.fields[n][:2]
        names.append(n)
        formats.append(fmt)
        offsets.append(MSG_HDR + 4 + off)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": MSG_HDR + 4 + payload.itemsize})


def _topic_type(topic: str) -> str:
    words = [w for w in topic.replace("-", "_").split("/") if w]
    return "".join(w[:1].upper() + w[1:] for w in "_".join(words).split("_") if w) or "Signals"


# ---------------------------------------------------------------------------------------------------
@dataclass
class _WChan:
    id: int
    topic: str
    kind: str  # "signals" | "can" | "serial" | "events"
    fields: list[str] = field(default_factory=list)
    rec: np.dtype | None = None
    st: struct.Struct | None = None
    buf: bytearray = field(default_factory=bytearray)
    idx: bytearray = field(default_factory=bytearray)  # (log_time u64, offset u64) pairs
    n_buf: int = 0
    lt_min: int = 0
    lt_max: int = 0
    lt_last: int = -1
    idx_sorted: bool = True
    seq: int = 0
    count: int = 0
    # online writes are deferred: records and their log times are collected in lists and moved
    # into buf/idx SETTLE_N at a time (_settle), so neither a tick nor a flush pays much for it;
    # pend_bytes counts their bytes
    pend: list = field(default_factory=list)
    pend_lt: list = field(default_factory=list)
    pend_bytes: int = 0


class LogWriter:
    """Write an epsrig run log (MCAP).  Also a context manager (close on exit; exit_reason
    "completed", or "error: ..." / "interrupted" when the block raised).

    ``compression``: "none" (default: fastest to read, see benchmarks/bench_log_read.py) or "zstd",
    for signal and event channels; ``raw_compression`` the same for raw CAN and serial channels
    (default "zstd", see DEFAULT_RAW_COMPRESSION).
    ``chunk_size``: upper bound in bytes of one chunk's uncompressed records.  ``flush_interval``:
    all pending chunks are written and the file flushed at least this often in log time (s).  ``log_time_origin``: subtracted from ``t`` before it
    becomes the MCAP log_time (imports with negative times).
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Any] | None = None, *,
                 compression: str = DEFAULT_COMPRESSION, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval: float = FLUSH_INTERVAL, zstd_level: int = 1,
                 log_time_origin: float = 0.0, raw_compression: str = DEFAULT_RAW_COMPRESSION):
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
            self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise EpsrigError(f"{self.path}: cannot write the log: {e.strerror or e}") from None
        self._pos = 0
        self._chans: dict[str, _WChan] = {}
        self._schemas: list[bytes] = []  # schema records, for the summary
        self._channel_recs: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._metadata_count = 0
        self._last_flush_lt: int | None = None
        self._lt_range: list[int] | None = None
        self._n_chunks = 0
        self._closed = False
        self._emit(MAGIC)
        self._emit(_record(OP_HEADER, _pstr(PROFILE) + _pstr(LIBRARY)))
        meta = dict(metadata or {})
        meta.setdefault("epsrig_version", _version())
        meta.setdefault("started_utc", _utc_now())
        if "git_commit" not in meta:
            meta["git_commit"] = git_commit()
        self.add_metadata(meta)
        self._f.flush()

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
        schema = _record(OP_SCHEMA, struct.pack("<H", cid) + _pstr(schema_name) + _pstr(schema_encoding)
                         + struct.pack("<I", len(schema_data)) + schema_data)
        meta = {"epsrig.kind": kind, **meta}
        chan = _record(OP_CHANNEL, struct.pack("<HH", cid, cid) + _pstr(topic) + _pstr(message_encoding)
                       + _pmap(meta))
        self._emit(schema)
        self._emit(chan)
        self._schemas.append(schema)
        self._channel_recs.append(chan)
        ch = _WChan(cid, topic, kind)
        self._chans[topic] = ch
        return ch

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
        ch = self._register(topic, "signals", f"epsrig/msg/{_topic_type(topic)}", "ros2msg",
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
        self._maybe_flush(lt)

    def _settle(self, ch: _WChan) -> None:
        """Move the deferred records of ``ch`` into its chunk buffer and message index (the same
        bytes as appending them one by one)."""
        lts = ch.pend_lt
        if not lts:
            return
        recs = ch.pend
        n = len(lts)
        lo, hi = min(lts), max(lts)
        if ch.n_buf == 0:
            ch.lt_min, ch.lt_max = lo, hi
        else:
            ch.lt_min, ch.lt_max = min(ch.lt_min, lo), max(ch.lt_max, hi)
        if ch.idx_sorted and (lts[0] < ch.lt_last or lts != sorted(lts)):
            ch.idx_sorted = False
        ch.lt_last = lts[-1]
        pairs = [0] * (2 * n)  # (log_time, offset) pairs of the message index, built in C loops
        pairs[0::2] = lts
        pairs[1::2] = itertools.accumulate(map(len, recs[:-1]), initial=len(ch.buf))
        ch.idx += struct.pack(f"<{2 * n}Q", *pairs)
        ch.buf += b"".join(recs)
        ch.n_buf += n
        ch.pend = []
        ch.pend_lt = []
        ch.pend_bytes = 0

    def _maybe_flush(self, lt: int) -> None:
        if self._last_flush_lt is None or lt < self._last_flush_lt:
            self._last_flush_lt = lt
        elif lt - self._last_flush_lt >= self._flush_interval * 1e9:
            self.flush()
            self._last_flush_lt = lt

    def _write_chunk(self, ch: _WChan) -> None:
        if ch.pend_lt:
            self._settle(ch)
        if ch.n_buf == 0:
            return
        data = bytes(ch.buf)
        idx = ch.idx
        if not ch.idx_sorted:
            a = np.frombuffer(bytes(idx), dtype="<u8").reshape(-1, 2)
            idx = a[np.argsort(a[:, 0], kind="stable")].tobytes()
        method = self._raw_compression if ch.kind in ("can", "serial") else self._compression
        comp = self._zc.compress(data) if method else data
        crc = zlib.crc32(data)
        body_head = (struct.pack("<QQQI", ch.lt_min, ch.lt_max, len(data), crc) + _pstr(method)
                     + struct.pack("<Q", len(comp)))
        head = struct.pack("<BQ", OP_CHUNK, len(body_head) + len(comp)) + body_head
        chunk_start = self._emit(head)
        self._emit(comp)
        chunk_len = self._pos - chunk_start
        mi = _record(OP_MESSAGE_INDEX, struct.pack("<HI", ch.id, len(idx)) + bytes(idx))
        mi_start = self._emit(mi)
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX,
            struct.pack("<QQQQ", ch.lt_min, ch.lt_max, chunk_start, chunk_len)
            + struct.pack("<I", 10) + struct.pack("<HQ", ch.id, mi_start)
            + struct.pack("<Q", len(mi)) + _pstr(method)
            + struct.pack("<QQ", len(comp), len(data))))
        self._stats_chunk(ch)
        ch.buf = bytearray()
        ch.idx = bytearray()
        ch.n_buf = 0
        ch.idx_sorted = True
        ch.lt_last = -1
        self._f.flush()

    def _stats_chunk(self, ch: _WChan) -> None:
        if self._lt_range is None:
            self._lt_range = [ch.lt_min, ch.lt_max]
        else:
            self._lt_range[0] = min(self._lt_range[0], ch.lt_min)
            self._lt_range[1] = max(self._lt_range[1], ch.lt_max)
        self._n_chunks += 1

    # -- public API ----------------------------------------------------------------------------------
    def add_metadata(self, metadata: Mapping[str, Any], name: str = "run") -> None:
        """A Metadata record (values stored as JSON strings).  Several ``run`` records are merged by
        the reader in order, so a writer may add keys later."""
        rec = _record(OP_METADATA, _pstr(name) + _pmap({str(k): _dumps(v) for k, v in metadata.items()}))
        off = self._emit(rec)
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", off, len(rec))
                                              + _pstr(name)))
        self._metadata_count += 1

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
        payload = _dumps({"t": float(t), "kind": str(kind), "detail": str(detail), "params": params}).encode()
        rec = struct.pack("<BQHIQQ", OP_MESSAGE, 22 + len(payload), ch.id, ch.seq, lt, lt) + payload
        self._append(ch, lt, rec)

    def flush(self) -> None:
        """Write every pending chunk and flush the file (no fsync)."""
        for ch in self._chans.values():
            self._write_chunk(ch)
        self._f.flush()

    def close(self, exit_reason: str = "completed") -> None:
        """Write pending chunks, the ``run_end`` metadata (exit reason), the summary and the footer."""
        if self._closed:
            return
        self.flush()
        self.add_metadata({"exit_reason": str(exit_reason), "ended_utc": _utc_now()}, name="run_end")
        self._emit(_record(OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channel_recs)]
        counts = b"".join(struct.pack("<HQ", c.id, c.count) for c in self._chans.values())
        lt0, lt1 = self._lt_range or (0, 0)
        stats = _record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", sum(c.count for c in self._chans.values()), len(self._schemas), len(self._chans),
            0, self._metadata_count, self._n_chunks, lt0, lt1)
            + struct.pack("<I", len(counts)) + counts)
        groups += [(OP_STATISTICS, [stats]), (OP_CHUNK_INDEX, self._chunk_indexes),
                   (OP_METADATA_INDEX, self._metadata_indexes)]
        summary = bytearray()
        offsets = bytearray()
        for op, recs in groups:
            if not recs:
                continue
            start = summary_start + len(summary)
            blob = b"".join(recs)
            summary += blob
            offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, len(blob)))
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._emit(bytes(summary))
        self._emit(footer_head + struct.pack("<I", crc))
        self._emit(MAGIC)
        self._f.close()
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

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


def _version() -> str:
    import epsrig

    return epsrig.__version__


# ---------------------------------------------------------------------------------------------------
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


class LogReader:
    """Read an epsrig log (or any MCAP file with fixed-layout CDR or JSON channels).

    The file is scanned from the start (not through the summary), so a file cut short by a crash
    reads up to its last complete record: ``truncated`` is then True and ``notes`` says where it
    ends.  A file that is not MCAP raises EpsrigError naming the file.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.notes: list[str] = []
        self.truncated = False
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
        self._events: list[dict] | None = None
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
                name, p = self._pstr_at(body)
                meta, p = self._pmap_at(p)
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
            self.notes.append(f"{self.path}: truncated at byte {pos} of {size} (writer did not close "
                              f"the log); read {len(self._chunks)} complete chunks, data up to "
                              f"log time {last_t:.3f} s")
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

    def _pstr_at(self, p: int, buf=None) -> tuple[str, int]:
        buf = self._mm if buf is None else buf
        (n,) = struct.unpack_from("<I", buf, p)
        return bytes(buf[p + 4: p + 4 + n]).decode(), p + 4 + n

    def _pmap_at(self, p: int, buf=None) -> tuple[dict[str, str], int]:
        buf = self._mm if buf is None else buf
        (n,) = struct.unpack_from("<I", buf, p)
        end = p + 4 + n
        p += 4
        out = {}
        while p < end:
            k, p = self._pstr_at(p, buf)
            v, p = self._pstr_at(p, buf)
            out[k] = v
        return out, end

    def _schema_or_channel(self, op: int, buf, body: int) -> None:
        u = struct.unpack_from
        if op == OP_SCHEMA:
            sid = u("<H", buf, body)[0]
            name, p = self._pstr_at(body + 2, buf)
            enc, p = self._pstr_at(p, buf)
            (dl,) = u("<I", buf, p)
            self._schemas.setdefault(sid, (name, enc, bytes(buf[p + 4: p + 4 + dl])))
        else:
            cid, sid = u("<HH", buf, body)
            topic, p = self._pstr_at(body + 4, buf)
            enc, p = self._pstr_at(p, buf)
            meta, p = self._pmap_at(p, buf)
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
                out.update({k: _loads(v) for k, v in meta.items()})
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
        A name that is not in the log raises EpsrigError naming it.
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

    def close(self) -> None:
        if getattr(self, "_mm", None) is not None:
            try:
                self._mm.close()
            except BufferError:  # a view is still alive somewhere: the mapping goes with it
                pass
            self._mm = None
        if getattr(self, "_file", None) is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def _loads(v: str) -> Any:
    try:
        return json.loads(v)
    except ValueError:
        return v
