"""`epsrig investigate --rig sim --quick --yes` with a hidden Stribeck rise: the standard pair cannot
see it, the loop proposes and runs the low-speed grid, names `stribeck` after it, and the refit with
it models the fresh sweep better than eq. (3) alone refitted on the same logs."""

from __future__ import annotations

import pytest

from epsrig.cli import main


@pytest.mark.slow
@pytest.mark.timeout(1200)   # seven simulated runs and three diagnoses: a guard, not a speed target
def test_investigate_finds_a_hidden_stribeck_rise(tmp_path, capsys):
    out = tmp_path / "inv"
    code = main(["investigate", "--rig", "sim-direct", "--quick", "--yes", "--out", str(out), "--seed", "0",
                 "--max-experiments", "2", "--set", "rig.sim.effects.stribeck.enabled=true"])
    assert code == 0
    err = capsys.readouterr().err
    # the standard pair: stribeck not named, and not excited (no steady sliding at low speed)
    pair = err.split("== epsrig diagnose (all logs")[0]
    assert "verdict: none" in pair
    assert "unexcited: stribeck" in pair
    # the low-speed grid was proposed and run, then stribeck named
    assert "== epsrig run low-speed-grid" in err
    assert "named: stribeck" in err
    logs = sorted(p.name for p in out.glob("*.mcap"))
    assert any("low-speed-grid" in n for n in logs), logs
    page = (out / "report.html").read_text()
    assert "Chain of evidence" in page and "Before / after" in page and "low-speed-grid" in page
    # the fitted rise is the simulator's (0.06 Nm, omega_s 2 rad/s) within 10 %
    import tomllib

    fixed = tomllib.loads((out / "fixed.toml").read_text())
    st = next(e for e in fixed["effects"] if e["name"] == "stribeck")["params"]
    assert abs(st["omega_s"] - 2.0) < 0.2 and abs(st["dTs_pos"] - 0.06) < 0.006, st
    # validation on the fresh sweep (the table printed by the command): the named effect improves the
    # friction model against the standard pair's params, and the rack-force estimate against eq. (3)
    # alone refitted on the same logs
    rows = {ln.split(" rack force")[0].strip(): ln for ln in err.splitlines() if "on the fresh sweep" in ln}

    def fig(label, what):
        ln = rows[label]
        return float(ln.split(what)[1].split()[0])

    assert fig("after", "friction RMSE") < fig("before", "friction RMSE")
    assert fig("after", "RMS") < fig("all logs, eq. 3", "RMS")
