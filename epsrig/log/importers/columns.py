"""What every importer produces: columns (name, unit, float64 values) on a time base, and the
``--map`` rename table."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.signals import SIGNALS


@dataclass
class Column:
    name: str
    values: np.ndarray
    unit: str = ""  # unit as stored (the contract unit for contract signals)
    source: str = ""  # name in the source file


@dataclass
class TimeBase:
    t: np.ndarray
    columns: list[Column] = field(default_factory=list)
    source: str = ""
    origin: str = ""  # the date-time that t = 0 stands for, when the file's time column held date-times


@dataclass
class ImportResult:
    log: Path
    rows: int
    signals: list[str]
    warnings: list[str]
    source_format: str


# ---------------------------------------------------------------------------------------------------
def parse_maps(items: Iterable[str] | None) -> dict[str, str]:
    """``--map NAME=SIGNAL`` items → {source channel name: contract name}.

    Documented form is ``CONTRACT=SOURCE`` (e.g. ``T_sen=TorsionBarTorque``); when the left side
    is not a contract name but the right side is, the pair is read the other way round.
    """
    out: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise EpsrigError(f"--map {item!r}: expected NAME=SOURCE_CHANNEL")
        a, b = (s.strip() for s in item.split("=", 1))
        if not a or not b:
            raise EpsrigError(f"--map {item!r}: empty name")
        if a not in SIGNALS and b in SIGNALS:
            a, b = b, a
        if b in out:
            raise EpsrigError(f"--map {item!r}: source channel {b!r} is mapped twice")
        out[b] = a
    return out
