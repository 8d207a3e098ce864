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
frame costs ~1-2 us instead of cantools' ~6 us encode: decoding is one ``struct`` unpack of the
frame's fields, the whole (byte-aligned 8/16/32/64-bit) signals scaled together and the bit fields
of a byte looked up in a table of that byte's 256 values; encoding sets each signal's bits in one
integer.  Only little-endian (Intel) integer signals are supported; any other layout raises
``EpsrigError`` naming the signal.
"""

from __future__ import annotations

import struct
from operator import add as add_
from operator import itemgetter, mul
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
    b1 = (data[1] & 0xF0) | (counter & 0x0F)
    data[1] = b1
    if len(data) != 8:
        data[0] = e2e_crc(data, data_id)
        return data
    T2 = _T2  # e2e_crc of an 8-byte frame, written out: every frame of either side passes here
    reg = T2[(0xFF ^ b1) << 8 | data[2]]
    reg = T2[(reg ^ data[3]) << 8 | data[4]]
    reg = T2[(reg ^ data[5]) << 8 | data[6]]
    data[0] = T2[(reg ^ data[7]) << 8 | (data_id & 0xFF)] ^ 0xFF
    return data


def e2e_check(data: bytes | bytearray, data_id: int) -> bool:
    """True when byte 0 is the E2E CRC of the rest of the frame."""
    if len(data) != 8:
        return False
    T2 = _T2  # e2e_crc of an 8-byte frame, written out (see e2e_protect)
    reg = T2[(0xFF ^ data[1]) << 8 | data[2]]
    reg = T2[(reg ^ data[3]) << 8 | data[4]]
    reg = T2[(reg ^ data[5]) << 8 | data[6]]
    return data[0] == T2[(reg ^ data[7]) << 8 | (data_id & 0xFF)] ^ 0xFF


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


class _Signal:
    """One DBC signal as the codec sees it: its bits, raw range and physical scaling."""

    __slots__ = ("name", "start", "length", "signed", "scale", "offset", "integer", "lo", "hi", "mask")

    def __init__(self, message, s):
        if s.byte_order != "little_endian" or s.is_float:
            raise EpsrigError(f"DBC {message.name}.{s.name}: only little-endian integer signals are supported")
        self.name, self.start, self.length, self.signed = s.name, s.start, s.length, bool(s.is_signed)
        self.scale, self.offset = float(s.scale), float(s.offset)
        self.integer = self.scale == 1.0 and self.offset == 0.0  # decoded as the raw int
        n = s.length
        self.lo = -(1 << (n - 1)) if self.signed else 0
        self.hi = (1 << (n - 1)) - 1 if self.signed else (1 << n) - 1
        self.mask = (1 << n) - 1
        if (self.start + n + 7) // 8 > message.length:
            raise EpsrigError(f"DBC {message.name}.{s.name}: bits {self.start}..{self.start + n - 1} lie "
                              f"beyond the {message.length}-byte frame")

    @property
    def whole(self) -> bool:
        """Exactly one struct field: byte-aligned, 8, 16, 32 or 64 bits."""
        return self.start % 8 == 0 and self.length in (8, 16, 32, 64)

    def physical(self, raw: int):
        """The value of a raw (sign-extended) integer: itself for an integer signal."""
        return raw if self.integer else raw * self.scale + self.offset

    def bits(self, field: int, lo_byte: int) -> int:
        """The signal's raw value inside a field read from byte lo_byte on (sign-extended)."""
        raw = (field >> (self.start - 8 * lo_byte)) & self.mask
        if self.signed:
            half = 1 << (self.length - 1)
            raw = (raw ^ half) - half
        return raw


class _Field:
    """Bytes lo..hi of a frame read as one little-endian integer (one struct field) and the signals
    in it (indices into the message's signals)."""

    __slots__ = ("lo", "hi", "members")

    def __init__(self, lo: int, hi: int, members: list[int]):
        self.lo, self.hi, self.members = lo, hi, members

    @property
    def size(self) -> int:
        return self.hi - self.lo + 1


#: struct codes of a field of 1, 2, 4 or 8 bytes
_UNSIGNED = {1: "B", 2: "H", 4: "I", 8: "Q"}
_SIGNED = {1: "b", 2: "h", 4: "i", 8: "q"}


def _fields(name: str, sigs: list[_Signal], length: int) -> list[_Field]:
    """The frame cut into struct fields: a field per whole signal, and the bit fields in the smallest
    fields of 1, 2, 4 or 8 bytes that hold each of them whole (a field that has to widen over a
    whole signal takes that signal in as a bit field)."""
    fields = [_Field(s.start // 8, (s.start + s.length - 1) // 8, [i]) for i, s in enumerate(sigs)]
    while True:
        fields.sort(key=lambda f: f.lo)
        merged = fields[:1]
        for f in fields[1:]:
            last = merged[-1]
            if f.lo <= last.hi:
                last.hi, last.members = max(last.hi, f.hi), last.members + f.members
            else:
                merged.append(f)
        fields = merged
        odd = next((f for f in fields if f.size not in _UNSIGNED), None)
        if odd is None:
            return fields
        width = next((w for w in (2, 4, 8) if w >= odd.size), length + 1)
        if width > length:
            names = ", ".join(sigs[i].name for i in odd.members)
            raise EpsrigError(f"DBC {name}: signals {names} span {odd.size} bytes that no 1-, 2-, 4- or "
                              f"8-byte field of the {length}-byte frame holds")
        odd.lo = min(odd.lo, length - width)
        odd.hi = odd.lo + width - 1


def _whole_scale(s: _Signal):
    """A whole signal's factor: 1 (an int) for an integer signal, which stays an int."""
    return 1 if s.integer else s.scale


def _picker(indices: list[int]):
    """f(seq) -> the tuple of seq's items at `indices` (itemgetter, also for one index)."""
    if len(indices) == 1:
        i = indices[0]
        return lambda seq: (seq[i],)
    return itemgetter(*indices)


def _decoder(name: str, sigs: list[_Signal], length: int):
    """decode(data) -> the physical values in signal order: one struct unpack of the frame's fields,
    then the whole signals scaled together (`map`), each one-byte field of bit fields looked up in
    its table of 256 decoded tuples, and the bit fields of wider fields shifted and masked."""
    fields = _fields(name, sigs, length)
    fmt, at = "<", 0
    whole, tables, wide = [], [], []  # (field index, signal index), (field index, field), (field, signal)
    for k, f in enumerate(fields):
        s = sigs[f.members[0]]
        if len(f.members) == 1 and s.whole:
            whole.append((k, f.members[0]))
            code = (_SIGNED if s.signed else _UNSIGNED)[f.size]
        else:
            code = _UNSIGNED[f.size]
            if f.size == 1:
                tables.append((k, f))
            else:
                wide += [(k, f, i) for i in f.members]
        fmt += "x" * (f.lo - at) + code
        at = f.hi + 1
    unpack = struct.Struct(fmt + "x" * (length - at)).unpack
    # every field is scaled (a bit field's by 1: it only feeds its table or its shifts), so the
    # whole signals need no picking; the final reorder takes each signal's value from there
    whole_of = dict(whole)
    scale = tuple(_whole_scale(sigs[whole_of[k]]) if k in whole_of else 1 for k in range(len(fields)))
    offset = tuple(sigs[whole_of[k]].offset if k in whole_of and not sigs[whole_of[k]].integer else 0
                   for k in range(len(fields)))
    # v * k + 0.0 is v * k for every k > 0 (the sign of a zero is kept): the add is left out then
    add = any(offset) or any(k < 0 for k in scale)
    luts = tuple(tuple(tuple(sigs[i].physical(sigs[i].bits(v, f.lo)) for i in f.members) for v in range(256))
                 for _, f in tables)
    by_byte = tuple(zip((k for k, _ in tables), luts, strict=True))
    pick_wide = _picker([k for k, _, _ in wide]) if wide else None
    wide_sigs = [(sigs[i], f.lo) for _, f, i in wide]
    # where each signal's value stands in (scaled fields) + (table values) + (wide values)
    at = {i: k for k, i in whole}
    n = len(fields)
    for _, f in tables:
        for i in f.members:
            at[i], n = n, n + 1
    for _, _, i in wide:
        at[i], n = n, n + 1
    perm = [at[i] for i in range(len(sigs))]
    reorder = None if perm == list(range(len(fields))) else _picker(perm)

    def decode(data) -> tuple:
        c = unpack(data)
        out = tuple(map(add_, map(mul, c, scale), offset)) if add else tuple(map(mul, c, scale))
        for k, lut in by_byte:
            out += lut[c[k]]
        if pick_wide is not None:
            out += tuple(s.physical(s.bits(v, lo)) for (s, lo), v in zip(wide_sigs, pick_wide(c), strict=True))
        return out if reorder is None else reorder(out)
    return decode


def _encoder(sigs: list[_Signal], length: int):
    """encode(*values) -> bytearray: each value to its raw integer (an integer signal's value as it
    is, a scaled one rounded to its scale), saturated to the raw range, at its bits of the frame."""
    ints = tuple((i, s.lo, s.hi, s.mask, s.start) for i, s in enumerate(sigs) if s.integer)
    scaled = tuple((i, s.scale, s.offset, s.lo, s.hi, s.mask, s.start) for i, s in enumerate(sigs) if not s.integer)
    n = len(sigs)

    def encode(*values) -> bytearray:
        if len(values) != n:
            raise TypeError(f"encode takes {n} values ({len(values)} given)")
        raw = 0
        for i, lo, hi, mask, start in ints:
            r = int(values[i])
            raw |= ((lo if r < lo else (hi if r > hi else r)) & mask) << start
        for i, k, o, lo, hi, mask, start in scaled:
            r = round((values[i] - o) / k)
            raw |= ((lo if r < lo else (hi if r > hi else r)) & mask) << start
        return bytearray(raw.to_bytes(length, "little"))
    return encode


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
        sigs = [_Signal(message, sg) for sg in message.signals]
        self.encode = _encoder(sigs, self.length)
        self.decode = _decoder(message.name, sigs, self.length)

    def encode_dict(self, values: dict) -> bytearray:
        return self.encode(*(values.get(n, 0) for n in self.names))

    def decode_dict(self, data) -> dict:
        return dict(zip(self.names, self.decode(data), strict=True))


def codecs_from_dbc(path: str | Path) -> dict[str, FrameCodec]:
    """FrameCodec for every message of the DBC, by message name."""
    db = load_dbc(path)
    return {m.name: FrameCodec(m) for m in db.messages}
