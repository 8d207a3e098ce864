"""End-to-end protection and fast frame codecs for the EPS ECU CAN frames.

Shared by the ECU emulator (``rig/sim/ecu_emulator.py``) and the ECU driver (``rig/ecu.py``) so
both sides protect and check frames with the same code.

E2E scheme (AUTOSAR E2E profile 2 style), per message of ``config/eps_ecu.dbc``:

* byte 0 = ``CRC``: CRC-8/AUTOSAR (CRC8H2F: poly 0x2F, init 0xFF, xor-out 0xFF) over bytes 1..7
  followed by one byte ``E2E_DataID`` (a DBC message attribute, so the ID never travels on the
  bus but a frame with the right layout on the wrong ID fails the check);
* low nibble of byte 1 = ``AliveCounter``, incremented mod 16 by the sender for every frame; a
  receiver rejects a frame whose counter equals the last accepted one (repeated / stuck sender).

The CRC *definition* comes from ``crccheck.crc.Crc8Autosar``; for speed the byte table is derived
from it once at import (``Crc8Autosar.calc`` costs ~5 us per frame in pure Python, the table loop
well under 1 us) and a self-test compares both on the standard check string.

:class:`FrameCodec` pre-builds encode/decode functions for one DBC message from its signal table
(start bit, length, sign, scale, offset), so the DBC stays the single source of truth while a
frame costs ~1 us instead of cantools' ~6 us encode.  Only little-endian (Intel) integer signals
are compiled; any other layout raises ``EpsrigError`` naming the signal.
"""

from __future__ import annotations

from pathlib import Path

from crccheck.crc import Crc8Autosar

from epsrig.errors import EpsrigError

# Table for the MSB-first CRC8 register update reg' = T[reg ^ byte], derived from crccheck:
# calc([x], init=0) = T[x] ^ xor_out.
_T = tuple(Crc8Autosar.calc(bytes([x]), initvalue=0) ^ 0xFF for x in range(256))


def crc8_autosar(data: bytes | bytearray, init: int = 0xFF) -> int:
    """CRC-8/AUTOSAR (CRC8H2F) of `data`, identical to ``crccheck.crc.Crc8Autosar.calc``."""
    reg = init
    T = _T
    for b in data:
        reg = T[reg ^ b]
    return reg ^ 0xFF


if crc8_autosar(b"123456789") != Crc8Autosar.calc(b"123456789"):  # pragma: no cover
    raise ImportError("rig.e2e: CRC table does not reproduce crccheck Crc8Autosar")


# Two bytes per step: T2[(reg ^ b0) << 8 | b1] = T[T[reg ^ b0] ^ b1] (64 K entries, from _T).
_T2 = tuple(_T[_T[i >> 8] ^ (i & 0xFF)] for i in range(65536))


def e2e_crc(data: bytes | bytearray, data_id: int) -> int:
    """E2E CRC of an 8-byte frame: CRC8H2F over data[1:] then the DataID byte."""
    if len(data) != 8:
        reg = 0xFF
        T = _T
        for b in data[1:]:
            reg = T[reg ^ b]
        return _T[reg ^ (data_id & 0xFF)] ^ 0xFF
    T2 = _T2
    reg = T2[(0xFF ^ data[1]) << 8 | data[2]]
    reg = T2[(reg ^ data[3]) << 8 | data[4]]
    reg = T2[(reg ^ data[5]) << 8 | data[6]]
    return T2[(reg ^ data[7]) << 8 | (data_id & 0xFF)] ^ 0xFF


def e2e_protect(data: bytearray, counter: int, data_id: int) -> bytearray:
    """Write the alive counter (low nibble of byte 1) and the CRC (byte 0) into `data` in place."""
    data[1] = (data[1] & 0xF0) | (counter & 0x0F)
    data[0] = e2e_crc(data, data_id)
    return data


def e2e_check(data: bytes | bytearray, data_id: int) -> bool:
    """True when byte 0 is the E2E CRC of the rest of the frame."""
    return len(data) == 8 and data[0] == e2e_crc(data, data_id)


class CounterCheck:
    """Receiver side of the alive counter: rejects a repeated counter, counts gaps (lost frames)."""

    __slots__ = ("last", "repeated", "lost")

    def __init__(self) -> None:
        self.last = -1
        self.repeated = 0
        self.lost = 0

    def accept(self, counter: int) -> bool:
        last = self.last
        if counter == last:
            self.repeated += 1
            return False
        if last >= 0:
            self.lost += ((counter - last) & 0x0F) - 1
        self.last = counter
        return True


# ---------------------------------------------------------------------------------------------------
def load_dbc(path: str | Path):
    """cantools database of the ECU DBC, with a one-line error naming the file."""
    import cantools

    try:
        return cantools.database.load_file(str(path))
    except FileNotFoundError:
        raise EpsrigError(f"{path}: DBC file not found (rig config key ecu.dbc)") from None
    except Exception as e:  # cantools raises several parser error types
        raise EpsrigError(f"{path}: not a readable DBC file: {e}") from None


def data_id_of(message) -> int:
    """The E2E DataID of a cantools message (DBC attribute E2E_DataID; default: frame id & 0xFF)."""
    try:
        return int(message.dbc.attributes["E2E_DataID"].value)
    except (AttributeError, KeyError):
        return message.frame_id & 0xFF


class FrameCodec:
    """Compiled little-endian encode/decode of one DBC message.

    ``names`` is the signal order (DBC order).  ``encode(*values)`` takes physical values in that
    order and returns a ``bytearray`` (counter/CRC fields are raw integers like any signal);
    ``decode(data)`` returns a tuple of physical values in the same order (ints for signals with
    scale 1 and offset 0, floats otherwise).  Values beyond a signal's raw range saturate.
    """

    def __init__(self, message):
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.data_id = data_id_of(message)
        self.names: tuple[str, ...] = tuple(s.name for s in message.signals)
        self.index = {n: i for i, n in enumerate(self.names)}
        enc_lines, dec_terms = [], []
        args = ", ".join(f"v{i}" for i in range(len(self.names)))
        for i, s in enumerate(message.signals):
            if s.byte_order != "little_endian" or s.is_float:
                raise EpsrigError(
                    f"DBC {message.name}.{s.name}: only little-endian integer signals are supported")
            n, start = s.length, s.start
            scale, offset = float(s.scale), float(s.offset)
            lo = -(1 << (n - 1)) if s.is_signed else 0
            hi = (1 << (n - 1)) - 1 if s.is_signed else (1 << n) - 1
            mask = (1 << n) - 1
            integer = scale == 1.0 and offset == 0.0
            if integer:
                enc_lines.append(f"    r = int(v{i})")
            else:
                enc_lines.append(f"    r = int(round((v{i} - {offset!r}) / {scale!r}))")
            enc_lines.append(f"    r = {lo} if r < {lo} else ({hi} if r > {hi} else r)")
            enc_lines.append(f"    raw |= (r & {mask}) << {start}")
            raw = f"((x >> {start}) & {mask})"
            if s.is_signed:
                raw = f"(({raw} ^ {1 << (n - 1)}) - {1 << (n - 1)})"
            dec_terms.append(raw if integer else f"{raw} * {scale!r} + {offset!r}")
        L = self.length
        src = (f"def encode({args}):\n    raw = 0\n" + "\n".join(enc_lines)
               + f"\n    return bytearray(raw.to_bytes({L}, 'little'))\n"
               f"def decode(data):\n    x = int.from_bytes(data, 'little')\n"
               f"    return ({', '.join(dec_terms)},)\n")
        ns: dict = {}
        exec(compile(src, f"<FrameCodec {message.name}>", "exec"), ns)  # noqa: S102 - generated from the DBC
        self.encode = ns["encode"]
        self.decode = ns["decode"]

    def encode_dict(self, values: dict) -> bytearray:
        return self.encode(*(values.get(n, 0) for n in self.names))

    def decode_dict(self, data) -> dict:
        return dict(zip(self.names, self.decode(data), strict=True))


def codecs_from_dbc(path: str | Path) -> dict[str, FrameCodec]:
    """FrameCodec for every message of the DBC, by message name."""
    db = load_dbc(path)
    return {m.name: FrameCodec(m) for m in db.messages}
