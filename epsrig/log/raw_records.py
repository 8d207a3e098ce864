"""Raw CAN frames and serial chunks as MCAP message records, a whole batch at a time.

The log's writer thread holds the interpreter lock the tick loop needs while it runs Python, so
its work per frame is what a run pays for raw logging. Here a batch of frames (a chunk's worth,
see epsrig/log/writer.py) becomes its records with numpy: the tuples are transposed once, every
field is filled by column and the data bytes of all frames are scattered into their zero-padded
fields at once. The bytes are those of packing each record with `struct` (tests/unit/
test_raw_records.py holds that).
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from operator import itemgetter

import numpy as np

from epsrig.log.records import CDR_LE, OP_MESSAGE

#: the CDR encapsulation header as uint8, for the `enc` field of every record dtype
CDR_BYTES = np.frombuffer(CDR_LE, dtype="u1")
_SEQ_MASK = np.uint64(0xFFFFFFFF)
_FIELD = [itemgetter(k) for k in range(6)]  # the fields of a raw frame tuple
#: a serial chunk's record up to its data: message header, CDR header, float64 t, uint32 length
SERIAL_HEAD = np.dtype({"names": ["op", "len", "ch", "seq", "lt", "pt", "enc", "t", "n"],
                        "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8", ("u1", (4,)), "<f8", "<u4"],
                        "offsets": [0, 1, 9, 11, 15, 23, 31, 35, 43], "itemsize": 47})


def joined(datas: Sequence) -> bytes:
    """The data of every frame, one after the other (bytes-like data as they are, else `bytes(d)`)."""
    try:
        return b"".join(datas)
    except TypeError:
        return b"".join(map(bytes, datas))


def grouped(keys: Sequence[Hashable]) -> tuple[np.ndarray | None, list[tuple[Hashable, int, int]]]:
    """The order that puts the items of each key together (stable; None: they are) and each key's
    (key, start, stop) in it, keys in order of their first appearance."""
    order = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    if len(order) == 1:
        return None, [(next(iter(order)), 0, len(keys))]
    code = np.fromiter(map(order.__getitem__, keys), dtype=np.intp, count=len(keys))
    spans, start = [], 0
    for k, n in zip(order, np.bincount(code, minlength=len(order)).tolist(), strict=True):
        spans.append((k, start, start + n))
        start += n
    return np.argsort(code, kind="stable"), spans


def scatter(out: np.ndarray, starts: np.ndarray, flat: np.ndarray, lens: np.ndarray) -> None:
    """Item k of the concatenated `flat` (`lens[k]` bytes) into `out` (uint8) from `starts[k]` on."""
    if flat.size == 0:
        return
    first = np.cumsum(lens) - lens  # where item k begins in flat
    out[np.repeat(starts - first, lens) + np.arange(flat.size)] = flat


def sequence(seq: int, n: int) -> np.ndarray:
    """The MCAP sequence numbers of n records after `seq` (uint32, wrapping)."""
    return (np.uint64(seq) + np.arange(n, dtype=np.uint64)) & _SEQ_MASK


def can_records(frames: Sequence[tuple], dtype: np.dtype,
                log_time) -> tuple[list[tuple[Hashable, int, int]], np.ndarray]:
    """The message records (`dtype`, epsrig/msg/CanFrame) of `frames` ``(bus, t, id, is_extended,
    data, is_rx)`` (at most 64 data bytes each) bus by bus, each bus's in their order, with every
    bus's (bus, start, stop) in them; channel ids and sequence numbers still 0 (`on_channel`).
    `log_time` maps t (s) to MCAP log times."""
    n = len(frames)
    order, spans = grouped(list(map(_FIELD[0], frames)))

    def column(k: int, kind) -> np.ndarray:  # (a column by itemgetter: zip's iterators would wake the gc)
        a = np.fromiter(map(_FIELD[k], frames), dtype=kind, count=n)
        return a if order is None else a[order]

    rec = np.zeros(n, dtype=dtype)  # the data fields zero padded
    rec["op"] = OP_MESSAGE
    rec["len"] = dtype.itemsize - 9
    t = column(1, np.float64)
    lt = log_time(t)
    rec["lt"] = lt
    rec["pt"] = lt
    rec["enc"] = CDR_BYTES
    rec["t"] = t
    rec["id"] = column(2, np.uint32)
    rec["is_extended"] = column(3, bool)
    rec["is_rx"] = column(5, bool)
    datas = list(map(_FIELD[4], frames))
    lens = np.fromiter(map(len, datas), dtype=np.intp, count=n)  # frame order, like the joined data
    row = np.arange(n)
    if order is not None:
        row[order] = np.arange(n)  # where each frame's record is
        rec["dlc"] = lens[order]
    else:
        rec["dlc"] = lens
    scatter(rec.view("u1"), row * dtype.itemsize + dtype.fields["data"][1],
            np.frombuffer(joined(datas), dtype="u1"), lens)
    return spans, rec


def on_channel(rec: np.ndarray, cid: int, seq: int) -> np.ndarray:
    """Records `rec` (CAN frames or signal samples) numbered for channel `cid` from `seq` on."""
    rec["ch"] = cid
    rec["seq"] = sequence(seq, len(rec))
    return rec


def serial_records(cid: int, seq: int, t: np.ndarray, lt: np.ndarray,
                   datas: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """The message records (epsrig/msg/SerialChunk, variable size) of serial chunks `datas` at `t`
    (s; log times `lt`) on channel `cid`, numbered from `seq` on: the bytes (uint8) and the end
    offset of each record in them."""
    n = len(datas)
    lens = np.fromiter(map(len, datas), dtype=np.intp, count=n)
    head = np.empty(n, dtype=SERIAL_HEAD)
    head["op"] = OP_MESSAGE
    head["len"] = SERIAL_HEAD.itemsize - 9 + lens  # the bytes after the opcode and this length
    head["ch"] = cid
    head["seq"] = sequence(seq, n)
    head["lt"] = lt
    head["pt"] = lt
    head["enc"] = CDR_BYTES
    head["t"] = t
    head["n"] = lens
    h = SERIAL_HEAD.itemsize
    ends = np.cumsum(lens + h)
    starts = ends - (lens + h)
    out = np.empty(int(ends[-1]) if n else 0, dtype="u1")
    out[(starts[:, None] + np.arange(h)).reshape(-1)] = head.view("u1")
    scatter(out, starts + h, np.frombuffer(joined(datas), dtype="u1"), lens)
    return out, ends
