"""Configuration machinery: TOML files validated at load time, one-line errors, `--set` overrides.

Every config section is a pydantic model derived from `Section` (unknown keys are errors). Numbers
that carry a physical unit are declared with `Q("unit", ...)`: the file may give a plain number (SI
assumed) or a string with a unit, e.g. ``"75 mm"`` or ``"2 deg/s"``, which is converted to SI; a
string in a unit of another dimension is an error naming the key and the accepted units.

    class Limits(Section):
        x_r_soft: Q("m", gt=0, le=0.075) = 0.07

    cfg = load_toml(path, Limits, overrides=["x_r_soft=60 mm"])
"""

from __future__ import annotations

import importlib.resources
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from epsrig.errors import EpsrigError

#: The package whose data is the config shipped with epsrig: the repository's top-level config/
#: folder, mapped into the wheel as epsrig/_config (setup.py), so an installed epsrig has its defaults.
DEFAULT_CONFIG_PACKAGE = "epsrig._config"

_config_option: Path | None = None  # `--config DIR` of the command line


def set_config_option(folder: str | Path | None) -> None:
    """`--config DIR`: the first folder of the lookup (None: no such option)."""
    global _config_option
    _config_option = Path(folder) if folder is not None else None


def default_config_dir() -> Path:
    """The config shipped with epsrig (package data; a source checkout's config/ when editable)."""
    root = importlib.resources.files(DEFAULT_CONFIG_PACKAGE)
    if not isinstance(root, Path):  # a zipped install: the DBC/EDS readers need files on disk
        raise EpsrigError(f"{DEFAULT_CONFIG_PACKAGE}: the default config is not a folder on disk ({root})")
    return root


def config_dirs() -> list[Path]:
    """Where config files are looked up, file by file, first match wins: `--config DIR`,
    $EPSRIG_CONFIG_DIR, ./config of the working directory, the config shipped with epsrig. A folder
    named by the option or the variable must exist: a mistyped one must not fall through to the
    defaults unnoticed."""
    dirs: list[Path] = []
    env = os.environ.get("EPSRIG_CONFIG_DIR")
    for what, d in (("--config", _config_option), ("EPSRIG_CONFIG_DIR", Path(env) if env else None)):
        if d is not None:
            if not d.is_dir():
                raise EpsrigError(f"{what} {d}: no such folder")
            dirs.append(d.absolute())
    dirs += [Path.cwd() / "config", default_config_dir()]
    out: list[Path] = []
    for d in dirs:  # the working directory may be the checkout whose config/ is the default
        if not any(_same(d, o) for o in out):
            out.append(d)
    return out


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def find_config(name: str | Path) -> Path | None:
    """The file `name` ('eps.toml', 'procedures/step.toml') of the first folder of `config_dirs()`
    that has it, or None."""
    for d in config_dirs():
        if (d / name).is_file():
            return d / name
    return None


def config_path(name: str | Path, what: str = "") -> Path:
    """`find_config(name)`, or an error naming `what` asked for it and every folder looked in."""
    p = find_config(name)
    if p is None:
        raise EpsrigError(f"{what + ': ' if what else ''}config file {name} not found (looked in "
                          f"{', '.join(str(d) for d in config_dirs())})")
    return p


def logs_dir() -> Path:
    """Default output folder for run logs: $EPSRIG_LOGS_DIR, else ./logs of the working directory
    (never the installed package or a source checkout that is not the working directory)."""
    env = os.environ.get("EPSRIG_LOGS_DIR")
    return Path(env).absolute() if env else Path.cwd() / "logs"


# ---------------------------------------------------------------------------------------------------
# Units: for each SI unit used in configs, the unit strings accepted and their factor to SI.
_DEG = math.pi / 180.0
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3},
    "rad": {"rad": 1.0, "deg": _DEG, "mrad": 1e-3},
    "rad/s": {"rad/s": 1.0, "deg/s": _DEG, "rpm": 2 * math.pi / 60},
    "rad/s^2": {"rad/s^2": 1.0, "deg/s^2": _DEG},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0},
    "Hz": {"Hz": 1.0, "kHz": 1e3},
    "N": {"N": 1.0, "kN": 1e3},
    "N/s": {"N/s": 1.0, "kN/s": 1e3},
    "N/m": {"N/m": 1.0, "N/mm": 1e3, "kN/m": 1e3},
    "Ns/m": {"Ns/m": 1.0, "N s/m": 1.0},
    "Nm": {"Nm": 1.0, "mNm": 1e-3, "N m": 1.0},
    "Nm/s": {"Nm/s": 1.0},
    "Nm/rad": {"Nm/rad": 1.0, "N m/rad": 1.0},
    "Nms/rad": {"Nms/rad": 1.0, "Nm s/rad": 1.0, "N m s/rad": 1.0},
    "Nm/N": {"Nm/N": 1.0},
    "rad/m": {"rad/m": 1.0},
    "kg": {"kg": 1.0, "g": 1e-3},
    "kg m^2": {"kg m^2": 1.0, "kgm^2": 1.0, "kg*m^2": 1.0, "g cm^2": 1e-7},
    "degC": {"degC": 1.0, "C": 1.0},
    "1/degC": {"1/degC": 1.0, "1/K": 1.0},
    "N^2/s": {"N^2/s": 1.0},
    "N^2/s^3": {"N^2/s^3": 1.0, "kN^2/s^3": 1e6},
    "W": {"W": 1.0, "kW": 1e3},
    "K/W": {"K/W": 1.0, "degC/W": 1.0},
    "J/K": {"J/K": 1.0, "kJ/K": 1e3},
    "degC/s": {"degC/s": 1.0, "K/s": 1.0, "degC/min": 1.0 / 60.0},
    "bit/s": {"bit/s": 1.0, "kbit/s": 1e3, "Mbit/s": 1e6},
    "1": {"1": 1.0, "%": 0.01},
}

_QTY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def parse_quantity(value: Any, unit: str) -> Any:
    """Number, or 'number unit' string, to a float in SI `unit`. Other types pass through to pydantic."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number in {unit}, got a boolean")
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str):
        m = _QTY.match(value)
        if not m:
            raise ValueError(f"expected a number in {unit} or a string like '1.5 {unit}', got {value!r}")
        number, u = float(m.group(1)), m.group(2) or unit
        table = UNITS.get(unit, {unit: 1.0})
        if u not in table:
            raise ValueError(f"unit {u!r} is not a unit of {unit} (accepted: {', '.join(table)})")
        return number * table[u]
    return value


def Q(unit: str, **field_kwargs: Any) -> Any:
    """A float field in SI `unit`, accepting 'number unit' strings; keyword args are pydantic Field()."""
    if unit not in UNITS:
        raise KeyError(f"unit {unit!r} is not in epsrig.config.UNITS")
    return Annotated[
        float,
        BeforeValidator(lambda v, _u=unit: parse_quantity(v, _u)),
        Field(json_schema_extra={"unit": unit}, **field_kwargs),
    ]


def unit_of_field(model: type[BaseModel], name: str) -> str:
    """The SI unit declared for a field with Q(), or '' for a unit-less field."""
    f = model.model_fields[name]
    extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
    for meta in f.metadata:
        if getattr(meta, "json_schema_extra", None):
            extra = meta.json_schema_extra
    return str(extra.get("unit", ""))


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, assignment is validated too."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


M = TypeVar("M", bound=BaseModel)


# ---------------------------------------------------------------------------------------------------
def _format_error(source: str, err: ValidationError, overrides: list[str] | None = None,
                  set_prefix: str = "") -> str:
    """One line naming the key; a key the user gave with `--set` is blamed on `--set KEY` (with the
    prefix that routed it here, e.g. 'rig.'), not on the file it was applied to."""
    e = err.errors()[0]
    key = ".".join(str(p) for p in e["loc"]) or "(top level)"
    kind = e["type"]
    given = next((k for k in (".".join(parse_override(o)[0]) for o in overrides or [])
                  if key == k or key.startswith(k + ".")), None)
    more = f" [+{err.error_count() - 1} more]" if err.error_count() > 1 else ""
    if kind == "extra_forbidden":
        if given is not None:
            return f"--set {set_prefix}{key}: unknown key (not a key of {source.removesuffix(' (with --set)')})"
        return f"{source}: unknown key '{key}'"
    if kind == "missing":
        return f"{source}: missing required key '{key}'"
    msg = e["msg"].removeprefix("Value error, ")
    got = e.get("input")
    # the unit validators already say what they got: say it once
    got_s = "" if isinstance(got, dict | list) or f"got {got!r}" in msg else f" (got {got!r})"
    if given is not None:
        return f"--set {set_prefix}{key}: {msg}{got_s}{more}"
    return f"{source}: key '{key}': {msg}{got_s}{more}"


def validate(data: dict, model: type[M], source: str, overrides: list[str] | None = None,
             set_prefix: str = "") -> M:
    """Validate a dict against a model; a failure raises EpsrigError with one line naming the key
    (`overrides`: the `--set` items applied to `data`, so that their errors name `--set`)."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise EpsrigError(_format_error(source, err, overrides, set_prefix)) from None


def read_toml(path: Path | str) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise EpsrigError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise EpsrigError(f"{path}: not valid TOML: {e}") from None


def parse_override(item: str) -> tuple[list[str], Any]:
    """'a.b=value' → (['a', 'b'], value); value is read as a TOML value, else kept as a string."""
    if "=" not in item:
        raise EpsrigError(f"--set {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    key, raw = key.strip(), raw.strip()
    if not key or any(not p for p in key.split(".")):
        raise EpsrigError(f"--set {item!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str] | None) -> dict:
    """Return a copy of `data` with each 'dotted.key=value' applied (validated later with the file)."""
    out = _deepcopy(data)
    for item in overrides or []:
        path, value = parse_override(item)
        node = out
        for p in path[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise EpsrigError(f"--set {item!r}: '{p}' is a value, not a section")
            node = nxt
        node[path[-1]] = value
    return out


def _deepcopy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def load_toml(path: Path | str, model: type[M], overrides: list[str] | None = None, set_prefix: str = "") -> M:
    """Read a TOML file, apply `--set` overrides, validate against `model` (one-line errors; an
    error in an override names `--set {set_prefix}KEY`)."""
    data = apply_overrides(read_toml(path), overrides)
    source = str(path) + (" (with --set)" if overrides else "")
    return validate(data, model, source, overrides, set_prefix)


def resolve(name_or_path: str | Path, suffix: str = ".toml", subdir: str = "") -> Path:
    """A config name ('sim', 'eps': <name>.toml or rig.<name>.toml of the config lookup,
    `config_dirs()`) or a path to a file: the file that is meant, or a clear error. A path (a folder
    part or a suffix) is never looked up in the config folders, so that a mistyped path is not
    silently replaced by a config file."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.exists():
        raise EpsrigError(f"{name_or_path}: is a folder, not a file")
    if p.suffix or len(p.parts) > 1:
        raise EpsrigError(f"{name_or_path}: file not found")
    names = [f"{p.name}{suffix}", f"rig.{p.name}{suffix}"]
    dirs = [d / subdir if subdir else d for d in config_dirs()]
    for d in dirs:  # folder by folder: a lab's own rig.sim.toml wins over the shipped one
        for cand in names:
            if (d / cand).is_file():
                return d / cand
    raise EpsrigError(f"{name_or_path}: no such file ({' or '.join(names)}; looked in "
                      f"{', '.join(str(d) for d in dirs)})")
