"""CSV files into columns, in the dialects lab tools write.

* A header row of signal names (``t`` required, or ``--map t=COLUMN``), leading ``#`` lines skipped;
  the delimiter (``,`` ``;`` or tab) is the one that splits the header and the first data row into
  the same number of fields.
* Units: a suffix in the header (``F_r [N]``, ``F_r (N)``) or a units row right under the header
  (``s;Nm;N`` or ``[s];[Nm];[N]``: a row with no number in it); both may be given if they agree.
* Decimal comma (``0,5``) with a ``;`` or tab delimiter, detected from the first data rows or set
  with ``decimal=","`` (``epsrig import --decimal ,``).
* Compressed files (``.csv.gz``, ``.csv.bz2``, ``.csv.xz``) are read as they are, with the same
  detection.
* Empty cells are gaps: missing values (NaN) with ``allow_nan``, else an error naming the line and
  column.
* Time as ISO 8601 date-times (``2026-12-17T10:15:00.125``, space instead of ``T``, a comma before
  the fraction, ``Z`` or an offset): ``t`` becomes seconds since the first stamp, which is kept as
  the time base's origin.  Without a ``t`` column, a first column of date-times is the time.

Values written as Python ``repr`` (or 17 significant digits) import bit for bit.
"""

from __future__ import annotations

import bz2
import csv
import datetime as _dt
import gzip
import io
import lzma
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import Column, TimeBase
from epsrig.log.importers.units import split_unit, unit_factor
from epsrig.signals import SIGNALS

_COMMA_NUMBER = re.compile(r"^\s*[+-]?(\d+,\d*|,\d+)([eE][+-]?\d+)?\s*$")
_SNIFF_ROWS = 50  # data rows looked at to detect a decimal comma
_US = _dt.timedelta(microseconds=1)
# labs store long exports compressed; the file is read whole either way, so nothing else changes
_OPENERS = {".gz": gzip.open, ".bz2": bz2.open, ".xz": lzma.open}
COMPRESSED_SUFFIXES = tuple(_OPENERS)


@dataclass
class _Table:
    """A CSV file split into its parts: where the header is, how to read the cells."""
    src: str
    lines: list[str]
    hdr_i: int  # index of the header line in `lines`
    delim: str
    decimal: str  # "." or ","
    header: list[str]
    row_units: list[str] | None  # the units row, if there is one
    stamps: bool  # the time column holds date-times

    @property
    def data_start(self) -> int:
        """Index in `lines` of the first data row."""
        return self.hdr_i + 1 + (self.row_units is not None)


def _read_lines(src: str, path: Path) -> list[str]:
    opener = _OPENERS.get(Path(path).suffix.lower())
    try:
        if opener is None:
            raw = Path(path).read_bytes()
        else:
            with opener(path, "rb") as f:
                raw = f.read()
    except FileNotFoundError:
        raise EpsrigError(f"{src}: file not found") from None
    except (EOFError, gzip.BadGzipFile, lzma.LZMAError) as e:
        raise EpsrigError(f"{src}: not a complete {Path(path).suffix} file: {e}") from None
    except OSError as e:  # bz2 reports a bad stream as OSError too
        raise EpsrigError(f"{src}: cannot read: {e.strerror or e}") from None
    try:
        return raw.decode("utf-8-sig").splitlines()
    except UnicodeDecodeError:
        return raw.decode("latin-1").splitlines()


def _cells(line: str, delim: str) -> list[str]:
    return next(csv.reader([line], delimiter=delim))


def _sniff_delimiter(header: str, first_row: str | None) -> str:
    """The delimiter that splits the header into most fields and the first data row into as many
    (a ',' in a name or a decimal comma does not win over the ';' between the columns)."""
    best, n_best = None, 1
    for d in (";", "\t", ","):
        n = len(_cells(header, d))
        if n > n_best and (first_row is None or len(_cells(first_row, d)) == n):
            best, n_best = d, n
    if best is not None:
        return best
    return next((d for d in (",", ";", "\t") if d in header), ",")


def _is_number(cell: str, decimal: str) -> bool:
    try:
        float(cell.replace(",", ".") if decimal == "," else cell)
        return True
    except ValueError:
        return False


def _is_stamp(cell: str) -> bool:
    c = cell.strip()
    if len(c) < 10 or _is_number(c, ","):
        return False
    try:
        _dt.datetime.fromisoformat(c)
        return True
    except ValueError:
        return False


def _dialect(src: str, lines: list[str], decimal: str | None, maps: dict[str, str]) -> _Table:
    # the header is the first line that is neither blank nor a leading '#' comment
    hdr_i = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if hdr_i is None:
        raise EpsrigError(f"{src}: empty file (expected a header row with 't' and signal names)")
    rows = [ln for ln in lines[hdr_i + 1:] if ln.strip()][: _SNIFF_ROWS + 1]
    delim = _sniff_delimiter(lines[hdr_i], rows[0] if rows else None)
    header = _cells(lines[hdr_i], delim)
    first = _cells(rows[0], delim) if rows else []
    row_units = None
    if first and not any(_is_number(c, ",") or _is_stamp(c) for c in first if c.strip()) \
            and any(c.strip() for c in first) and lines[hdr_i + 1].strip():
        row_units, rows = first, rows[1:]
    if decimal is None:
        decimal = "," if delim != "," and any(
            _COMMA_NUMBER.match(c) for r in rows[:_SNIFF_ROWS] for c in _cells(r, delim)) else "."
    elif decimal == "," and delim == ",":
        raise EpsrigError(f"{src}: decimal comma given, but ',' also separates the columns "
                          "(a decimal comma needs a ';' or tab separator)")
    elif decimal not in (".", ","):
        raise EpsrigError(f"{src}: decimal separator {decimal!r}: expected '.' or ','")
    ti = _time_index(header, maps) or 0
    cells = _cells(rows[0], delim) if rows else []
    stamps = ti < len(cells) and _is_stamp(cells[ti])
    return _Table(src, lines, hdr_i, delim, decimal, header, row_units, stamps)


def _name(col: str, maps: dict[str, str]) -> str:
    """The signal name of a header cell: its --map target, else the name without unit suffix."""
    col = col.strip()
    base = split_unit(col)[0]
    return maps.get(col, maps.get(base, base))


def _time_index(header: Sequence[str], maps: dict[str, str]) -> int | None:
    """The column that is 't' (by name or --map), None without one."""
    return next((j for j, h in enumerate(header) if _name(h, maps) == "t"), None)


def _units(tab: _Table, j: int, col: str, name: str, suffix: str) -> tuple[str, float]:
    """(unit, factor) of column j from its header suffix and the units row (which must agree)."""
    line = tab.hdr_i + 1
    row = (tab.row_units[j] if j < len(tab.row_units) else "").strip() if tab.row_units else ""
    row = row[1:-1].strip() if row[:1] + row[-1:] in ("[]", "()") else row
    if row and suffix and row != suffix:
        raise EpsrigError(f"{tab.src}: line {line + 1}, column {col!r}: unit {row!r} in the units row but "
                          f"{suffix!r} in the header")
    src = f"{tab.src}: line {line + 1} (units row)" if row and not suffix else tab.src
    return unit_factor(src, col, name, suffix or row)


def _columns(tab: _Table, maps: dict[str, str]
             ) -> tuple[list[str], list[tuple[str, float]], dict[str, int], list[str]]:
    """Signal names, (unit, factor), name → column index, and warnings, of the header row."""
    line = tab.hdr_i + 1
    names: list[str] = []
    units: list[tuple[str, float]] = []
    seen: dict[str, int] = {}
    warnings: list[str] = []
    for j, h in enumerate(tab.header):
        col = h.strip()
        if not col:
            raise EpsrigError(f"{tab.src}: line {line}, column {j + 1}: empty column name")
        u = split_unit(col)[1]
        name = _name(col, maps)
        if name in seen:
            raise EpsrigError(f"{tab.src}: line {line}: duplicate column {name!r} (columns {seen[name] + 1} "
                              f"and {j + 1})")
        if j == 0 and tab.stamps and name != "t" and _time_index(tab.header, maps) is None:
            warnings.append(f"{tab.src}: column {col!r} (date-times) used as t")
            name = "t"
        seen[name] = j
        names.append(name)
        units.append(("s", 1.0) if name == "t" and tab.stamps else _units(tab, j, col, name, u))
    if "t" not in seen:
        raise EpsrigError(f"{tab.src}: line {line}: no 't' column (header: {', '.join(tab.header)}; "
                          "use --map t=COLUMN)")
    return names, units, seen, warnings


def read_csv(path: Path, maps: dict[str, str] | None = None, allow_nan: bool = False,
             decimal: str | None = None) -> tuple[TimeBase, list[str]]:
    """A CSV file with a header row of signal names (``t`` required) → one time base.
    ``decimal``: "." or ","; None detects it."""
    src = str(path)
    maps = maps or {}
    tab = _dialect(src, _read_lines(src, path), decimal, maps)
    names, units, seen, warnings = _columns(tab, maps)
    extras = [n for n in names if n not in SIGNALS]
    if extras:
        warnings.append(f"{src}: kept {len(extras)} column(s) that are not contract signals as extra "
                        f"signals: {', '.join(extras)}")
    if tab.decimal == "," and decimal is None:
        warnings.append(f"{src}: read with decimal comma (detected; --decimal . to read otherwise)")
    ti = seen["t"]
    data_lines = tab.lines[tab.data_start:]
    arr, origin = _parse_numbers(tab, data_lines, names, ti, allow_nan)
    if arr.shape[0] == 0:
        raise EpsrigError(f"{src}: no data rows after the header")
    _check_finite(tab, data_lines, arr, names, ti, allow_nan)
    t = arr[:, ti].copy()
    if len(t) > 1:
        d = np.diff(t)
        if not np.all(d > 0):
            i = int(np.argmax(~(d > 0))) + 1
            line = _line_of_row(data_lines, tab.data_start, i)
            raise EpsrigError(f"{src}: line {line}: t = {float(t[i])!r} is not after the previous t = {float(t[i - 1])!r} "
                              "(time must increase strictly)")
    tb = TimeBase(t * units[ti][1] if units[ti][1] != 1.0 else t, source=src, origin=origin)
    if origin:
        warnings.append(f"{src}: t is the time in s since the first time stamp, {origin}")
    for j, name in enumerate(names):
        if j == ti:
            continue
        unit, f = units[j]
        v = np.ascontiguousarray(arr[:, j])
        if f != 1.0:
            v = v * f
            warnings.append(f"{src}: column {tab.header[j].strip()!r} scaled by {f:g} to {unit}")
        tb.columns.append(Column(name, v, unit, tab.header[j].strip()))
    if not tb.columns:
        warnings.append(f"{src}: only a 't' column")
    return tb, warnings


def _check_finite(tab: _Table, data_lines: list[str], arr: np.ndarray, names: list[str], ti: int,
                  allow_nan: bool) -> None:
    bad = ~np.isfinite(arr)
    if allow_nan:
        bad &= ~np.isnan(arr)
        bad[:, ti] = ~np.isfinite(arr[:, ti])
    if bad.any():
        i, j = np.argwhere(bad)[0]
        line = _line_of_row(data_lines, tab.data_start, int(i))
        hint = "" if allow_nan or names[j] == "t" else " (--allow-nan keeps NaN cells)"
        raise EpsrigError(f"{tab.src}: line {line}, column {names[j]!r}: {float(arr[i, j])!r} is not a finite "
                          f"number{hint}")


def _line_of_row(data_lines: Sequence[str], first_line_index: int, row: int) -> int:
    """1-based file line of data row `row` (blank lines are skipped, as the parser does)."""
    n = -1
    for i, ln in enumerate(data_lines):
        if ln.strip():
            n += 1
            if n == row:
                return first_line_index + i + 1
    return first_line_index + len(data_lines)


def _gaps_as_nan(data_lines: list[str], delim: str) -> list[str]:
    """The data rows with every empty cell (nothing, blanks or ``""`` between two delimiters)
    written as ``nan``; blank lines stay blank (the parser skips them)."""
    d = re.escape(delim)
    blank = "[ ]*" if delim == "\t" else "[ \t]*"
    gap = re.compile(rf"(^|{d})(?:{blank}|{blank}\"\"{blank})(?={d}|\r?$)")
    return [gap.sub(r"\1nan", ln) if ln.strip() else ln for ln in data_lines]


def _parse_numbers(tab: _Table, data_lines: list[str], names: list[str], ti: int, allow_nan: bool = False
                   ) -> tuple[np.ndarray, str]:
    """All data rows as a float64 (n, k) array (date-times in column ``ti`` as s since the first),
    and the first date-time ('' without); a bad cell raises naming its line and column.
    ``allow_nan``: empty cells are gaps, read as NaN."""
    k = len(names)
    if allow_nan:
        data_lines = _gaps_as_nan(data_lines, tab.delim)
    body = "\n".join(data_lines)
    if not body.strip():
        return np.zeros((0, k)), ""
    if tab.decimal == ",":
        body = body.replace(",", ".")
    cols = [j for j in range(k) if j != ti] if tab.stamps else None
    arr = None
    try:
        arr = np.loadtxt(io.StringIO(body), delimiter=tab.delim, dtype=np.float64, ndmin=2, comments=None,
                         quotechar='"', usecols=cols)
    except ValueError:
        pass
    if not tab.stamps:
        if arr is not None and arr.shape[1] == k:
            return arr, ""
        _raise_bad_cell(tab, data_lines, names, ti, allow_nan)
    rows = [(i, _cells(ln, tab.delim)) for i, ln in enumerate(data_lines) if ln.strip()]
    if arr is None or any(len(c) != k for _i, c in rows) or arr.shape != (len(rows), k - 1):
        _raise_bad_cell(tab, data_lines, names, ti, allow_nan)
    t, origin = _stamps(tab, rows, names[ti], ti)
    return np.insert(arr, ti, t, axis=1), origin


def _stamps(tab: _Table, rows: list[tuple[int, list[str]]], col: str, ti: int) -> tuple[np.ndarray, str]:
    """Seconds since the first ISO 8601 date-time of the time column, and that first date-time."""
    out = np.empty(len(rows))
    t0 = None
    for n, (i, cells) in enumerate(rows):
        line = tab.data_start + i + 1
        try:
            stamp = _dt.datetime.fromisoformat(cells[ti].strip())
        except ValueError:
            raise EpsrigError(f"{tab.src}: line {line}, column {col!r}: {cells[ti].strip()!r} is not an ISO "
                              "date-time (like the first row's)") from None
        if t0 is None:
            t0 = stamp
        try:
            out[n] = ((stamp - t0) // _US) / 1e6
        except TypeError:
            raise EpsrigError(f"{tab.src}: line {line}, column {col!r}: {cells[ti].strip()!r} mixes date-times "
                              "with and without a time zone") from None
    return out, rows[0][1][ti].strip()


def _raise_bad_cell(tab: _Table, data_lines: list[str], names: list[str], ti: int, allow_nan: bool) -> None:
    """Find the first bad cell and say where it is."""
    k = len(names)
    comma = " (read with decimal comma)" if tab.decimal == "," else ""
    row = 0
    for i, ln in enumerate(data_lines):
        if not ln.strip():
            continue
        row += 1
        line = tab.data_start + i + 1
        cells = _cells(ln, tab.delim)
        if len(cells) != k:
            raise EpsrigError(f"{tab.src}: line {line}: {len(cells)} fields, the header has {k}")
        for j, c in enumerate(cells):
            if not c.strip() and not allow_nan and not (tab.stamps and j == ti):
                raise EpsrigError(f"{tab.src}: line {line} (data row {row}), column {names[j]!r}: empty cell "
                                  "(--allow-nan accepts gaps as missing values)")
            if not (tab.stamps and j == ti) and not _is_number(c, tab.decimal):
                raise EpsrigError(f"{tab.src}: line {line}, column {names[j]!r}: {c.strip()!r} is not "
                                  f"a number{comma}")
    raise EpsrigError(f"{tab.src}: could not read the numbers")  # pragma: no cover - loadtxt and float agree
