"""Plain JSON values of anything the project prints or stores as JSON: the one place that decides
how NaN, numpy values, paths and config models look in JSON (the CLI's `--json` and the log's
metadata and event payloads both go through it). JSON has no NaN: non-finite floats become null."""

from __future__ import annotations

import math
import os
from typing import Any


def json_values(o: Any) -> Any:
    """`o` as plain JSON values: NaN/inf become None, numpy scalars and arrays Python numbers and
    lists, paths strings, pydantic models their dicts, sets sorted lists."""
    if isinstance(o, float):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k if isinstance(k, str) else str(k): json_values(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [json_values(v) for v in o]
    if isinstance(o, set | frozenset):
        return json_values(sorted(o))
    if hasattr(o, "tolist"):
        return json_values(o.tolist())
    if hasattr(o, "__fspath__"):
        return os.fspath(o)
    if hasattr(o, "model_dump"):
        return json_values(o.model_dump())
    return o
