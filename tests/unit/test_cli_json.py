"""The CLI's one JSON encoder: NaN/inf print as null, everywhere a command prints JSON."""

from __future__ import annotations

import json
import math

import numpy as np

from epsrig.cli import emit_json


def test_emit_json_non_finite_become_null(capsys):
    emit_json({"a": math.nan, "b": [np.float64(math.inf), -math.inf, 1.5], "c": np.array([np.nan, 2.0]),
               "d": {"e": np.float32(np.nan)}, 3: "int key"})
    doc = json.loads(capsys.readouterr().out)
    assert doc == {"a": None, "b": [None, None, 1.5], "c": [None, 2.0], "d": {"e": None}, "3": "int key"}

