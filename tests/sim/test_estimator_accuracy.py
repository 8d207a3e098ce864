"""Accuracy of the rack-force estimator on the simulated rig: procedure logs from the
session fixtures of tests/conftest.py (no hidden effect, default noise), read with LogReader, and one
error-injection run on the simulated plant (rig/sim/plant.py).

Measured figures (printed with -s) are quoted in docs/explanation/estimator.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epsrig.log import LogReader
from estimator import estimate_log_arrays
from estimator.params import EpsParams

SIG = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r"]
F_AMP = 750.0


def rms(x) -> float:
    return float(np.sqrt(np.nanmean(np.asarray(x) ** 2)))


def settings(**kw) -> EpsParams:
    p = EpsParams()
    for k, v in kw.items():
        setattr(p.estimator, k, v)
    return p


def measure_window(r: LogReader, t: np.ndarray) -> np.ndarray:
    """Samples inside the procedure's measure steps (a step lasts until the next step event)."""
    ev = [e for e in r.events if e["kind"] == "step"]
    m = np.zeros(t.size, bool)
    for i, e in enumerate(ev):
        if e["params"].get("phase") == "measure":
            t1 = ev[i + 1]["t"] if i + 1 < len(ev) else t[-1] + 1
            m |= (t >= e["t"]) & (t < t1)
    return m


@pytest.fixture(scope="module")
def sweep(sine_sweep_log):
    r = LogReader(sine_sweep_log)
    s = r.signals(SIG)
    return s, measure_window(r, s["t"])


def test_sine_sweep_accuracy_with_and_without_fc(sweep):
    """750 N, 0-4 Hz sweep at the DEFAULT settings: RMS error with FC <= 3 % of 750 N (the acceptance figure),
    >= 3x larger without FC, causal / RTS smoother <= 1.5.

    Tolerances are the estimator's acceptance figures themselves, not loosened: measured 14.2 N (1.9 %),
    x20, 1.38 on this log (docs/explanation/estimator.md); 14.0 N with another seed and 14.1 N on the
    30-s default sweep, so the 22.5 N bound fails only on a real regression (e.g. the undebounced
    eq. (4) limiter without standstill_dwell: 31.4 N)."""
    s, m = sweep
    assert m.sum() > 1000
    fc = estimate_log_arrays(EpsParams(), s, fc=True, smoother=True)
    no = estimate_log_arrays(EpsParams(), s, fc=False)
    e_fc = rms(fc["F_r_hat"][m] - s["F_r"][m])
    e_no = rms(no["F_r_hat"][m] - s["F_r"][m])
    e_sm = rms(fc["F_r_smooth"][m] - s["F_r"][m])
    print(f"\nsine-sweep: rms with FC {e_fc:.1f} N ({100 * e_fc / F_AMP:.2f} % of 750 N), without "
          f"{e_no:.1f} N (x{e_no / e_fc:.1f}), smoother {e_sm:.1f} N, causal/smoother {e_fc / e_sm:.2f}")
    assert e_fc <= 0.03 * F_AMP
    assert e_no >= 3.0 * e_fc
    assert e_fc / e_sm <= 1.5


def test_sine_sweep_undebounced_limiter_is_worse(sweep):
    """Why `standstill_dwell` exists: eq. (4) as printed (limiter at once, also in the first stick
    phase of the sweep, where the load changes while the rack sticks) cuts real friction; the
    debounced default is clearly better on the same log."""
    s, m = sweep
    e_def = rms(estimate_log_arrays(EpsParams(), s)["F_r_hat"][m] - s["F_r"][m])
    e_raw = rms(estimate_log_arrays(settings(standstill_dwell=0.0, standstill_freeze=False), s)["F_r_hat"][m] - s["F_r"][m])
    print(f"\nsine-sweep: default {e_def:.1f} N, limiter without dwell {e_raw:.1f} N")
    assert e_raw > 1.3 * e_def


def test_sine_sweep_online_log_matches_offline(sine_sweep_log):
    """The engine ran Estimator.step() online; re-running offline on the logged signals gives the
    same F_r_hat (same kernel; the online run saw the same samples)."""
    r = LogReader(sine_sweep_log)
    s = r.signals(SIG)
    online = r.signals(["F_r_hat", "T_f_hat"], topic="/estimator")
    off = estimate_log_arrays(EpsParams(), s)
    # align the two channels on their time stamps
    idx = np.searchsorted(s["t"], online["t"])
    ok = (idx < s["t"].size) & np.isfinite(online["F_r_hat"])
    ok[ok] &= np.abs(s["t"][idx[ok]] - online["t"][ok]) < 1e-9
    assert ok.sum() > 0.9 * online["t"].size
    d = online["F_r_hat"][ok] - off["F_r_hat"][idx[ok]]
    assert np.percentile(np.abs(d), 90) < 1.0


@pytest.fixture(scope="module")
def long_step(sim_log):
    path = sim_log("step", levels=[1000.0, 0.0, -1000.0, 0.0], t_hold=6.5, t_pre=0.5, t_post=0.5, rig="sim-direct")
    r = LogReader(path)
    s = r.signals(SIG)
    holds = [e["t"] for e in r.events if e["kind"] == "step" and e["params"].get("phase") == "hold"]
    levels = [e["params"].get("F_level") for e in r.events
              if e["kind"] == "step" and e["params"].get("phase") == "hold"]
    return s, holds, levels


def drift_per_hold(F, t, holds, t0=1.5, T=5.0):
    """|mean of the last 0.5 s - mean of the first 0.5 s| of a 5-s window in each standstill hold."""
    out = []
    for h in holds:
        a = h + t0
        f0 = np.mean(F[(t >= a) & (t < a + 0.5)])
        f1 = np.mean(F[(t >= a + T - 0.5) & (t < a + T)])
        out.append(abs(float(f1 - f0)))
    return np.array(out)


def test_step_standstill_drift_fig12(long_step):
    """Paper Fig. 12 at the DEFAULT settings: with the dead zone and the (debounced) limiter of eq. (4)
    F_r_hat drifts <= 5 N over 5 s at standstill (every hold, loaded or not); without them
    (dead_zone = 0, SP_A = 0) it drifts visibly (speed noise and creep integrated by the bristle state).

    5 N is the acceptance figure (measured 0.6-0.7 N per hold). "Visibly" = the worst hold drifts more
    than 5x the 5-N bound (measured ~150 N). The mean standstill error bound (40 N) is ~4x the worst
    measured offset (-8.9..10.8 N, two seeds): the bristle state frozen at the stop keeps the offset of
    the last sliding state (Fig. 12 shows that too); it guards against a frozen wrong branch (~160 N)."""
    s, holds, levels = long_step
    t = s["t"]
    none = settings(dead_zone=0.0, SP_A=0.0)
    default = estimate_log_arrays(EpsParams(), s)["F_r_hat"]
    d_def = drift_per_hold(default, t, holds)
    d_no = drift_per_hold(estimate_log_arrays(none, s)["F_r_hat"], t, holds)
    e_def = [float(np.mean(default[(t > h + 1.5) & (t < h + 6.5)] - s["F_r"][(t > h + 1.5) & (t < h + 6.5)]))
             for h in holds]
    d_meas = drift_per_hold(s["F_r"], t, holds)
    paper = estimate_log_arrays(settings(friction_speed="measured", dead_zone=0.5, creep_play=0.0,
                                         standstill_dwell=0.0, standstill_freeze=False), s)["F_r_hat"]
    d_paper = drift_per_hold(paper, t, holds)
    print(f"\nstep levels {levels}: drift over 5 s per hold (N): default (DZ + debounced limiter) "
          f"{np.round(d_def, 1)} with mean error {np.round(e_def, 1)}; without DZ + limiter "
          f"{np.round(d_no, 1)}; paper eq. (4) configuration {np.round(d_paper, 1)}; load cell "
          f"{np.round(d_meas, 1)}")
    assert np.all(d_meas < 2.0)                       # the load really is constant in the windows
    assert np.all(d_def <= 5.0)                       # settles at standstill, loaded and unloaded
    assert np.max(d_no) > 5 * 5.0                     # visibly drifting without them
    assert np.all(np.abs(e_def) < 40.0)               # small standstill offset


def test_error_injection_adaptation_converges_on_plant():
    """Fig. 13 on the simulated plant: k0+/- started 50 % off converge to within 10 % of the plant's
    friction offsets on a run meeting the conditions (LM at zero force, wheel free, rack moved slowly
    around the centre by a PI speed loop on the EPS motor)."""
    from rig.sim.config import SimConfig
    from rig.sim.plant import simulate

    cfg = SimConfig()
    n, dt = 16000, 1e-3
    # PI speed loop on the measured rotor speed: +-4 rad/s square profile, 0.4 Hz, rack within +-2 mm
    from rig.sim.plant import Plant

    pl = Plant(cfg, seed=3)
    meas = {k: np.empty(n) for k in ("T_sen", "T_em", "omega_rot", "phi_rot")}
    integ = 0.0
    m = pl.measure()
    for k in range(n):
        w_ref = 4.0 * math.copysign(1.0, math.sin(2 * math.pi * 0.4 * k * dt))
        e = w_ref - m["omega_rot"]
        integ += e * dt
        pl.step(dt, 0.01 * e + 0.3 * integ, 0.0, 0, 0.0)
        m = pl.measure()
        for key in meas:
            meas[key][k] = m[key]
    assert np.max(np.abs(meas["phi_rot"])) / 2400 < 0.005
    del simulate
    from estimator.adaptation import error_injection_run

    bad = EpsParams()
    bad.friction.k0_pos, bad.friction.k0_neg = 1.5 * cfg.friction.k0_pos, 0.5 * cfg.friction.k0_neg
    res = error_injection_run(bad, meas)
    kp, kn = res["k0_pos"], res["k0_neg"]
    print(f"\nerror injection: k0_pos {0.084:.4f} -> {kp:.4f} (true {cfg.friction.k0_pos}), k0_neg "
          f"{0.0629:.4f} -> {kn:.4f} (true {cfg.friction.k0_neg}); active {res['active_fraction']:.2f}")
    assert res["active_fraction"] > 0.2
    assert kp == pytest.approx(cfg.friction.k0_pos, rel=0.10)
    assert kn == pytest.approx(cfg.friction.k0_neg, rel=0.10)
