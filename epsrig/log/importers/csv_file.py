"""CSV files into columns: a header row of signal names (``t`` required), optional unit suffixes,
delimiter ``,`` ``;`` or tab detected from the header, leading ``#`` lines skipped.  Values written as
Python ``repr`` (or 17 significant digits) import bit for bit."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import Column, TimeBase
from epsrig.log.importers.units import split_unit, unit_factor
from epsrig.signals import SIGNALS


def _sniff_delimiter(line: str) -> str:
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return ","


def _columns(src: str, header: Sequence[str], line: int, maps: dict[str, str]
             ) -> tuple[list[str], list[tuple[str, float]], dict[str, int]]:
    """Signal names, (unit, factor) and name → column index of a header row (file line ``line``)."""
    names: list[str] = []
    units: list[tuple[str, float]] = []
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        col = h.strip()
        if not col:
            raise EpsrigError(f"{src}: line {line}, column {j + 1}: empty column name")
        base, u = split_unit(col)
        name = maps.get(col, maps.get(base, base))
        if name in seen:
            raise EpsrigError(f"{src}: line {line}: duplicate column {name!r} (columns {seen[name] + 1} "
                              f"and {j + 1})")
        seen[name] = j
        names.append(name)
        units.append(unit_factor(src, col, name, u))
    if "t" not in seen:
        raise EpsrigError(f"{src}: line {line}: no 't' column (header: {', '.join(header)}; "
                          "use --map t=COLUMN)")
    return names, units, seen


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
    names, units, seen = _columns(src, header, hdr_i + 1, maps)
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

