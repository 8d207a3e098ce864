"""`epsrig run --json` prints one document with the exit code, also for a completed run, whose
t_fault is NaN (null in JSON)."""

from __future__ import annotations

import json
import sys

from epsrig.cli import main


def test_run_json_after_a_completed_run(tmp_path, capsys, monkeypatch):
    """A completed run without fault has t_fault = NaN: --json must still print a document, exit 0."""
    monkeypatch.setattr(sys, "argv", ["epsrig"])
    code = main(["run", "step", "--no-live", "--json", "--out", str(tmp_path), "--set", "levels=[500, 0]",
                 "--set", "t_hold=0.3", "--set", "t_pre=0.2", "--set", "t_post=0.2"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    doc = json.loads(cap.out)
    assert doc["code"] == 0 and doc["t_fault"] is None
