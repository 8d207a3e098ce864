"""`epsrig procedures`: the procedures `epsrig run` knows, with parameters, defaults and units."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("procedures", help="list procedures with their parameters, defaults and units",
                       description="Lists the procedures of `epsrig run`, each with its parameters "
                       "(defaults from config/procedures/<name>.toml, i.e. the paper's values) and units.")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=handler)


def describe() -> list[dict]:
    from epsrig.config import unit_of_field
    from procedures import PROCEDURES, load_params, params_file

    out = []
    for name, cls in PROCEDURES.items():
        p = load_params(name)
        params = []
        for key, f in cls.Params.model_fields.items():
            ann = f.annotation
            params.append({"name": key, "default": getattr(p, key), "unit": unit_of_field(cls.Params, key),
                           "type": getattr(ann, "__name__", str(ann))})
        out.append({"name": name, "title": cls.title, "paper": cls.paper,
                    "file": str(f) if (f := params_file(name)) else None, "params": params})
    return out


def handler(args) -> int:
    from epsrig.cli import emit_json

    doc = describe()
    if args.json:
        emit_json({"procedures": doc})
        return 0
    for d in doc:
        print(f"{d['name']}: {d['title']} (paper: {d['paper']})")
        for p in d["params"]:
            unit = f" {p['unit']}" if p["unit"] and p["unit"] != "1" else ""
            print(f"    {p['name']:<18} = {p['default']!s}{unit}")
    return 0
