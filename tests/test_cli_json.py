"""The CLI's one JSON encoder: NaN/inf print as null, everywhere a command prints JSON."""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from epsrig.cli import emit_json, main


def test_emit_json_non_finite_become_null(capsys):
    emit_json({"a": math.nan, "b": [np.float64(math.inf), -math.inf, 1.5], "c": np.array([np.nan, 2.0]),
               "d": {"e": np.float32(np.nan)}, 3: "int key"})
    doc = json.loads(capsys.readouterr().out)
    assert doc == {"a": None, "b": [None, None, 1.5], "c": [None, 2.0], "d": {"e": None}, "3": "int key"}


def test_run_json_after_a_completed_run(tmp_path, capsys, monkeypatch):
    """A completed run without fault has t_fault = NaN: --json must still print a document, exit 0."""
    monkeypatch.setattr(sys, "argv", ["epsrig"])
    code = main(["run", "step", "--no-live", "--json", "--out", str(tmp_path), "--set", "levels=[500, 0]",
                 "--set", "t_hold=0.3", "--set", "t_pre=0.2", "--set", "t_post=0.2"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    doc = json.loads(cap.out)
    assert doc["code"] == 0 and doc["t_fault"] is None
