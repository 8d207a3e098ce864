"""`epsrig demo` end to end: every step of the story runs on the simulated rig, and the diagnosis
names the effect that was hidden (the demo's exit code says whether it did)."""

from __future__ import annotations

import pytest

from epsrig.cli import main


@pytest.mark.slow
def test_demo_runs_and_names_the_hidden_effect(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path), "--seed", "3", "--effect", "torque_offset", "--no-live"])
    err = capsys.readouterr().err
    assert "the hidden effect was: torque_offset; investigate named: " in err, err[-2000:]
    assert "(right)" in err, err[-2000:]
    assert code == 0
    for f in ("1-preload-id.mcap", "2-sine-sweep.mcap", "9-fresh-sine-sweep.mcap", "base.toml", "fixed.toml",
              "report.html"):
        assert (tmp_path / f).is_file(), f
