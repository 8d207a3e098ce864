"""Where effects come from: the built-in library and user effect files (`--effect-file FILE.py`, or
`[[effects]] file = "..."` in a params file), and the (effect, values) pairs a params file records.

A user file defines `Effect` instances: module attribute `EFFECT`, `EFFECTS` (a list), or any
module-level `Effect` (docs/how-to/add-an-effect.md). An error in it stops with one line naming
the file and line.
"""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

from epsrig.errors import EpsrigError

from .builtin import BUILTIN
from .core import Effect, Experiment, user_code_error

_FILE_CACHE: dict[str, list[Effect]] = {}


def load_effect_file(path: str | Path) -> list[Effect]:
    """Import a user-defined effect file and return the `Effect` objects it defines."""
    p = Path(path).expanduser().resolve()
    key = str(p)
    if key in _FILE_CACHE:
        return _FILE_CACHE[key]
    if not p.is_file():
        raise EpsrigError(f"effect file {path}: no such file")
    name = "epsrig_user_effect_" + hashlib.sha1(key.encode()).hexdigest()[:10]
    spec = importlib.util.spec_from_file_location(name, p)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    except (Exception, SystemExit) as e:  # noqa: BLE001 - user code: one line naming the file and line
        raise user_code_error(e, p) from e
    found: list[Effect] = []
    if isinstance(getattr(mod, "EFFECT", None), Effect):
        found.append(mod.EFFECT)
    for e in getattr(mod, "EFFECTS", []) or []:
        if isinstance(e, Effect) and e not in found:
            found.append(e)
    for v in vars(mod).values():
        if isinstance(v, Effect) and v not in found:
            found.append(v)
    if not found:
        raise EpsrigError(f"effect file {path}: defines no estimator.effects.Effect (set EFFECT = Effect(...))")
    for e in found:
        _check_effect(e, path)
        e.source = str(p)
    _FILE_CACHE[key] = found
    return found


def _check_effect(e: Effect, path) -> None:
    if not e.name or not e.name.replace("_", "").isalnum():
        raise EpsrigError(f"effect file {path}: effect name {e.name!r} must be letters, digits and _")
    if not e.has_model:
        raise EpsrigError(f"effect file {path}: effect {e.name!r} needs columns_fn or term_fn")
    if e.experiment is not None and not isinstance(e.experiment, Experiment):
        raise EpsrigError(f"effect file {path}: effect {e.name!r}: experiment must be an "
                          f"estimator.effects.Experiment (got {type(e.experiment).__name__})")
    if not e.has_columns:
        for p in e.params:  # an effect without columns (a term_fn) is fitted non-linearly in all its params
            if not p.fixed:
                p.linear = False


def library(effect_files: list[str | Path] | tuple = ()) -> dict[str, Effect]:
    """All effects by name: built-ins, then user files (a user effect may not reuse a built-in name)."""
    lib = {e.name: e for e in BUILTIN}
    for f in effect_files or ():
        for e in load_effect_file(f):
            if e.name in lib and lib[e.name].source == "built-in":
                raise EpsrigError(f"effect file {f}: {e.name!r} is a built-in effect name; choose another")
            lib[e.name] = e
    return lib


def get_effect(name: str, effect_files=(), file: str | None = None) -> Effect:
    lib = library(list(effect_files) + ([file] if file else []))
    if name not in lib:
        raise EpsrigError(f"unknown effect {name!r} (known: {', '.join(sorted(lib))}; see `epsrig effects`)")
    return lib[name]


def entries_of(params) -> list[tuple[Effect, dict[str, float]]]:
    """The (effect, parameter values) pairs recorded in `params.effects` ([[effects]] entries)."""
    out = []
    for ent in params.effects:
        eff = get_effect(ent.name, file=ent.file)
        vals = {**eff.defaults(), **{k: float(v) for k, v in ent.params.items()}}
        unknown = set(ent.params) - {p.name for p in eff.params}
        if unknown:
            raise EpsrigError(f"[[effects]] {ent.name}: unknown parameter(s) {', '.join(sorted(unknown))}")
        out.append((eff, vals))
    return out
