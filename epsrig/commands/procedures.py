"""`epsrig procedures`: the procedures `epsrig run` knows, with parameters, defaults and units."""

from __future__ import annotations

from epsrig import app
from epsrig.console import emit_json


def add_parser(sub) -> None:
    p = sub.add_parser("procedures", help="list procedures with their parameters, defaults and units",
                       description="Lists the procedures of `epsrig run`, each with its parameters "
                       "(defaults from config/procedures/<name>.toml, i.e. the paper's values) and units.")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=handler)


def handler(args) -> int:
    doc = app.describe_procedures()
    if args.json:
        emit_json({"procedures": doc})
        return 0
    for d in doc:
        print(f"{d['name']}: {d['title']} (paper: {d['paper']})")
        for p in d["params"]:
            unit = f" {p['unit']}" if p["unit"] and p["unit"] != "1" else ""
            print(f"    {p['name']:<18} = {p['default']!s}{unit}")
    return 0
