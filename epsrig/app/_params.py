"""Params files: load and validate one, keep the file's own table beside the model, write one.

A written params file starts from the table of the file it was fitted from (its own keys, not every
default of the schema), so that it stays valid when defaults or optional sections of other parts
change; it is validated by `estimator.params.EpsParams` before it is written, so it is always a
valid `--params` file.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from epsrig.config import read_toml, resolve, validate
from epsrig.errors import EpsrigError
from estimator.params import EpsParams, load_params


@dataclass(frozen=True)
class ParamsFile:
    """Validated EPS params with the provenance of their file: `doc` is the file's own table (None
    for params built in Python), `path` the file they were read from."""

    params: EpsParams
    doc: dict | None = None
    path: Path | None = None

    def table(self) -> dict:
        """A copy of the table a written params file starts from: the file's own keys, else the
        model's explicitly set fields."""
        return copy.deepcopy(self.doc if self.doc is not None else self.params.model_dump(exclude_unset=True))

    def __repr__(self) -> str:
        return f"ParamsFile({str(self.path) if self.path else 'in memory'}, effects={[e.name for e in self.params.effects]})"


def load_params_file(path: str | Path | None = None) -> ParamsFile:
    """The params to start from: the file `path` (a path or a config name) or config/eps.toml."""
    path = resolve(path or "eps")
    return ParamsFile(load_params(path), read_toml(path), path)


def as_params_file(params: ParamsFile | EpsParams | str | Path | None) -> ParamsFile:
    """`params` as a ParamsFile: a file (path or config name; None: config/eps.toml) is read, a model
    is taken as it is."""
    if isinstance(params, ParamsFile):
        return params
    if isinstance(params, EpsParams):
        return ParamsFile(params)
    if params is None or isinstance(params, str | Path):
        return load_params_file(params)
    raise EpsrigError(f"params: a params file, a path or EpsParams, not {type(params).__name__}")


def strip_none(o: Any) -> Any:
    """`o` without the None values TOML cannot hold, arrays as lists."""
    if isinstance(o, dict):
        return {k: strip_none(v) for k, v in o.items() if v is not None}
    if isinstance(o, list):
        return [strip_none(v) for v in o if v is not None]
    if hasattr(o, "tolist"):
        return o.tolist()
    return o


def write_params(path: str | Path, doc: dict) -> Path:
    """Validate `doc` against EpsParams and write it as TOML."""
    doc = strip_none(doc)
    validate(doc, EpsParams, str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(b"# written by `epsrig fit`; a valid --params file (estimator/params.py EpsParams)\n")
        tomli_w.dump(doc, f)
    return path
