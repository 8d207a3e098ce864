"""User effect files: the file `epsrig effects new NAME --from SIGNAL` writes for a signal the
diagnosis pointed at, and the effect library with them (`estimator.effects`)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from epsrig.errors import EpsrigError
from estimator.effects import EFFECT_INPUTS, Effect, library
from estimator.effects.derived import DERIVED_NAMES

#: signal forms `diagnose`'s pointer ranks: SIGNAL, |SIGNAL|, sign(SIGNAL)
_FORM = re.compile(r"^(?:(?P<abs>\|(?P<a>\w+)\|)|(?:sign\((?P<s>\w+)\))|(?P<p>\w+))$")

TEMPLATE = '''"""{name}: friction that depends on {label} (written by `epsrig effects new {name} --from {label}`).

T_extra = u * ({equation}), u the friction direction (sigma0 z / T_fs of eq. 2a): a change of the
friction level with {label}. The fit finds the coefficients jointly with eq. (3); edit the shape
once the fit shows what it is.
"""
import numpy as np

from estimator.effects import Effect, Param


def columns(sig, nl):
    x = np.nan_to_num(np.asarray(sig["{signal}"], float))
{body}


EFFECT = Effect(
    name="{name}",
    summary="friction level depending on {label}",
    doc="Friction that changes with {label}; generated from the signal `diagnose` ranked first.",
    equation="T_extra = u * ({equation})",
    params=[{params}],
    uses=("{signal}", "omega_rot"),
    hint="the friction-direction-normalised residual follows {label}",
    columns_fn=columns,
)
'''


def effect_file_text(name: str, source: str) -> str:
    """The text of a ready user-effect file for the pointer's signal form `source` (F_r, |F_r|,
    sign(F_r)); signed signals get one slope per sign (a hinge at zero)."""
    m = _FORM.match(source.strip())
    if not m or not name.replace("_", "").isalnum():
        raise EpsrigError(f"effects new: NAME must be letters, digits and _ and --from SIGNAL, |SIGNAL| or "
                          f"sign(SIGNAL) (got {name!r}, {source!r})")
    sig = m.group("a") or m.group("s") or m.group("p")
    known = set(EFFECT_INPUTS) | set(DERIVED_NAMES) | {"t"}  # every signal the pointer ranks
    if sig not in known:
        raise EpsrigError(f"effects new --from: unknown signal {sig!r} (known: {', '.join(sorted(known))})")
    if m.group("abs"):
        body, eq, ps = '    return {"c_abs": sig["u"] * np.abs(x)}', f"c_abs |{sig}|", [("c_abs", "Nm per unit")]
    elif m.group("s"):
        body, eq, ps = '    return {"c_sign": sig["u"] * np.sign(x)}', f"c_sign sign({sig})", [("c_sign", "Nm")]
    else:
        body = '    return {"c_pos": sig["u"] * np.maximum(x, 0.0), "c_neg": sig["u"] * np.maximum(-x, 0.0)}'
        eq = f"c_pos max({sig}, 0) + c_neg max(-{sig}, 0)"
        ps = [("c_pos", "Nm per unit"), ("c_neg", "Nm per unit")]
    params = ", ".join(f'Param("{p}", "{u}", 0.0, doc="slope of the friction level")' for p, u in ps)
    return TEMPLATE.format(name=name, label=source, signal=sig, body=body, equation=eq, params=params)


def new_effect_file(name: str, source: str, out: str | Path | None = None) -> Path:
    """Write `out` (default NAME.py) for the pointer's signal form `source`; it must load as an
    effect file; an existing file is never overwritten."""
    path = Path(out or f"{name}.py")
    if path.exists():
        raise EpsrigError(f"effects new: {path} exists (choose another --out)")
    path.write_text(effect_file_text(name, source))
    library([str(path)])  # it must load
    return path


def effect_library(effect_files: Sequence[str] = ()) -> list[Effect]:
    """The built-in effects and those of `effect_files`, in the library's order."""
    return list(library(list(effect_files)).values())


def effect_lines(e: Effect) -> list[str]:
    """The text `epsrig effects list` prints for one effect."""
    out = [f"{e.name}  ({e.source})\n  {e.summary}\n  {e.equation}"]
    for p in e.params:
        kind = "fixed" if p.fixed else ("linear" if p.linear else "searched")
        out.append(f"    {p.name:14s} [{p.unit}] typical {p.typical or '-'} ({kind}) {p.doc}")
    return out
