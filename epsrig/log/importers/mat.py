"""MATLAB .mat files (v4-v7, read with scipy.io) into columns: a time vector ``t`` and signal
vectors of its length, struct fields and dSPACE ControlDesk X/Y exports included."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.importers.columns import Column, TimeBase
from epsrig.signals import SIGNALS, unit_of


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


def _vectors(src: str, m: dict, maps: dict[str, str]) -> tuple[dict[str, np.ndarray], list[str]]:
    """Every numeric vector of a loaded .mat file by signal name (leaf name, or the dotted path when
    the leaf is ambiguous; dSPACE X is ``t``), and the variables skipped as not vectors."""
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
    return vectors, skipped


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
    vectors, skipped = _vectors(src, m, maps)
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

