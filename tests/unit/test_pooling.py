"""Logs checked before they are pooled (identification/pooling.py): one unit, no faulted run.

Units named at import stop the pool; the LuGre screen leaves out a log without gross sliding; the
Wald test of the static maps is checked for its size on synthetic windows of one unit and for its
power on two. The simulated units and faulted runs: tests/sim/test_pooling_runs.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from epsrig.cli import main
from identification import pooling
from identification.linear_fit import fit_linear
from identification.segments import Window


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_lab_units_named_at_import_stop_the_pool(tmp_path, capsys):
    # a rotor turning 10 rad/s for 0.1 s: 1 rad of travel, gross sliding for the LuGre screen
    rows = "t,T_sen,T_em,omega_rot,phi_rot,F_r\n" + "".join(f"{i * 1e-3!r},0,0,10,{i * 1e-2!r},0\n"
                                                         for i in range(100))
    paths = []
    for unit in ("EPS-0041", "EPS-0042"):
        src = tmp_path / f"{unit}.csv"
        src.write_text(rows)
        code, out, err = run_cli(capsys, "import", src, "--unit", unit)
        assert code == 0, err
        paths.append(out.strip())
    for cmd in (["fit", "friction"], ["fit", "lugre", "--params", "eps"], ["compare", "--params", "eps"],
                ["diagnose", "--params", "eps"]):
        code, out, err = run_cli(capsys, *cmd, *paths)
        assert code == 2 and err == (f"epsrig: error: {paths[1]}: another unit than {paths[0]}: metadata unit = "
                                     "'EPS-0042' there 'EPS-0041' (--force pools them anyway)\n"), cmd


def test_lugre_leaves_out_a_log_without_gross_sliding():
    from estimator.params import load_params

    params = load_params("eps")
    z_ss = max(params.friction.k0_pos, params.friction.k0_neg) / params.lugre.sigma0
    rng = np.random.default_rng(1)
    t = np.arange(20000) * 1e-3
    noise = 0.05 * z_ss * rng.standard_normal(t.size)  # the resolver's 1.5e-3 rad step is 0.05 z_ss
    presliding = z_ss * np.sin(2 * np.pi * t) + noise  # 2 z_ss peak to peak: bristles, no sliding
    assert pooling._longest_travel(presliding, z_ss) < pooling.SLIDING_DISPLACEMENTS * z_ss
    sliding = 4.0 * z_ss * np.sin(2 * np.pi * t) + noise  # 8 z_ss per half period
    assert pooling._longest_travel(sliding, z_ss) == pytest.approx(8 * z_ss, rel=0.15)
    ramp = np.linspace(0, 30 * z_ss, t.size) + noise  # one long run, noise does not split it
    assert pooling._longest_travel(ramp, z_ss) == pytest.approx(30 * z_ss, rel=0.05)


# ---------------------------------------------------------------------------------------------------
# the Wald test on synthetic windows of eq. (3)
TRUTH = {"pos": (0.056, 4.2e-4, 5.0e-5), "neg": (0.126, 6.7e-5, 4.3e-5)}
SPEEDS, LOADS = (2.0, 5.0, 12.0, 30.0), (0.0, 1000.0, 2000.0, 3000.0)


def _windows(rng, log: str, dk0: float = 0.0, se: float = 2e-4, tau: float = 1e-4) -> list[Window]:
    """One log's windows: the eq. (3) truth (k0 + dk0) plus within-window (se) and between-window
    (tau) errors, the error model `linear_fit` assumes."""
    out = []
    for d, sign in (("pos", 1.0), ("neg", -1.0)):
        k0, kw, kr = TRUTH[d]
        for w in SPEEDS:
            for F in LOADS:
                T_fs = k0 + dk0 + kw * w + kr * F + se * rng.standard_normal() + tau * rng.standard_normal()
                out.append(Window(0.0, 1.0, 0, 1000, sign * w, F, sign * T_fs, se * 10, se, 1000, "signals",
                                  log=log))
    return out


def test_wald_test_size_on_one_unit_and_power_on_two():
    rng = np.random.default_rng(2024)
    n = 300
    rejected = sum(bool(pooling.static_agreement(_windows(rng, "a") + _windows(rng, "b"), ["a", "b"]).disagreeing)
                   for _ in range(n))
    # one unit: the rejection rate is at most the level, within the binomial 99.9 % band of n draws
    assert rejected <= stats.binom.ppf(0.999, n, pooling.LEVEL), rejected
    # three logs of one unit and one of another with k0 higher by 10 window errors: that one is named
    for _ in range(20):
        ws = _windows(rng, "a") + _windows(rng, "b") + _windows(rng, "c") + _windows(rng, "x", dk0=2.2e-3)
        ag = pooling.static_agreement(ws, ["a", "b", "c", "x"])
        assert ag.disagreeing == "x", ag.logs
        assert "x: its static friction map disagrees with the other logs'" in ag.message


def test_a_log_that_cannot_be_fitted_alone_is_untested_not_a_stop():
    rng = np.random.default_rng(3)
    few = [w for w in _windows(rng, "b") if abs(w.omega) == 5.0]  # one speed per direction: no own fit
    ag = pooling.static_agreement(_windows(rng, "a") + few, ["a", "b"])
    assert ag.disagreeing is None and ag.logs[0]["tested"] is False and "two speeds" in ag.logs[0]["why"]


def test_logs_of_other_speed_ranges_are_compared_where_both_measured():
    rng = np.random.default_rng(11)

    def unit(log, speeds, dk0=0.0):
        out = []
        for d, sign in (("pos", 1.0), ("neg", -1.0)):
            k0, kw, kr = TRUTH[d]
            for v in speeds:
                for F in LOADS:
                    T = k0 + dk0 + kw * v + kr * F + 0.05 * np.exp(-(v / 1.1) ** 2) + 2.2e-4 * rng.standard_normal()
                    out.append(Window(0.0, 1.0, 0, 1000, sign * v, F, sign * T, 2e-3, 2e-4, 1000, "signals", log=log))
        return out

    preload, grid = (2.0, 5.0, 12.0, 30.0), (0.3, 0.6, 1.0, 2.0, 5.0)
    ws = unit("preload", preload) + unit("lowspeed", grid)
    # over the whole ranges the straight line of each log differs (the rise is in one of them only) ...
    a, b = [w for w in ws if w.log == "preload"], [w for w in ws if w.log == "lowspeed"]
    assert pooling._wald(fit_linear(b).pos, fit_linear(a).pos)[2] < pooling.LEVEL / 10
    # ... where both measured (2 and 5 rad/s) one unit agrees, and another unit is still named
    assert pooling.static_agreement(ws, ["preload", "lowspeed"]).disagreeing is None
    other = unit("preload", preload) + unit("other", grid, dk0=3e-3)
    assert pooling.static_agreement(other, ["preload", "other"]).disagreeing == "other"


def test_the_rig_of_the_suggested_runs_is_the_one_that_recorded_the_logs():
    sim = {"rig_config": {"kind": "sim"}, "rig_transport": "protocol"}
    direct = {"rig_config": {"kind": "sim"}, "rig_transport": "direct"}
    assert pooling.recording_rig([sim, sim]) == "sim" and pooling.recording_rig([direct]) == "sim-direct"
    assert pooling.recording_rig([sim, {"source": "import"}]) is None  # an imported log does not say
    assert pooling.recording_rig([sim, direct]) is None
