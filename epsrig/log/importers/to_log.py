"""An imported file into an epsrig log: pick the reader by suffix, validate everything first, then
write the log under a temporary name and rename it, so a failed import leaves no half file and never
touches an existing log unless ``force``."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import ImportResult, TimeBase, parse_maps
from epsrig.log.importers.csv_file import COMPRESSED_SUFFIXES, read_csv
from epsrig.log.importers.mat import read_mat
from epsrig.log.importers.mdf import read_mdf
from epsrig.log.writer import LogWriter

_CSV = (".csv", ".txt", ".tsv")
#: metadata key of the ECU filter delay the identification aligns an imported log by
#: (identification.measured.ecu_delay_of reads it)
ECU_DELAY_KEY = "ecu_delay"
ECU_DELAY_MAX = 0.05  # s: longer is not a signal filter but a misassigned time column


def ecu_delay_value(value) -> float | None:
    """`value` as an ECU filter delay (s) in 0 ... ECU_DELAY_MAX, or None when it is not one."""
    try:
        d = float(value)
    except (TypeError, ValueError):
        return None
    return d if 0.0 <= d <= ECU_DELAY_MAX else None  # NaN fails the comparison


def _kind(path: Path) -> tuple[str, str]:
    """(the file type's suffix, the compression suffix or ''): ``a.csv.gz`` -> (".csv", ".gz")."""
    sfx = [s.lower() for s in path.suffixes]
    if sfx and sfx[-1] in COMPRESSED_SUFFIXES:
        return (sfx[-2] if len(sfx) > 1 else ""), sfx[-1]
    return (sfx[-1] if sfx else ""), ""


def write_log(out: Path, timebases: list[TimeBase], metadata: dict, force: bool = False) -> None:
    """Write time bases as signal channels (``/signals``, ``/signals_2``, ...) atomically."""
    out = Path(out)
    if out.exists() and not force:
        raise EpsrigError(f"{out}: exists already (use --force to overwrite)")
    tmp = out.with_name(out.name + ".partial")
    t0 = min((float(tb.t[0]) for tb in timebases if len(tb.t)), default=0.0)
    try:
        with LogWriter(tmp, metadata=metadata, log_time_origin=min(t0, 0.0)) as w:
            for i, tb in enumerate(timebases):
                topic = "/signals" if i == 0 else f"/signals_{i + 1}"
                w.add_signals(topic, [c.name for c in tb.columns], units={c.name: c.unit for c in tb.columns})
                if tb.columns:
                    w.write_block(topic, tb.t, np.column_stack([c.values for c in tb.columns]))
                else:
                    w.write_block(topic, tb.t, np.zeros((len(tb.t), 0)))
        os.replace(tmp, out)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


def import_file(path: str | os.PathLike, out: str | os.PathLike | None = None, maps: Iterable[str] | None = None,
                allow_nan: bool = False, force: bool = False, decimal: str | None = None,
                unit: str | None = None, ecu_delay: float = 0.0) -> ImportResult:
    """Import a .csv (also .csv.gz, .csv.bz2, .csv.xz), .mf4/.mdf/.dat or .mat file into an epsrig
    log (default: same name without the compression suffix, .mcap). ``decimal`` ("." or ","; None
    detects it) applies to CSV files. ``unit``: the unit under test, recorded as metadata ``unit``
    (what the pooling check compares). ``ecu_delay`` (s): how late the file's ECU signals are against
    its load cell (the ECU's filter), recorded as metadata ``ecu_delay`` for the identification to
    align by; 0: the file's time stamps taken as they are."""
    path = Path(path)
    if ecu_delay_value(ecu_delay) is None:
        raise EpsrigError(f"--ecu-delay: {ecu_delay:g} s is outside 0 ... {ECU_DELAY_MAX:g} s")
    mp = parse_maps(maps)
    ext, packed = _kind(path)
    if packed and ext not in _CSV:
        raise EpsrigError(f"{path}: compressed {ext or '(no type)'} file: only CSV is read compressed "
                          f"(.csv{packed}); decompress it first")
    if ext in _CSV:
        tb, warnings = read_csv(path, mp, allow_nan, decimal)
        tbs, fmt = [tb], "csv"
    elif decimal is not None:
        raise EpsrigError(f"{path}: --decimal applies to CSV files only")
    elif ext in (".mf4", ".mdf", ".dat", ".mf3"):
        tbs, warnings = read_mdf(path, mp, allow_nan)
        fmt = "mdf"
    elif ext == ".mat":
        tb, warnings = read_mat(path, mp, allow_nan)
        tbs, fmt = [tb], "mat"
    else:
        raise EpsrigError(f"{path}: unknown file type {ext or '(none)'!r} (expected .csv, .csv.gz, .csv.bz2, .csv.xz, .mf4 or .mat)")
    unused = [s for s in mp if not any(c.source == s or c.source.startswith(s + " ") for tb in tbs
                                       for c in tb.columns) and mp[s] != "t"]
    if unused:
        warnings.append(f"{path}: --map source(s) not found in the file: {', '.join(unused)}")
    out = Path(out) if out else path.with_name(path.name[: len(path.name) - len(packed)]).with_suffix(".mcap")
    if out.resolve() == path.resolve():
        raise EpsrigError(f"{out}: the output would overwrite the input")
    meta = {"procedure": "import", "source_file": str(path), "source_format": fmt,
            "column_map": mp, "import_warnings": warnings, ECU_DELAY_KEY: float(ecu_delay)}
    if unit is not None:
        if not unit.strip():
            raise EpsrigError("--unit: empty unit name")
        meta["unit"] = unit.strip()
    if tbs[0].origin:
        meta["time_origin"] = tbs[0].origin
    write_log(out, tbs, meta, force=force)
    signals = [c.name for tb in tbs for c in tb.columns]
    return ImportResult(out, int(len(tbs[0].t)), signals, warnings, fmt)

