"""`fit frf` on a too-short sweep of the simulated rig: refused with one line naming the log, the bin
count and a longer sweep (the refusals on synthetic records: tests/unit/test_frf_refusal.py)."""

from __future__ import annotations

from epsrig.cli import main


def test_short_sim_sweep_refused_with_one_line(sim_log, capsys):
    """0-8 Hz in 10 s: a fit would give J_1m at 2x the plant's (2.7e-4 against 1.32e-4) with a +-20 %
    interval, so it is refused (the default 40 s sweep: test_ident_sim.test_fit_frf_inertia)."""
    path = sim_log("freq-response", rig="sim-direct", T_sweep=10.0, t_pre=0.5, t_post=0.5)
    code = main(["fit", "frf", str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and "coherent bins" in err and "T_sweep" in err, err
