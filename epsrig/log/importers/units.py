"""Units of imported columns: a header ``F_r [N]`` (or ``F_r (N)``) names the column's unit.

For a contract signal it must be the contract unit or a unit of the same quantity from
epsrig.config.UNITS (``x_r [mm]`` is scaled to m); for an extra column it must be a unit known there
or a common lab unit (LAB_UNITS).  Anything else is an error naming the column.  Without a suffix the
contract unit (SI) is assumed.
"""

from __future__ import annotations

import re

from epsrig.errors import EpsrigError
from epsrig.signals import SIGNALS, unit_of

_UNIT_SUFFIX = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")
_UNIT_ALIASES = {"°C": "degC", "degC": "degC", "C": "degC", "Nm": "Nm", "N·m": "Nm", "N.m": "Nm", "-": "1",
                 "": ""}

#: units of extra (non-contract) columns that lab DAQ files commonly carry, besides epsrig.config.UNITS
LAB_UNITS = ("V", "mV", "kV", "A", "mA", "W", "kW", "Pa", "kPa", "MPa", "bar", "mbar", "K", "m/s^2",
             "g", "km/h", "ohm", "Ohm", "Ω", "bit", "byte", "counts", "count", "Nm/s", "1/s", "1/min", "l/min")


def _all_units() -> dict[str, tuple[str, float]]:
    """Every unit string of epsrig.config.UNITS → (SI unit, factor)."""
    from epsrig.config import UNITS

    out: dict[str, tuple[str, float]] = {}
    for si, table in UNITS.items():
        for u, f in table.items():
            out.setdefault(u, (si, f))
    for si in {s.unit for s in SIGNALS.values()} | set(LAB_UNITS):
        out.setdefault(si, (si, 1.0))
    return out


def unit_factor(source: str, column: str, name: str, unit: str) -> tuple[str, float]:
    """(stored unit, factor to it) for a column with unit suffix ``unit`` (may be '')."""
    unit = _UNIT_ALIASES.get(unit.strip(), unit.strip())
    target = unit_of(name)
    if target:
        if not unit or unit == target:
            return target, 1.0
        from epsrig.config import UNITS

        table = UNITS.get(target, {target: 1.0})
        if unit in table:
            return target, table[unit]
        raise EpsrigError(f"{source}: column {column!r}: unit {unit!r} is not a unit of {name} "
                          f"({target}; accepted: {', '.join(table)})")
    if not unit:
        return "", 1.0
    if unit not in _all_units():
        raise EpsrigError(f"{source}: column {column!r}: unknown unit {unit!r}")
    return unit, 1.0


def split_unit(header: str) -> tuple[str, str]:
    m = _UNIT_SUFFIX.match(header)
    if m:
        return m.group("name").strip(), (m.group("u1") if m.group("u1") is not None else m.group("u2")).strip()
    return header.strip(), ""

