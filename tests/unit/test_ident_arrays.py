"""Identification algorithms on synthetic arrays (no rig, no log file): segments, eq. (3) fit with
confidence intervals, the 2Q static map."""

from __future__ import annotations

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from estimator.params import Mechanics
from identification.linear_fit import fit_linear, wls_random_effect
from identification.measured import measured_friction
from identification.segments import find_windows, windows_from_signals
from identification.static_map import build_static_map, cluster_levels

TRUTH = dict(k0_pos=0.056, k0_neg=0.1258, kw_pos=4.195e-4, kw_neg=6.658e-5, kr_pos=4.993e-5,
             kr_neg=4.345e-5)
MECH = Mechanics()


def T_fs(omega, F, p=TRUTH):
    pos = p["k0_pos"] + p["kw_pos"] * np.abs(omega) + p["kr_pos"] * np.abs(F)
    neg = p["k0_neg"] + p["kw_neg"] * np.abs(omega) + p["kr_neg"] * np.abs(F)
    return np.where(omega >= 0, pos, neg)


def synth_preload_log(seed=0, speeds=(2.0, 10.0, 40.0), loads=(0.0, 1000.0, 2000.0, 3000.0), reps=2,
                      fs=1000.0, t_meas=1.0, t_ramp=0.4, noise=0.02, tau_win=0.0005, x_r=None):
    """Signals + events shaped like a preload-id run: ramp to (omega, F), settle, measure, per grid
    point and repetition. Torque noise is low-pass filtered (ECU filter); each window also carries a
    window-level offset (tau_win) so that repetitions differ."""
    rng = np.random.default_rng(seed)
    segs = []
    for rep in range(reps):
        for F in loads:
            for om in speeds:
                for sgn in (1, -1):
                    segs.append((sgn * om, F, rep))
    t_list, om_list, F_list, off_list, events = [], [], [], [], []
    t_now, om_prev, F_prev = 0.0, 0.0, 0.0
    for om, F, rep in segs:
        n_r = int(t_ramp * fs)
        s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n_r, endpoint=False))
        events.append({"t": t_now, "kind": "step", "detail": "ramp", "params": {"phase": "ramp"}})
        t_list.append(t_now + np.arange(n_r) / fs)
        om_list.append(om_prev + (om - om_prev) * s)
        F_list.append(F_prev + (F - F_prev) * s)
        off_list.append(np.zeros(n_r))
        t_now += n_r / fs
        n_m = int(t_meas * fs)
        events.append({"t": t_now, "kind": "step", "detail": f"measure {om} {F}",
                       "params": {"phase": "measure", "omega_rot_target": om, "F_preload": F, "rep": rep}})
        t_list.append(t_now + np.arange(n_m) / fs)
        om_list.append(np.full(n_m, om))
        F_list.append(np.full(n_m, F))
        off_list.append(np.full(n_m, rng.normal(0, tau_win)))
        t_now += n_m / fs
        om_prev, F_prev = om, F
    t = np.concatenate(t_list)
    om_true = np.concatenate(om_list)
    F = np.concatenate(F_list)
    off = np.concatenate(off_list)
    dom = np.gradient(om_true, t)
    T_f = np.sign(om_true) * T_fs(om_true, F) + off
    T_em = F / MECH.i_APA
    T_sen = (T_f + MECH.J_1m * dom) * MECH.i_APA / MECH.i_pi
    # filtered sensor noise
    from scipy.signal import lfilter

    a = np.exp(-2 * np.pi * 30 / fs)
    n_sen = lfilter([1 - a], [1, -a], rng.normal(0, noise * 8, t.size))
    n_om = lfilter([1 - a], [1, -a], rng.normal(0, 0.05 * 8, t.size))
    sig = {"t": t, "T_sen": T_sen + n_sen, "T_em": T_em + rng.normal(0, 0.002, t.size),
           "omega_rot": om_true + n_om, "F_r": F + rng.normal(0, 3.0, t.size)}
    if x_r is not None:
        sig["x_r"] = x_r(t)
    return sig, events


def test_friction_torque_balance_exact_without_noise():
    t = np.arange(0, 1, 1e-3)
    om = 5 * np.sin(2 * np.pi * t)
    T_f = 0.1 * np.sign(om)
    F = 500 * np.cos(t)
    dom = 5 * 2 * np.pi * np.cos(2 * np.pi * t)  # the exact derivative
    T_em = 0.3 * np.ones_like(t)
    T_sen = (T_f + F / MECH.i_APA + MECH.J_1m * dom - T_em) * MECH.i_APA / MECH.i_pi
    sig = {"t": t, "T_sen": T_sen, "T_em": T_em, "omega_rot": om, "F_r": F}
    est = measured_friction(sig, MECH)
    assert np.allclose(est[5:-5], T_f[5:-5], atol=1e-6)


def test_event_windows_and_fit_recover_truth():
    sig, events = synth_preload_log(seed=1)
    ws = find_windows(sig, events, MECH)
    assert ws.source == "events"
    assert len(ws.windows) == 48 and not ws.rejected
    w = ws.windows[0]
    # 1 s measure step minus the 0.05 s trims, clipped to the settled stretch (the synthetic ramp runs
    # straight into the measure step: `settle` = 0.2 s after the rolling test reports steady)
    assert w.omega_target == pytest.approx(2.0) and 650 < w.count < 900
    assert abs(w.omega - 2.0) < 0.05
    fit = fit_linear(ws.windows)
    for k, v in TRUTH.items():
        lo, hi = fit.ci95[k]
        tol = 0.05 if k[:2] in ("k0", "kr") else 0.3
        assert abs(fit.params[k] - v) <= tol * v, (k, fit.params[k], v)
        assert lo <= v <= hi, (k, lo, v, hi)  # the interval covers the truth (coverage: below)
    assert fit.pos.tau > 0 and fit.pos.chi2_red == pytest.approx(1.0, rel=1e-6)


def test_signal_windows_match_event_windows():
    sig, events = synth_preload_log(seed=2)
    ev = find_windows(sig, events, MECH)
    sg = find_windows(sig, [], MECH)
    assert sg.source == "signals"
    assert len(sg.windows) == len(ev.windows)
    f_ev, f_sg = fit_linear(ev.windows), fit_linear(sg.windows)
    for k in TRUTH:
        if k[:2] in ("k0", "kr"):
            assert f_sg.params[k] == pytest.approx(f_ev.params[k], rel=0.02)


def test_windows_rejected_near_end_stop_and_at_standstill():
    # rack at the end stop for t > 20 s
    sig, events = synth_preload_log(seed=3, x_r=lambda t: np.where(t > 20, 0.0749, 0.0))
    ws = find_windows(sig, events, MECH)
    assert ws.rejected["rack near end stop"] > 0
    assert all(w.t1 <= 20.05 for w in ws.windows)
    sig2, ev2 = synth_preload_log(seed=3, speeds=(0.01,), loads=(0.0, 1000.0), reps=1)
    ws2 = find_windows(sig2, ev2, MECH)
    assert not ws2.windows and ws2.rejected["standstill"] == 4
    assert not windows_from_signals(sig2, MECH).windows


def test_window_cut_at_fault():
    sig, events = synth_preload_log(seed=4, reps=1)
    t_fault = events[3]["t"] + 0.5  # inside the second measure window
    events = events + [{"t": t_fault, "kind": "fault", "detail": "x", "params": {}}]
    ws = find_windows(sig, events, MECH)
    w2 = [w for w in ws.windows if w.t0 < t_fault < w.t1 + 0.1]
    assert all(w.t1 < t_fault for w in w2)


def test_too_few_windows_is_one_line_error():
    sig, events = synth_preload_log(seed=5, speeds=(5.0,), loads=(0.0,), reps=1)
    ws = find_windows(sig, events, MECH)
    with pytest.raises(EpsrigError, match=r"too few measuring windows.*found 1 positive, 1 negative"):
        fit_linear(ws.windows)


def test_windows_at_one_speed_are_refused():
    """k0 and kw |omega| are one column when every window runs at one speed: no fit, one line."""
    sig, events = synth_preload_log(seed=5, speeds=(20.0,), loads=(0.0, 1000.0, 2000.0, 3000.0), reps=2)
    ws = find_windows(sig, events, MECH)
    with pytest.raises(EpsrigError, match=r"two speeds at least.*all near 20 rad/s"):
        fit_linear(ws.windows)


def test_missing_signal_is_error():
    sig, events = synth_preload_log(seed=5, speeds=(5.0,), loads=(0.0,), reps=1)
    del sig["T_sen"]
    with pytest.raises(EpsrigError, match="T_sen"):
        find_windows(sig, events, MECH)


def test_ci_coverage_on_synthetic_data():
    """The 95 % interval covers the truth in about 95 % of repeated experiments, and is not wider
    than the scatter of the estimates.

    Coverage >= 0.85 of 120 (20 experiments x 6 parameters): at a true 0.95, fewer than 102 hits
    has a probability below 1e-5 (binomial). Coverage alone cannot see an interval that is too
    wide (it then covers 100 %), so the squared standardised errors z^2 = ((estimate - truth) /
    (half-width / 1.96))^2 must average about 1 (measured 0.85; 116 hits): an interval twice too
    wide gives ~0.25, one twice too narrow ~4. The band [0.5, 1.6] is about 3 standard errors of a
    mean of 120 chi^2(1) values (sd 0.13), widened for the correlation within one experiment."""
    hits, total, z2 = 0, 0, []
    for seed in range(20):
        sig, events = synth_preload_log(seed=100 + seed, reps=2, t_meas=0.6)
        fit = fit_linear(find_windows(sig, events, MECH).windows)
        for k, v in TRUTH.items():
            lo, hi = fit.ci95[k]
            hits += lo <= v <= hi
            total += 1
            z2.append(((fit.params[k] - v) / ((hi - lo) / 2 / 1.96)) ** 2)
    assert hits / total >= 0.85, hits / total
    assert 0.5 <= float(np.mean(z2)) <= 1.6, float(np.mean(z2))


def test_wls_random_effect_reduces_to_ols_scale():
    rng = np.random.default_rng(0)
    X = np.column_stack([np.ones(50), rng.uniform(0, 1, 50)])
    y = X @ [1.0, 2.0] + rng.normal(0, 0.1, 50)
    beta, cov, tau, chi2, dof = wls_random_effect(X, y, np.full(50, 1e-6))
    b_ols, res, *_ = np.linalg.lstsq(X, y, rcond=None)
    s2 = res[0] / 48
    assert np.allclose(beta, b_ols, rtol=1e-6)
    assert np.allclose(cov, s2 * np.linalg.inv(X.T @ X), rtol=1e-3)
    assert tau == pytest.approx(0.1, rel=0.3) and dof == 48


def test_static_map_from_targets_and_clusters():
    sig, events = synth_preload_log(seed=6)
    ws = find_windows(sig, events, MECH).windows
    fit = fit_linear(ws)
    m = build_static_map(ws, fit)
    assert list(m.omega) == [2.0, 10.0, 40.0] and list(m.F) == [0.0, 1000.0, 2000.0, 3000.0]
    assert m.count["pos"].min() > 1200  # two reps of ~0.65 s (1 s steps, trimmed and settled)
    truth = T_fs(np.array([[o] * 4 for o in m.omega]), np.array([list(m.F)] * 3))
    assert np.allclose(m.T["pos"], truth, atol=0.006)
    # from the signals alone (no targets): clustering gives the same grid shape
    ws2 = find_windows(sig, [], MECH).windows
    m2 = build_static_map(ws2, fit)
    assert m2.T["neg"].shape == (3, 4)
    assert np.allclose(m2.omega, m.omega, rtol=0.05)
    d = m2.to_params()
    from estimator.params import FrictionMap

    FrictionMap.model_validate(d)


def test_static_map_fills_missing_cells_from_fit():
    sig, events = synth_preload_log(seed=7, speeds=(2.0, 10.0), loads=(0.0, 2000.0), reps=2)
    ws = find_windows(sig, events, MECH).windows
    ws = [w for w in ws if not (w.direction > 0 and w.F_target == 2000.0 and w.omega_target == 10.0)]
    fit = fit_linear(ws)
    m = build_static_map(ws, fit)
    assert not m.measured["pos"][1, 1] and m.count["pos"][1, 1] == 0
    assert m.T["pos"][1, 1] == pytest.approx(float(fit.predict(10.0, 2000.0)))


def test_cluster_levels():
    c = cluster_levels([1.0, 1.02, 0.99, 5.0, 5.1, 20.0], 0.05, 0.1)
    assert len(c) == 3 and c[0] == pytest.approx(1.0033, rel=1e-3)


# ---------------------------------------------------------------------------------------------------
def _sweep_signals(seed=0, T=12.0, fs=1000.0, sigma0=4.5, sigma1_0=0.075, omega_sigma1=0.75):
    """Rotor speed of a sine sweep, rack force, and torques that make eq. (1d) hold with the LuGre
    friction of the simulator's kernel (rig/sim/lugre.py: the truth does not come from the
    estimator's kernel that fit_lugre fits with), plus sensor noise."""
    from estimator.params import EpsParams
    from rig.sim.config import FrictionSection
    from rig.sim.lugre import lugre_run

    rng = np.random.default_rng(seed)
    t = np.arange(0, T, 1 / fs)
    f_inst = 0.2 + (3.0 - 0.2) * t / T
    ph = 2 * np.pi * np.cumsum(f_inst) / fs
    phi = 3.0 * np.sin(ph)
    om = np.gradient(phi, t)
    F = 600 * np.sin(ph + 0.3)
    p = EpsParams()
    truth = FrictionSection(sigma0=sigma0, sigma1_0=sigma1_0, omega_sigma1=omega_sigma1)
    T_f, _ = lugre_run(om, F, 1 / fs, truth)
    T_em = -F / MECH.i_APA * 0.5
    dom = np.gradient(om, t)
    T_sen = (T_f + F / MECH.i_APA + MECH.J_1m * dom - T_em) * MECH.i_APA / MECH.i_pi
    sig = {"t": t, "T_sen": T_sen + rng.normal(0, 0.01, t.size), "T_em": T_em + rng.normal(0, 0.003, t.size),
           "omega_rot": om + rng.normal(0, 0.1, t.size), "F_r": F + rng.normal(0, 2.0, t.size)}
    return sig, p


def test_lugre_fit_recovers_parameters_from_arrays():
    from identification.lugre_fit import fit_lugre, prepare

    sig, p = _sweep_signals()
    start = p.model_copy(deep=True)
    start.lugre.sigma0, start.lugre.sigma1_0, start.lugre.omega_sigma1 = 2.0, 0.02, 2.0
    fit = fit_lugre([prepare(sig, MECH)], start)
    assert fit.params["sigma0"] == pytest.approx(4.5, rel=0.15)
    assert fit.params["sigma1_0"] == pytest.approx(0.075, rel=0.5)
    assert fit.rmse < fit.rmse_start
    lo, hi = fit.ci95["sigma0"]
    assert lo <= p.lugre.sigma0 <= hi, (lo, p.lugre.sigma0, hi)


@pytest.fixture(scope="module")
def linear_1mass_frf():
    """A linear 1-mass plant with a spring-damper load, excited by a torque chirp, and its FRF fit."""
    from scipy.signal import chirp

    from identification.frf import analyse

    fs = 1000.0
    t = np.arange(0, 40, 1 / fs)
    rng = np.random.default_rng(0)
    T_em = 1.0 * chirp(t, 0.1, t[-1], 8.0)
    J, b, k_lm, d_lm = MECH.J_1m, 2e-3, 1e5, 6000.0
    i = MECH.i_APA
    x = np.zeros(2)  # phi, omega
    phi = np.zeros_like(t)
    om = np.zeros_like(t)
    F = np.zeros_like(t)
    dt = 1 / fs
    for n in range(t.size):  # semi-implicit Euler, 10 sub-steps
        for _ in range(10):
            Fr = k_lm * x[0] / i + d_lm * x[1] / i
            acc = (T_em[n] - Fr / i - b * x[1]) / J
            x[1] += acc * dt / 10
            x[0] += x[1] * dt / 10
        phi[n], om[n], F[n] = x[0], x[1], k_lm * x[0] / i + d_lm * x[1] / i
    sig = {"t": t, "T_em": T_em + rng.normal(0, 0.003, t.size), "T_sen": rng.normal(0, 0.01, t.size),
           "omega_rot": om + rng.normal(0, 0.1, t.size), "F_r": F + rng.normal(0, 2.0, t.size),
           "x_r": phi / i, "phi_rot": phi}
    return analyse(sig, MECH), J, k_lm


def test_frf_recovers_inertia_of_linear_1mass_plant(linear_1mass_frf):
    """J_1m and k_lm within 5 % of the plant's."""
    res, J, k_lm = linear_1mass_frf
    assert res.J_1m == pytest.approx(J, rel=0.05)
    assert res.k_lm == pytest.approx(k_lm, rel=0.05)
    assert res.model_error("1-mass") < 0.1


@pytest.mark.xfail(strict=True, reason="the FRF's J_1m interval is +-0.02 % (noise only) while the fit is "
                   "1.3 % low on this plant, also without noise: a model/discretisation bias the interval "
                   "does not include")
def test_frf_inertia_interval_covers_the_truth(linear_1mass_frf):
    """The 95 % interval of J_1m covers the plant's J_1m (not only the estimate itself)."""
    res, J, _ = linear_1mass_frf
    assert res.ci95_J[0] <= J <= res.ci95_J[1], (res.ci95_J, J)
