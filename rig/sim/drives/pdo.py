"""PDO mapping of an emulated CANopen device: the communication (0x1400.., 0x1800..) and mapping
(0x1600.., 0x1A00..) parameters the master wrote over SDO, compiled to ``struct`` codecs.

A drive compiles its PDOs on the transition to OPERATIONAL (``compile_pdos``).  An RPDO becomes
one unpack and a list of setters, a TPDO one pack over a list of getters, because both run every
tick.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Protocol

import canopen

COB_DISABLED = 0x80000000  # bit 31 of the COB-ID entry: PDO not valid
N_PDOS = 4

_FMT = {canopen.objectdictionary.INTEGER8: "b", canopen.objectdictionary.UNSIGNED8: "B",
        canopen.objectdictionary.INTEGER16: "h", canopen.objectdictionary.UNSIGNED16: "H",
        canopen.objectdictionary.INTEGER32: "i", canopen.objectdictionary.UNSIGNED32: "I",
        canopen.objectdictionary.REAL32: "f", canopen.objectdictionary.BOOLEAN: "?"}


class MappedDevice(Protocol):
    """What the PDO compiler needs of a device: its object dictionary and the live values."""

    def od_int(self, index: int, sub: int = 0) -> int: ...

    def od_obj(self, index: int, sub: int = 0) -> canopen.objectdictionary.ODVariable: ...

    def rpdo_setter(self, index: int, sub: int) -> Callable[[int], None]: ...

    def tpdo_getter(self, index: int, sub: int) -> Callable[[], int]: ...


class Pdo:
    """One compiled PDO. For an RPDO `getters` holds (position in the frame, setter) pairs."""

    __slots__ = ("cob_id", "trans", "entries", "fmt", "n", "last", "getters", "encode")

    def __init__(self, cob_id, trans, entries, fmt):
        self.cob_id, self.trans, self.entries, self.fmt = cob_id, trans, entries, fmt
        self.n = 0
        self.last = None
        self.getters = ()
        self.encode = None


def _tpdo_encoder(pack, getters):
    """``pack(*[g() for g in getters])`` as one closure (a TPDO is encoded every tick)."""
    if len(getters) == 1:
        (g0,) = getters
        return lambda: pack(g0())
    if len(getters) == 2:
        g0, g1 = getters
        return lambda: pack(g0(), g1())
    if len(getters) == 3:
        g0, g1, g2 = getters
        return lambda: pack(g0(), g1(), g2())
    if len(getters) == 4:
        g0, g1, g2, g3 = getters
        return lambda: pack(g0(), g1(), g2(), g3())
    return lambda: pack(*[g() for g in getters])


def _rpdo_setters(dev: MappedDevice, entries) -> tuple:
    """Setters for the mapped objects; mode and targets before the controlword (its edges act
    on them: the PDO is one set-point)."""
    out = [(idx == 0x6040, k, dev.rpdo_setter(idx, sub)) for k, (idx, sub) in enumerate(entries)]
    out.sort(key=lambda e: e[0])
    return tuple((k, fn) for _, k, fn in out)


def compile_pdos(dev: MappedDevice) -> tuple[dict[int, Pdo], list[Pdo]]:
    """The valid RPDOs (by COB-ID) and TPDOs of `dev` from its communication/mapping objects."""
    rpdos: dict[int, Pdo] = {}
    tpdos: list[Pdo] = []
    od = dev.od_int
    for n in range(N_PDOS):
        for comm, mapping, is_rx in ((0x1400 + n, 0x1600 + n, True), (0x1800 + n, 0x1A00 + n, False)):
            cob = od(comm, 1)
            if cob & COB_DISABLED:
                continue
            trans = od(comm, 2)
            entries, fmt = [], "<"
            for s in range(1, od(mapping, 0) + 1):
                e = od(mapping, s)
                idx, sub = e >> 16, (e >> 8) & 0xFF
                entries.append((idx, sub))
                fmt += _FMT[dev.od_obj(idx, sub).data_type]
            p = Pdo(cob & 0x7FF, trans, tuple(entries), struct.Struct(fmt))
            if is_rx:
                p.getters = _rpdo_setters(dev, entries)
                rpdos[p.cob_id] = p
            else:
                p.getters = tuple(dev.tpdo_getter(i, s) for i, s in entries)
                p.encode = _tpdo_encoder(p.fmt.pack, p.getters)
                tpdos.append(p)
    return rpdos, tpdos
