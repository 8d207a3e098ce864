"""`epsrig effects [--effect-file F.py ...] [--json]`: the library of model effects."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("effects", help="list the model effects that can be added to the friction/plant model",
                       description="List the effect library: built-in physical terms and user-defined ones "
                                   "(--effect-file) with their equation and parameters.")
    p.add_argument("--effect-file", action="append", default=[], metavar="FILE.py",
                   help="also load user-defined effects from this Python file (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=handler)


def handler(args) -> int:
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
