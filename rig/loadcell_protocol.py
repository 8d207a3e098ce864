"""Framed serial protocol of the load-cell amplifier (shared by emulator and driver).

Every frame, in both directions::

    0xA5 0x5A | TYPE (u8) | LEN (u8, payload bytes, <= 32) | PAYLOAD | CRC (u8)

``CRC`` is CRC-8/AUTOSAR (poly 0x2F, see ``rig.e2e``) over TYPE, LEN and PAYLOAD.  Multi-byte
fields are little-endian.

Host -> amplifier commands (each answered by an ACK frame):

===========  ====  =======================  ===================================================
command      TYPE  payload                  meaning
===========  ====  =======================  ===================================================
TARE         0x01  u16 n (samples, 0=64)    average the next n samples, subtract from then on
SET_RATE     0x02  u16 rate (Hz)            stream rate, 1..2000 Hz (must fit the baud rate)
START        0x03  -                        start streaming DATA frames
STOP         0x04  -                        stop streaming
INFO         0x05  -                        answered by an INFO frame (and an ACK)
===========  ====  =======================  ===================================================

Amplifier -> host:

* ``DATA`` 0x81: ``u16 seq`` (sample counter mod 65536), ``i32 force`` (mN, tared, + = the
  convention of ``F_r``), ``u8 status`` (bit0 overload, bit1 tared, bit2 tare in progress,
  bit3 ADC fault).  12 bytes on the wire: 1 kHz needs >= 120 kbit/s (default 460800 baud).
* ``ACK`` 0x82: ``u8 command TYPE``, ``u8 result`` (0 ok, 1 bad parameter, 2 busy,
  3 unknown command).
* ``INFO`` 0x83: ``u16 rate``, ``u8 streaming``, ``i32 tare offset (mN)``, ``u8 firmware``.

A receiver resynchronises after garbage by searching the next ``A5 5A`` and accepting a frame
only when TYPE is known, LEN matches TYPE and the CRC is right; every skipped byte is counted.
"""

from __future__ import annotations

import struct

from rig.e2e import crc8_autosar

SYNC = b"\xa5\x5a"
MAX_LEN = 32

TARE, SET_RATE, START, STOP, INFO_REQ = 0x01, 0x02, 0x03, 0x04, 0x05
DATA, ACK, INFO = 0x81, 0x82, 0x83

#: payload length of every known frame type (None = variable up to MAX_LEN)
PAYLOAD_LEN = {TARE: 2, SET_RATE: 2, START: 0, STOP: 0, INFO_REQ: 0, DATA: 7, ACK: 2, INFO: 8}
COMMAND_NAMES = {TARE: "TARE", SET_RATE: "SET_RATE", START: "START", STOP: "STOP", INFO_REQ: "INFO"}

ACK_OK, ACK_BAD_PARAM, ACK_BUSY, ACK_UNKNOWN = 0, 1, 2, 3

ST_OVERLOAD, ST_TARED, ST_TARING, ST_ADC_FAULT = 0x01, 0x02, 0x04, 0x08

DATA_FRAME_BYTES = 4 + PAYLOAD_LEN[DATA] + 1
_DATA = struct.Struct("<HiB")


def encode_frame(ftype: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_LEN:
        raise ValueError("payload too long")
    body = bytes((ftype, len(payload))) + payload
    return SYNC + body + bytes((crc8_autosar(body),))


def encode_data(seq: int, force_N: float, status: int) -> bytes:
    mN = int(round(force_N * 1000.0))
    mN = -0x80000000 if mN < -0x80000000 else (0x7FFFFFFF if mN > 0x7FFFFFFF else mN)
    body = b"\x81\x07" + _DATA.pack(seq & 0xFFFF, mN, status)
    return SYNC + body + bytes((crc8_autosar(body),))


def decode_data(payload: bytes) -> tuple[int, float, int]:
    """DATA payload -> (seq, force in N, status bits)."""
    seq, mN, status = _DATA.unpack(payload)
    return seq, mN * 1e-3, status


class FrameParser:
    """Incremental frame parser with resynchronisation; counts skipped bytes and CRC errors."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.garbage_bytes = 0
        self.crc_errors = 0
        self.frames = 0

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        buf = self.buf
        buf += data
        out: list[tuple[int, bytes]] = []
        i = 0
        n = len(buf)
        while True:
            j = buf.find(SYNC, i)
            if j < 0:
                # keep a trailing 0xA5 that may start the next sync
                keep = 1 if n and buf[n - 1] == 0xA5 else 0
                self.garbage_bytes += n - i - keep
                i = n - keep
                break
            if j > i:
                self.garbage_bytes += j - i
                i = j
            if n - i < 4:
                break
            ftype, ln = buf[i + 2], buf[i + 3]
            want = PAYLOAD_LEN.get(ftype)
            if want is None or ln != want:
                self.garbage_bytes += 1
                i += 1
                continue
            end = i + 4 + ln + 1
            if end > n:
                break
            if crc8_autosar(buf[i + 2:end - 1]) != buf[end - 1]:
                self.crc_errors += 1
                self.garbage_bytes += 1
                i += 1
                continue
            out.append((ftype, bytes(buf[i + 4:end - 1])))
            self.frames += 1
            i = end
        if i:
            del buf[:i]
        if len(buf) > 4096:  # never grow without bound on a line full of sync-like garbage
            self.garbage_bytes += len(buf)
            buf.clear()
        return out
