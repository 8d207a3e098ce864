"""MDF4/MDF3 files (Vector, ETAS, dSPACE, NI loggers; read with asammdf) into columns on one time
base.

Channel groups often run at different rates (a 1 kHz torque group, a 100 Hz CAN group, a 1 Hz
temperature).  The channels are resampled onto the time base of the first contract signal in file
order (the first channel when none is one), linearly (np.interp), as LogReader.signals resamples
the channels of a log: the signals the analysis needs keep their samples as recorded.  Outside
another group's time span its channels hold their end values (a warning says which).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import Column, TimeBase
from epsrig.log.importers.units import unit_factor
from epsrig.signals import SIGNALS


def _channel(src: str, sig, maps: dict[str, str], allow_nan: bool, warnings: list[str],
             skipped: list[str]) -> tuple[np.ndarray, Column] | None:
    """(timestamps, column) of one asammdf Signal, None when it is not a numeric signal."""
    samples = np.asarray(sig.samples)
    if samples.ndim != 1 or samples.dtype.kind not in "fiub" or samples.dtype.names:
        skipped.append(sig.name)
        return None
    name = maps.get(sig.name, sig.name)
    ts = np.asarray(sig.timestamps, dtype=np.float64)
    if name == "t" or len(ts) != len(samples) or len(ts) == 0:
        skipped.append(sig.name)
        return None
    unit, f = unit_factor(src, f"{sig.name} [{sig.unit}]" if sig.unit else sig.name, name, str(sig.unit or ""))
    v = samples.astype(np.float64)
    if f != 1.0:
        v = v * f
        warnings.append(f"{src}: channel {sig.name!r} scaled by {f:g} to {unit}")
    bad = ~np.isfinite(v) if not allow_nan else np.isinf(v)
    if bad.any():
        i = int(np.argmax(bad))
        raise EpsrigError(f"{src}: channel {sig.name!r}, sample {i} (t = {float(ts[i])!r} s): {float(v[i])!r} is "
                          "not a finite number" + ("" if allow_nan else " (--allow-nan keeps NaN)"))
    d = np.diff(ts)
    if len(ts) > 1 and not np.all(d > 0):
        i = int(np.argmax(~(d > 0))) + 1
        raise EpsrigError(f"{src}: channel {sig.name!r}: time {float(ts[i])!r} s at sample {i} is not "
                          "after the previous one (time must increase strictly)")
    return ts, Column(name, v, unit, sig.name)


def _groups(src: str, mdf, maps: dict[str, str], allow_nan: bool, warnings: list[str]) -> list[TimeBase]:
    """The numeric channels grouped by time base, in file order."""
    groups: dict[tuple, TimeBase] = {}
    seen: set[str] = set()
    skipped: list[str] = []
    for sig in mdf.iter_channels(skip_master=True):
        if maps.get(sig.name, sig.name) in seen:
            warnings.append(f"{src}: channel {sig.name!r} appears again (another group); kept the first")
            continue
        got = _channel(src, sig, maps, allow_nan, warnings, skipped)
        if got is None:
            continue
        ts, col = got
        key = (len(ts), float(ts[0]), float(ts[-1]), hash(ts.tobytes()))
        groups.setdefault(key, TimeBase(ts, source=src)).columns.append(col)
        seen.add(col.name)
    if skipped:
        warnings.append(f"{src}: skipped {len(skipped)} non-numeric or master channel(s): "
                        f"{', '.join(skipped[:8])}{' ...' if len(skipped) > 8 else ''}")
    return list(groups.values())


def _rate(t: np.ndarray) -> str:
    return f"{1.0 / float(np.median(np.diff(t))):.4g} Hz" if len(t) > 1 else "1 sample"


def _onto_first(src: str, groups: list[TimeBase], warnings: list[str]) -> TimeBase:
    """Every group's channels on the time base of the first contract signal (np.interp)."""
    base = next((g for g in groups if any(c.name in SIGNALS for c in g.columns)), groups[0])
    first = next((c for c in base.columns if c.name in SIGNALS), base.columns[0])
    out = TimeBase(base.t, list(base.columns), source=src)
    others = [g for g in groups if g is not base]
    held: list[str] = []
    for g in others:
        if g.t[-1] < base.t[0] or g.t[0] > base.t[-1]:
            raise EpsrigError(f"{src}: channel {g.columns[0].source!r} (t = {g.t[0]:g}..{g.t[-1]:g} s) does not "
                              f"overlap the time base of {first.source!r} (t = {base.t[0]:g}..{base.t[-1]:g} s)")
        if g.t[0] > base.t[0] or g.t[-1] < base.t[-1]:
            held += [c.source for c in g.columns]
        out.columns += [Column(c.name, np.interp(base.t, g.t, c.values), c.unit, c.source) for c in g.columns]
    if others:
        n = sum(len(g.columns) for g in others)
        warnings.append(f"{src}: resampled {n} channel(s) of {len(others)} other time base(s) "
                        f"({', '.join(_rate(g.t) for g in others)}) onto the time base of {first.source!r} "
                        f"({_rate(base.t)}, {len(base.t)} samples)")
    if held:
        warnings.append(f"{src}: channel(s) {', '.join(held[:8])}{' ...' if len(held) > 8 else ''} end inside "
                        f"t = {base.t[0]:g}..{base.t[-1]:g} s: held at their end values outside their span")
    return out


def read_mdf(path: Path, maps: dict[str, str] | None = None, allow_nan: bool = False
             ) -> tuple[list[TimeBase], list[str]]:
    """An MDF4/MDF3 file (Vector, ETAS, dSPACE, NI loggers) → one time base (as a list of one)."""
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
    try:
        groups = _groups(src, mdf, maps, allow_nan, warnings)
    finally:
        mdf.close()
    if not groups:
        raise EpsrigError(f"{src}: no numeric channels")
    tb = _onto_first(src, groups, warnings)
    extras = [c.name for c in tb.columns if c.name not in SIGNALS]
    if extras:
        warnings.append(f"{src}: kept {len(extras)} channel(s) that are not contract signals as extra "
                        f"signals: {', '.join(extras[:8])}{' ...' if len(extras) > 8 else ''}")
    return [tb], warnings
