"""Import lab data (CSV, MDF4, MATLAB .mat) into an epsrig log, and export a log's signals to CSV.

Every importer produces columns (name, unit, float64 values) on one or more time bases and hands
them to `write_log`, which writes a normal epsrig log (epsrig/logfile.py): signals on ``/signals``
(further time bases of an MDF4 file on ``/signals_2``, ...), metadata ``procedure = "import"``,
``source_file``, ``source_format``.  Validation happens before anything is written, and the log is
written to a temporary name and renamed at the end, so a failed import leaves no half file and never
touches an existing log unless ``force``.

Units: a header ``F_r [N]`` (or ``F_r (N)``) names the column's unit.  For a contract signal it must
be the contract unit or a unit of the same quantity from epsrig.config.UNITS (``x_r [mm]`` is scaled
to m); for an extra column it must be a unit known there.  Anything else is an error naming the
column.  Without a suffix the contract unit (SI) is assumed.  CSV values in SI round-trip bit for bit
(import → export).
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.signals import SIGNALS, unit_of

_UNIT_SUFFIX = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<u1>[^\]]*)\]|\((?P<u2>[^)]*)\))\s*$")
_UNIT_ALIASES = {"°C": "degC", "degC": "degC", "C": "degC", "Nm": "Nm", "N·m": "Nm", "N.m": "Nm", "-": "1",
                 "": ""}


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


def _split_unit(header: str) -> tuple[str, str]:
    m = _UNIT_SUFFIX.match(header)
    if m:
        return m.group("name").strip(), (m.group("u1") if m.group("u1") is not None else m.group("u2")).strip()
    return header.strip(), ""


# ---------------------------------------------------------------------------------------------------
# CSV
def _sniff_delimiter(line: str) -> str:
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return ","


def read_csv(path: Path, maps: dict[str, str] | None = None, allow_nan: bool = False
             ) -> tuple[TimeBase, list[str]]:
    """A CSV file with a header row of signal names (``t`` required) → one time base."""
    src = str(path)
    maps = maps or {}
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise EpsrigError(f"{src}: file not found") from None
    except OSError as e:
        raise EpsrigError(f"{src}: cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
    # the header is the first line that is neither blank nor a leading '#' comment
    hdr_i = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if hdr_i is None:
        raise EpsrigError(f"{src}: empty file (expected a header row with 't' and signal names)")
    delim = _sniff_delimiter(lines[hdr_i])
    header = next(csv.reader([lines[hdr_i]], delimiter=delim))
    warnings: list[str] = []
    names: list[str] = []
    units: list[tuple[str, float]] = []
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        col = h.strip()
        if not col:
            raise EpsrigError(f"{src}: line {hdr_i + 1}, column {j + 1}: empty column name")
        base, u = _split_unit(col)
        name = maps.get(col, maps.get(base, base))
        if name in seen:
            raise EpsrigError(f"{src}: line {hdr_i + 1}: duplicate column {name!r} (columns {seen[name] + 1} "
                              f"and {j + 1})")
        seen[name] = j
        names.append(name)
        units.append(unit_factor(src, col, name, u))
    if "t" not in seen:
        raise EpsrigError(f"{src}: line {hdr_i + 1}: no 't' column (header: {', '.join(header)}; "
                          "use --map t=COLUMN)")
    extras = [n for n in names if n not in SIGNALS]
    if extras:
        warnings.append(f"{src}: kept {len(extras)} column(s) that are not contract signals as extra "
                        f"signals: {', '.join(extras)}")
    data_lines = lines[hdr_i + 1:]
    k = len(names)
    arr = _parse_numbers(src, data_lines, hdr_i + 1, delim, names, k)
    if arr.shape[0] == 0:
        raise EpsrigError(f"{src}: no data rows after the header")
    bad = ~np.isfinite(arr)
    if allow_nan:
        bad &= ~np.isnan(arr)
        bad[:, seen["t"]] = ~np.isfinite(arr[:, seen["t"]])
    if bad.any():
        i, j = np.argwhere(bad)[0]
        line = _line_of_row(data_lines, hdr_i + 1, int(i))
        hint = "" if allow_nan or names[j] == "t" else " (--allow-nan keeps NaN cells)"
        raise EpsrigError(f"{src}: line {line}, column {names[j]!r}: {float(arr[i, j])!r} is not a finite "
                          f"number{hint}")
    ti = seen["t"]
    t = arr[:, ti].copy()
    if len(t) > 1:
        d = np.diff(t)
        if not np.all(d > 0):
            i = int(np.argmax(~(d > 0))) + 1
            line = _line_of_row(data_lines, hdr_i + 1, i)
            raise EpsrigError(f"{src}: line {line}: t = {float(t[i])!r} is not after the previous t = {float(t[i - 1])!r} "
                              "(time must increase strictly)")
    tb = TimeBase(t * units[ti][1] if units[ti][1] != 1.0 else t, source=src)
    for j, name in enumerate(names):
        if j == ti:
            continue
        unit, f = units[j]
        v = np.ascontiguousarray(arr[:, j])
        if f != 1.0:
            v = v * f
            warnings.append(f"{src}: column {header[j].strip()!r} scaled by {f:g} to {unit}")
        tb.columns.append(Column(name, v, unit, header[j].strip()))
    if not tb.columns:
        warnings.append(f"{src}: only a 't' column")
    return tb, warnings


def _line_of_row(data_lines: Sequence[str], first_line_index: int, row: int) -> int:
    """1-based file line of data row `row` (blank lines are skipped, as the parser does)."""
    n = -1
    for i, ln in enumerate(data_lines):
        if ln.strip():
            n += 1
            if n == row:
                return first_line_index + i + 1
    return first_line_index + len(data_lines)


def _parse_numbers(src: str, data_lines: list[str], first: int, delim: str, names: list[str],
                   k: int) -> np.ndarray:
    """All data rows as a float64 (n, k) array; a bad cell raises naming its line and column."""
    body = "\n".join(data_lines)
    if not body.strip():
        return np.zeros((0, k))
    try:
        arr = np.loadtxt(io.StringIO(body), delimiter=delim, dtype=np.float64, ndmin=2, comments=None,
                         quotechar='"')
        if arr.shape[1] == k:
            return arr
    except ValueError:
        pass
    # slow path: find the first bad cell and say where it is
    for i, ln in enumerate(data_lines):
        if not ln.strip():
            continue
        cells = next(csv.reader([ln], delimiter=delim))
        if len(cells) != k:
            raise EpsrigError(f"{src}: line {first + i + 1}: {len(cells)} fields, the header has {k}")
        for j, c in enumerate(cells):
            try:
                float(c)
            except ValueError:
                raise EpsrigError(f"{src}: line {first + i + 1}, column {names[j]!r}: {c.strip()!r} is not "
                                  "a number") from None
    raise EpsrigError(f"{src}: could not read the numbers")  # pragma: no cover - loadtxt and float agree


# ---------------------------------------------------------------------------------------------------
# MDF4 (asammdf)
def read_mdf(path: Path, maps: dict[str, str] | None = None, allow_nan: bool = False
             ) -> tuple[list[TimeBase], list[str]]:
    """An MDF4/MDF3 file (Vector, ETAS, dSPACE, NI loggers) → one time base per channel group."""
    src = str(path)
    maps = maps or {}
    if not Path(path).exists():
        raise EpsrigError(f"{src}: file not found")
    try:
        from asammdf import MDF
    except ImportError:  # pragma: no cover - a dependency
        raise EpsrigError("asammdf is not installed (pip install asammdf)") from None
    try:
        mdf = MDF(path)
    except Exception as e:  # noqa: BLE001 - asammdf raises many kinds
        raise EpsrigError(f"{src}: not a readable MDF file ({type(e).__name__}: {e})") from None
    warnings: list[str] = []
    groups: dict[tuple, TimeBase] = {}
    seen: set[str] = set()
    skipped: list[str] = []
    try:
        for sig in mdf.iter_channels(skip_master=True):
            samples = np.asarray(sig.samples)
            if samples.ndim != 1 or samples.dtype.kind not in "fiub" or samples.dtype.names:
                skipped.append(sig.name)
                continue
            name = maps.get(sig.name, sig.name)
            if name == "t":
                skipped.append(sig.name)
                continue
            if name in seen:
                warnings.append(f"{src}: channel {sig.name!r} appears again (another group); kept the first")
                continue
            ts = np.asarray(sig.timestamps, dtype=np.float64)
            if len(ts) != len(samples) or len(ts) == 0:
                skipped.append(sig.name)
                continue
            unit, f = unit_factor(src, f"{sig.name} [{sig.unit}]" if sig.unit else sig.name, name,
                                  str(sig.unit or ""))
            v = samples.astype(np.float64)
            if f != 1.0:
                v = v * f
                warnings.append(f"{src}: channel {sig.name!r} scaled by {f:g} to {unit}")
            bad = ~np.isfinite(v) if not allow_nan else np.isinf(v)
            if bad.any():
                i = int(np.argmax(bad))
                raise EpsrigError(f"{src}: channel {sig.name!r}, sample {i} (t = {float(ts[i])!r} s): {float(v[i])!r} is "
                                  "not a finite number" + ("" if allow_nan else " (--allow-nan keeps NaN)"))
            key = (len(ts), float(ts[0]), float(ts[-1]), hash(ts.tobytes()))
            tb = groups.get(key)
            if tb is None:
                d = np.diff(ts)
                if len(ts) > 1 and not np.all(d > 0):
                    i = int(np.argmax(~(d > 0))) + 1
                    raise EpsrigError(f"{src}: channel {sig.name!r}: time {float(ts[i])!r} s at sample {i} is not "
                                      "after the previous one (time must increase strictly)")
                tb = groups[key] = TimeBase(ts, source=src)
            tb.columns.append(Column(name, v, unit, sig.name))
            seen.add(name)
    finally:
        mdf.close()
    if skipped:
        warnings.append(f"{src}: skipped {len(skipped)} non-numeric or master channel(s): "
                        f"{', '.join(skipped[:8])}{' ...' if len(skipped) > 8 else ''}")
    if not groups:
        raise EpsrigError(f"{src}: no numeric channels")
    tbs = sorted(groups.values(), key=lambda g: (-sum(c.name in SIGNALS for c in g.columns), -len(g.t)))
    extras = [c.name for g in tbs for c in g.columns if c.name not in SIGNALS]
    if extras:
        warnings.append(f"{src}: kept {len(extras)} channel(s) that are not contract signals as extra "
                        f"signals: {', '.join(extras[:8])}{' ...' if len(extras) > 8 else ''}")
    return tbs, warnings


# ---------------------------------------------------------------------------------------------------
# MATLAB .mat (scipy.io)
def _flatten_mat(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not k.startswith("__"):
                _flatten_mat(v, f"{prefix}.{k}" if prefix else k, out)
    else:
        out[prefix] = obj


def _dspace(d: dict) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]] | None:
    """dSPACE ControlDesk/TRC layout: a struct with X (time: Data) and Y (array of Name, Data)."""
    x, y = d.get("X"), d.get("Y")
    if x is None or y is None:
        return None
    if isinstance(x, list | np.ndarray) and len(x) and isinstance(x[0], dict):
        x = x[0]
    if not isinstance(x, dict) or "Data" not in x:
        return None
    ys = list(y) if isinstance(y, list | np.ndarray) else [y]
    sigs = []
    for e in ys:
        if isinstance(e, dict) and "Name" in e and "Data" in e:
            nm = str(e["Name"]).strip().strip('"')
            sigs.append((nm.rsplit("/", 1)[-1].strip('"'), np.asarray(e["Data"])))
    return np.asarray(x["Data"]), sigs


def read_mat(path: Path, maps: dict[str, str] | None = None, allow_nan: bool = False
             ) -> tuple[TimeBase, list[str]]:
    """A MATLAB .mat file (v4-v7) with a time vector ``t`` (or ``--map t=NAME``) and signal vectors of
    the same length (struct fields allowed, named by their leaf or dotted path); dSPACE X/Y exports
    are understood."""
    src = str(path)
    maps = maps or {}
    if not Path(path).exists():
        raise EpsrigError(f"{src}: file not found")
    import scipy.io

    try:
        m = scipy.io.loadmat(path, simplify_cells=True)
    except NotImplementedError:
        raise EpsrigError(f"{src}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as e:  # noqa: BLE001 - scipy raises ValueError, TypeError, ...
        raise EpsrigError(f"{src}: not a readable .mat file ({type(e).__name__}: {e})") from None
    warnings: list[str] = []
    flat: dict[str, Any] = {}
    t_arr = None
    for k, v in m.items():
        if k.startswith("__"):
            continue
        ds = _dspace(v) if isinstance(v, dict) else None
        if ds is not None:
            t_arr = ds[0]
            for nm, arr in ds[1]:
                flat[nm] = arr
        else:
            _flatten_mat(v, k, flat)
    vectors: dict[str, np.ndarray] = {}
    leaf_count: dict[str, int] = {}
    for k in flat:
        leaf_count[k.rsplit(".", 1)[-1]] = leaf_count.get(k.rsplit(".", 1)[-1], 0) + 1
    skipped = []
    for k, v in flat.items():
        a = np.asarray(v)
        if a.dtype.kind not in "fiub" or a.ndim > 2 or (a.ndim == 2 and min(a.shape) != 1) or a.size < 1:
            skipped.append(k)
            continue
        leaf = k.rsplit(".", 1)[-1]
        name = leaf if leaf_count[leaf] == 1 else k
        name = maps.get(k, maps.get(name, name))
        if name in vectors:
            raise EpsrigError(f"{src}: variable {k!r}: duplicate signal {name!r}")
        vectors[name] = a.astype(np.float64).ravel()
    if t_arr is not None and "t" not in vectors:
        vectors["t"] = np.asarray(t_arr, dtype=np.float64).ravel()
    if "t" not in vectors:
        raise EpsrigError(f"{src}: no time vector 't' (variables: {', '.join(list(vectors)[:12])}; "
                          "use --map t=NAME)")
    t = vectors.pop("t")
    d = np.diff(t)
    if not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(t)))
        raise EpsrigError(f"{src}: variable 't', sample {i}: {float(t[i])!r} is not a finite number")
    if len(t) > 1 and not np.all(d > 0):
        i = int(np.argmax(~(d > 0))) + 1
        raise EpsrigError(f"{src}: variable 't', sample {i}: {float(t[i])!r} is not after the previous "
                          f"{float(t[i - 1])!r} (time must increase strictly)")
    tb = TimeBase(t, source=src)
    for name, v in vectors.items():
        if len(v) != len(t):
            skipped.append(f"{name} ({len(v)} samples, t has {len(t)})")
            continue
        bad = ~np.isfinite(v) if not allow_nan else np.isinf(v)
        if bad.any():
            i = int(np.argmax(bad))
            raise EpsrigError(f"{src}: variable {name!r}, sample {i} (t = {float(t[i])!r} s): {float(v[i])!r} is not a "
                              "finite number" + ("" if allow_nan else " (--allow-nan keeps NaN)"))
        tb.columns.append(Column(name, v, unit_of(name), name))
    if skipped:
        warnings.append(f"{src}: skipped {len(skipped)} variable(s) that are not signal vectors of t's "
                        f"length: {', '.join(skipped[:8])}{' ...' if len(skipped) > 8 else ''}")
    if not tb.columns:
        raise EpsrigError(f"{src}: no signal vectors of the same length as 't'")
    extras = [c.name for c in tb.columns if c.name not in SIGNALS]
    if extras:
        warnings.append(f"{src}: kept {len(extras)} variable(s) that are not contract signals as extra "
                        f"signals: {', '.join(extras[:8])}{' ...' if len(extras) > 8 else ''}")
    return tb, warnings


# ---------------------------------------------------------------------------------------------------
def write_log(out: Path, timebases: list[TimeBase], metadata: dict, force: bool = False) -> None:
    """Write time bases as signal channels (``/signals``, ``/signals_2``, ...) atomically."""
    from epsrig.logfile import LogWriter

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
                allow_nan: bool = False, force: bool = False) -> ImportResult:
    """Import a .csv, .mf4/.mdf/.dat or .mat file into an epsrig log (default: same name, .mcap)."""
    path = Path(path)
    mp = parse_maps(maps)
    ext = path.suffix.lower()
    if ext in (".csv", ".txt", ".tsv"):
        tb, warnings = read_csv(path, mp, allow_nan)
        tbs, fmt = [tb], "csv"
    elif ext in (".mf4", ".mdf", ".dat", ".mf3"):
        tbs, warnings = read_mdf(path, mp, allow_nan)
        fmt = "mdf"
    elif ext == ".mat":
        tb, warnings = read_mat(path, mp, allow_nan)
        tbs, fmt = [tb], "mat"
    else:
        raise EpsrigError(f"{path}: unknown file type {ext or '(none)'!r} (expected .csv, .mf4 or .mat)")
    unused = [s for s in mp if not any(c.source == s or c.source.startswith(s + " ") for tb in tbs
                                       for c in tb.columns) and mp[s] != "t"]
    if unused:
        warnings.append(f"{path}: --map source(s) not found in the file: {', '.join(unused)}")
    out = Path(out) if out else path.with_suffix(".mcap")
    if out.resolve() == path.resolve():
        raise EpsrigError(f"{out}: the output would overwrite the input")
    meta = {"procedure": "import", "source_file": str(path), "source_format": fmt,
            "column_map": mp, "import_warnings": warnings}
    write_log(out, tbs, meta, force=force)
    signals = [c.name for tb in tbs for c in tb.columns]
    return ImportResult(out, int(len(tbs[0].t)), signals, warnings, fmt)


# ---------------------------------------------------------------------------------------------------
def export_csv(log: str | os.PathLike, out: str | os.PathLike | None, signals: Sequence[str] | None = None,
               units: bool = False, stream=None) -> tuple[int, list[str], list[str]]:
    """Write a log's signals to CSV, ``t`` first, every value as Python's repr (shortest string that
    reads back to the same float64: import → export is bit-exact).  Returns (rows, names, notes).
    Signals from several channels are resampled onto the first one's time base (LogReader.signals).
    ``out`` None writes to ``stream``."""
    from epsrig.logfile import LogReader

    r = LogReader(log)
    notes = list(r.notes)
    names = list(signals) if signals else r.signal_names()
    names = [n for n in dict.fromkeys(names) if n != "t"]
    for n in names:
        r.signal_topic(n)  # EpsrigError naming a missing signal
    topics = list(dict.fromkeys(r.signal_topic(n) for n in names))
    if len(topics) > 1:
        notes.append(f"{log}: signals of {', '.join(topics[1:])} resampled onto the time base of {topics[0]}")
    data = r.signals(names)
    cols = [data["t"], *(data[n] for n in names)]
    if units:
        u = r.units()
        header = [f"{n} [{u[n]}]" if u.get(n) else n for n in ["t", *names]]
    else:
        header = ["t", *names]
    r.close()
    n = len(cols[0])
    tmp = None
    try:
        if out is not None and str(out) != "-":
            out = Path(out)
            tmp = out.with_name(out.name + ".partial")
            f = open(tmp, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed below
        else:
            f = stream
        with f if tmp is not None else _nullctx(f):
            f.write(",".join(header) + "\n")
            mat = np.column_stack(cols) if cols else np.zeros((n, 0))
            step = 65536
            rp = repr
            for i in range(0, n, step):
                rows = mat[i: i + step].tolist()
                f.write("".join(",".join(map(rp, row)) + "\n" for row in rows))
        if tmp is not None:
            os.replace(tmp, out)
    except BaseException:
        if tmp is not None and tmp.exists():
            tmp.unlink()
        raise
    return n, names, notes


class _nullctx:
    def __init__(self, f):
        self.f = f

    def __enter__(self):
        return self.f

    def __exit__(self, *exc):
        return False
