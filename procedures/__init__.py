"""Procedures run by the engine: parameters (validated) + a plan of steps.

`PROCEDURES` maps each name (`epsrig run NAME`) to its class; `get(name)` gives an instance or a
one-line error listing the known names; `load_params(name, overrides)` reads
`procedures/<name>.toml` of the config lookup (`epsrig.config.config_dirs`) and applies `--set`
overrides, validated the same way.
"""

from __future__ import annotations

from pathlib import Path

from epsrig.config import find_config, load_toml, validate
from epsrig.errors import EpsrigError

from .base import Procedure, ProcedureParams
from .centre_reversal import CentreReversal
from .dynamic import FreqResponse, SineSweep, StepForce
from .low_speed_grid import LowSpeedGrid
from .preload_id import PreloadId
from .torque_injection import TorqueInjection

PROCEDURES: dict[str, type[Procedure]] = {
    c.name: c for c in (PreloadId, SineSweep, StepForce, FreqResponse, TorqueInjection, LowSpeedGrid,
                        CentreReversal)
}


def get(name: str) -> Procedure:
    try:
        return PROCEDURES[name]()
    except KeyError:
        raise EpsrigError(f"unknown procedure {name!r} (known: {', '.join(PROCEDURES)})") from None


def params_file(name: str) -> Path | None:
    """The TOML file of procedure `name`'s defaults, the first in the config lookup (None: none)."""
    return find_config(Path("procedures") / f"{name}.toml")


def load_params(name: str, overrides: list[str] | None = None) -> ProcedureParams:
    """Parameters of procedure `name`: its TOML file (when present) plus `--set` overrides."""
    proc = get(name)
    path = params_file(name)
    if path is not None:
        return load_toml(path, proc.Params, overrides)
    from epsrig.config import apply_overrides

    return validate(apply_overrides({}, overrides), proc.Params, f"procedure {name} (with --set)", overrides)


__all__ = ["PROCEDURES", "Procedure", "ProcedureParams", "get", "load_params", "params_file"]
