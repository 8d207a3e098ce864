"""MDF4/MDF3 files (Vector, ETAS, dSPACE, NI loggers; read with asammdf) into columns, one time
base per set of channels that share their timestamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import Column, TimeBase
from epsrig.log.importers.units import unit_factor
from epsrig.signals import SIGNALS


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

