"""`epsrig effects [list] [--effect-file FILE ...] [--json]`: the library of model effects;
`epsrig effects new NAME --from SIGNAL [--out FILE]`: a user effect file for one signal."""

from __future__ import annotations

import argparse

from epsrig import app
from epsrig.console import emit_json, say


def add_parser(sub) -> None:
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
    out = app.new_effect_file(args.name, args.source, args.out)
    say(f"wrote {out}: epsrig diagnose LOG... --params PARAMS --effect-file {out}")
    return 0


def _list(args) -> int:
    effects = app.effect_library(args.effect_file)
    if args.json:
        emit_json({"effects": [e.describe() for e in effects]})
    else:
        for e in effects:
            for line in app.effect_lines(e):
                say(line)
    return 0
