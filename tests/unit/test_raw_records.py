"""Raw CAN frames and serial chunks encoded a batch at a time (epsrig/log/raw_records.py): the bytes
of packing each record with `struct`, and the log they make reads back frame for frame."""

from __future__ import annotations

import math
import struct

import numpy as np

from epsrig.log import LogReader, LogWriter
from epsrig.log.raw_records import can_records, grouped, on_channel, serial_records
from epsrig.log.records import CDR_LE, OP_MESSAGE
from epsrig.log.ros2msg import payload_dtype, record_dtype
from epsrig.log.schema import CAN_SCHEMA

CAN_RECORD = struct.Struct("<BQHIQQ4sdI??B64s")
SERIAL_HEAD = struct.Struct("<BQHIQQ4sdI")


def _ns(t: float) -> int:
    x = t * 1e9
    return int(round(x)) if x > 0 and math.isfinite(x) else 0


def _ns_array(t: np.ndarray) -> np.ndarray:
    x = np.rint(t * 1e9)
    return np.where(np.isfinite(x) & (x > 0), x, 0.0).astype(np.uint64)


def _frames() -> list[tuple]:
    """Two buses, empty to 64-byte data of bytes and bytearray, both directions, extended ids,
    shared and negative times."""
    out = []
    for k in range(40):
        data = bytes((k * 7 + j) % 256 for j in range((k * 5) % 65))
        out.append(("ecu" if k % 3 else "drives", (k // 4) * 1e-3 - 0.002, 0x80 + k * 0x1001, k % 7 == 0,
                    bytearray(data) if k % 2 else data, k % 5 != 0))
    return out


def test_can_records_are_the_struct_packed_records():
    frames = _frames()
    dtype = record_dtype(payload_dtype(CAN_SCHEMA))
    spans, rec = can_records(frames, dtype, _ns_array)
    assert [b for b, _, _ in spans] == ["drives", "ecu"]
    for cid, (b, start, stop) in enumerate(spans, start=3):
        seq0 = 0xFFFFFFFE  # the sequence number wraps
        got = on_channel(rec[start:stop], cid, seq0).tobytes()
        mine = [f for f in frames if f[0] == b]
        expect = b"".join(
            CAN_RECORD.pack(OP_MESSAGE, CAN_RECORD.size - 9, cid, (seq0 + i) & 0xFFFFFFFF, _ns(t), _ns(t), CDR_LE,
                            t, aid, ext, rx, len(data), bytes(data))
            for i, (_b, t, aid, ext, data, rx) in enumerate(mine))
        assert got == expect


def test_serial_records_are_the_struct_packed_records():
    datas = [b"", b"\x02abc", bytearray(b"\x00" * 12), bytes(range(200))]
    t = np.array([0.0, 1e-3, 1e-3, 2.5e-3])
    data, ends = serial_records(2, 7, t, _ns_array(t), datas)
    expect = [SERIAL_HEAD.pack(OP_MESSAGE, 38 + len(d), 2, 7 + i, _ns(ti), _ns(ti), CDR_LE, ti, len(d)) + bytes(d)
              for i, (ti, d) in enumerate(zip(t.tolist(), datas, strict=True))]
    assert data.tobytes() == b"".join(expect)
    assert ends.tolist() == np.cumsum([len(r) for r in expect]).tolist()


def test_items_grouped_by_key_in_order_of_first_appearance():
    assert grouped(["a", "a", "a"]) == (None, [("a", 0, 3)])
    order, spans = grouped(["b", "a", "b", "c", "a"])
    assert order.tolist() == [0, 2, 1, 4, 3] and spans == [("b", 0, 2), ("a", 2, 4), ("c", 4, 5)]


def test_raw_frames_read_back_across_chunk_cuts(tmp_path):
    """Small chunks, so that the batch of a flush is cut inside; written in blocks like the engine."""
    frames = _frames() * 30
    p = tmp_path / "raw.mcap"
    with LogWriter(p, chunk_size=2000) as w:
        for i in range(0, len(frames), 64):
            w.write_can_batch(frames[i:i + 64])
        w.write_serial_batch([("loadcell", k * 1e-3, bytes([k % 256]) * (k % 13)) for k in range(500)])
        w.write_serial("loadcell_tx", 0.5, b"T\r\n")
    r = LogReader(p)
    for b in ("ecu", "drives"):
        got = r.can_frames(b)
        mine = [f for f in frames if f[0] == b]
        assert got["id"].tolist() == [f[2] for f in mine]
        assert got["dlc"].tolist() == [len(f[4]) for f in mine]
        assert [bytes(row[:n]) for row, n in zip(got["data"], got["dlc"], strict=True)] == [bytes(f[4]) for f in mine]
    chunks = r.serial_chunks("loadcell")
    assert [d for _t, _dev, d in chunks] == [bytes([k % 256]) * (k % 13) for k in range(500)]
    assert [d for _t, _dev, d in r.serial_chunks("loadcell_tx")] == [b"T\r\n"]
