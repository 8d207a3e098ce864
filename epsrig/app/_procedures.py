"""The procedures `epsrig run` knows, with their parameters, defaults and units."""

from __future__ import annotations

from epsrig.config import unit_of_field
from procedures import PROCEDURES, load_params, params_file


def describe_procedures() -> list[dict]:
    """Each procedure of `epsrig run`: name, title, paper section, its defaults file and parameters
    (name, default, unit, type)."""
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
