"""`epsrig effects [list] [--effect-file FILE ...] [--json]`: the library of model effects;
`epsrig effects new NAME --from SIGNAL [--out FILE]`: a user effect file for one signal."""

from __future__ import annotations

import re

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
    from epsrig.errors import EpsrigError
    from estimator.effects import EFFECT_INPUTS

    m = _FORM.match(source.strip())
    if not m or not name.replace("_", "").isalnum():
        raise EpsrigError(f"effects new: NAME must be letters, digits and _ and --from SIGNAL, |SIGNAL| or "
                          f"sign(SIGNAL) (got {name!r}, {source!r})")
    sig = m.group("a") or m.group("s") or m.group("p")
    known = set(EFFECT_INPUTS) | {"t"}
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


def add_parser(sub) -> None:
    import argparse

    p = sub.add_parser("effects", help="the model effects that can be added to the friction/plant model",
                       description="The effect library: built-in physical terms and user-defined ones "
                                   "(--effect-file) with their equation and parameters (`effects list`, also "
                                   "what `epsrig effects` alone prints), and `effects new NAME --from SIGNAL`, "
                                   "which writes a user effect file for a signal diagnose pointed at.")
    _list_args(p, default=False)
    esub = p.add_subparsers(title="action", metavar="ACTION", parser_class=type(p))
    pl = esub.add_parser("list", help="list the effects with their equation and parameters (the default)",
                         description="Every effect of the library (and of --effect-file) with its physics, "
                                     "equation and parameters (unit, typical value, fixed/linear/searched).")
    _list_args(pl, default=argparse.SUPPRESS)  # given after `list` or before it: either counts
    pn = esub.add_parser("new", help="write a user effect file for one signal",
                         description="Write NAME.py: an effect whose friction term is linear in one signal "
                                     "(or its magnitude or sign), ready for `diagnose --effect-file`.")
    pn.add_argument("name", metavar="NAME", help="the effect's name (letters, digits, _)")
    pn.add_argument("--from", dest="source", metavar="SIGNAL", required=True,
                    help="the signal, e.g. F_r, |F_r| or sign(F_r) (as diagnose ranks them)")
    pn.add_argument("--out", metavar="FILE", help="the Python file to write (default NAME.py)")
    pn.set_defaults(func=_new)
    p.set_defaults(func=_list)


def _list_args(p, default) -> None:
    p.add_argument("--effect-file", action="append", default=[] if default is False else default,
                   metavar="FILE", help="also load user-defined effects from this Python file (repeatable)")
    p.add_argument("--json", action="store_true", default=default,
                   help="the library as one JSON document on stdout")


def _new(args) -> int:
    from pathlib import Path

    from epsrig.cli import say
    from epsrig.errors import EpsrigError
    from estimator.effects import library

    out = Path(args.out or f"{args.name}.py")
    if out.exists():
        raise EpsrigError(f"effects new: {out} exists (choose another --out)")
    out.write_text(effect_file_text(args.name, args.source))
    library([str(out)])  # it must load
    say(f"wrote {out}: epsrig diagnose LOG... --params PARAMS --effect-file {out}")
    return 0


def _list(args) -> int:
    from epsrig.cli import emit_json, say
    from estimator.effects import library

    lib = library(args.effect_file)
    if args.json:
        emit_json({"effects": [e.describe() for e in lib.values()]})
        return 0
    for e in lib.values():
        say(f"{e.name}  ({e.source})\n  {e.summary}\n  {e.equation}")
        for p in e.params:
            kind = "fixed" if p.fixed else ("linear" if p.linear else "searched")
            say(f"    {p.name:14s} [{p.unit}] typical {p.typical or '-'} ({kind}) {p.doc}")
    return 0
