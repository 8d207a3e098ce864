"""Friction identification against the simulated plant itself (rig/sim/plant.py) driven with
the preload-id profile: the physics and sensor models of the simulated rig without the CAN/driver
stack, so that the 10-seed confidence-interval study costs about a second per seed.

The profile is the default `preload-id` grid (procedures/preload_id.py: 5 preloads x 5 speeds x 2
repetitions x both directions, 1 s preload ramps, 0.2 s accel, 0.3 s settle, 0.8 s measure, 0.2 s
brake; open loop, so the settle step is fixed rather than waiting for the speed as the procedure
does: after reversals at 2 and 5 rad/s under load the measure window still holds the breakaway): the EPS motor compensates the preload (T_em demand = F_preload / i_APA), the linear motor
holds it (F_lm = -F_preload), the steering robot holds omega_sw = omega_rot * i_pi / i_APA. Truth is
the simulator's own config (`[sim.friction]` of config/rig.sim.toml via rig.sim.config).
"""

from __future__ import annotations

import numpy as np
import pytest

import rig.sim.plant as rig_sim
from estimator.params import Mechanics
from identification.linear_fit import PARAM_NAMES, fit_linear
from identification.segments import windows_from_events, windows_from_signals
from rig.sim.config import load_sim_config

FS = 1000.0
DEFAULT_GRID = dict(preloads=(0.0, 750.0, 1500.0, 2250.0, 3000.0), speeds=(2.0, 5.0, 10.0, 20.0, 40.0),
                    reps=2)


def preload_profile(preloads, speeds, reps, i_APA=2400.0, i_pi=125.0, t_ramp=1.0, t_acc=0.2, t_set=0.3,
                    t_meas=0.8, t_brk=0.2):
    """Plant inputs (T_em demand, F_lm, omega_sw_cmd per 1 kHz tick) and Interface-5 events."""
    F_parts, W_parts, ev = [], [], []
    t = 0.0

    def add(n, Fv, Wv):
        nonlocal t
        F_parts.append(np.broadcast_to(np.asarray(Fv, float), (n,)))
        W_parts.append(np.broadcast_to(np.asarray(Wv, float), (n,)))
        t += n / FS

    F_prev = 0.0
    for Fp in preloads:
        n = int(t_ramp * FS)
        ev.append({"t": t, "kind": "step", "detail": f"preload {Fp}", "params": {"phase": "ramp"}})
        add(n, F_prev + (Fp - F_prev) * (0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n))), 0.0)
        for w in speeds:
            for rep in range(1, reps + 1):
                for sgn in (1.0, -1.0):
                    w_sw = sgn * w * i_pi / i_APA
                    p = {"omega_rot_target": sgn * w, "F_preload": Fp, "rep": rep}
                    for phase, dur in (("ramp", t_acc), ("settle", t_set), ("measure", t_meas),
                                       ("brake", t_brk)):
                        n = int(round(dur * FS))
                        x = np.arange(n) / n
                        prof = {"ramp": w_sw * (0.5 - 0.5 * np.cos(np.pi * x)),
                                "brake": w_sw * (0.5 + 0.5 * np.cos(np.pi * x))}.get(phase, w_sw)
                        ev.append({"t": t, "kind": "step", "detail": phase,
                                   "params": {"phase": "ramp" if phase == "brake" else phase, **p}})
                        add(n, Fp, prof)
        F_prev = Fp
    F = np.concatenate(F_parts)
    return F / i_APA, -F, np.concatenate(W_parts), ev


@pytest.fixture(scope="module")
def cfg():
    return load_sim_config()


@pytest.fixture(scope="module")
def profile():
    return preload_profile(**DEFAULT_GRID)


def run_plant(cfg, profile, seed):
    T_dem, F_lm, w_sw, ev = profile
    _, me = rig_sim.simulate(cfg, T_dem, F_lm, 1, w_sw, seed=seed)
    sig = {k: me[k] for k in ("t", "T_sen", "T_em", "omega_rot", "F_r", "x_r")}
    return sig, ev


def truth_of(cfg) -> dict[str, float]:
    return {k: float(getattr(cfg.friction, k)) for k in PARAM_NAMES}


def test_plant_preload_accuracy_and_ci_coverage_10_seeds(cfg, profile):
    """k0/kr within 5 %, kw within 30 %, each truth inside its 95 % CI in >= 9 of 10 seeds."""
    truth = truth_of(cfg)
    hits = dict.fromkeys(truth, 0)
    for seed in range(10):
        sig, ev = run_plant(cfg, profile, seed)
        ws = windows_from_events(sig, ev, Mechanics())
        assert len(ws.windows) >= 60, ws.rejected
        fit = fit_linear(ws.windows)
        for k, v in truth.items():
            tol = 0.30 if k.startswith("kw") else 0.05
            assert abs(fit.params[k] / v - 1) <= tol, (seed, k, fit.params[k], v)
            lo, hi = fit.ci95[k]
            hits[k] += lo <= v <= hi
    assert all(h >= 9 for h in hits.values()), hits


def check_agreement(f_sg, f_ev, rel=0.02):
    """Signal-only fit against event fit: every parameter inside the event fit's 95 % interval, and
    the fitted friction level over the measured grid within 2 % everywhere. The two routes trim
    differently (the signals' windows span whole periods of the speed's modulation, the events'
    follow the procedure's steps) but share most samples, so their difference is a fraction of the
    sampling noise either has; kw_neg is the sensitive one (the smallest term: 0.27 % of the friction
    at 40 rad/s, 95 % CI about +-5 %)."""
    ci = f_ev.ci95
    for k in PARAM_NAMES:
        lo, hi = ci[k]
        assert lo <= f_sg.params[k] <= hi, (k, f_sg.params[k], lo, hi)
    om = np.concatenate([f_ev.pos.X[:, 1], -f_ev.neg.X[:, 1]])
    F = np.concatenate([f_ev.pos.X[:, 2], f_ev.neg.X[:, 2]])
    assert np.allclose(f_sg.predict(om, F), f_ev.predict(om, F), rtol=rel)


def test_plant_signal_windows_agree_with_event_windows(cfg, profile):
    """Segments found from the signals alone give the event fit (`check_agreement`), from about as
    many windows: each level the procedure measured is found again, give or take the windows the
    events reject after reversals at 2 and 5 rad/s (fixed open-loop schedule: the breakaway falls
    inside the measure step) and the signals keep."""
    sig, ev = run_plant(cfg, profile, 11)
    ev_ws = windows_from_events(sig, ev, Mechanics())
    sg_ws = windows_from_signals(sig, Mechanics())
    n_ev, n_sg = len(ev_ws.windows), len(sg_ws.windows)
    assert 0.85 * n_ev <= n_sg <= 1.15 * n_ev, (n_sg, n_ev, sg_ws.rejected, ev_ws.rejected)
    check_agreement(fit_linear(sg_ws.windows), fit_linear(ev_ws.windows))


def test_plant_low_speed_breakaway_windows_are_rejected(cfg):
    """At 2 rad/s under 3000 N the rotor is still breaking away from the reversal during the
    measure window (torsion-bar wind-up through the presliding range): such windows are rejected,
    not averaged into the map."""
    prof = preload_profile(preloads=(3000.0,), speeds=(2.0, 10.0), reps=1)
    sig, ev = run_plant(cfg, prof, 0)
    ws = windows_from_events(sig, ev, Mechanics())
    assert all(abs(w.omega - w.omega_target) < 0.1 * abs(w.omega_target) + 0.05 for w in ws.windows)
    assert sum(ws.rejected.values()) >= 1


# ---------------------------------------------------------------------------------------------------
# dynamic procedures, closed loop on the plant (the control laws of procedures/dynamic.py)
def run_closed_loop(cfg, excitation, T_total, seed=0, mode="sine-sweep", k=80000.0, d=8000.0):
    """Step the plant at 1 kHz with the spring-damper of the procedure closed on the *measured* x_r
    and omega_rot: sine-sweep = EPS override as spring-damper + LM force profile; freq-response =
    LM as spring-damper + EPS torque profile. Steering wheel free. Returns measured signals."""
    pl = rig_sim.Plant(cfg, seed=seed)
    names = ("t", "T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw")
    rows = np.empty((int(T_total * FS), len(names)))
    m = pl.measure()
    for i in range(rows.shape[0]):
        u = excitation(i / FS)
        F_sd = -(k * m["x_r"] + d * m["omega_rot"] / 2400.0)
        if mode == "sine-sweep":
            pl.step(1e-3, F_sd / 2400.0, -u, 0, 0.0)
        else:
            pl.step(1e-3, u, F_sd, 0, 0.0)
        m = pl.measure()
        rows[i] = [m[n] for n in names]
    return {n: rows[:, j] for j, n in enumerate(names)}


def chirp(f1, T_sweep, amp, t_pre=0.5, t_fade=0.5, ramp=False):
    def u(t):
        ts = t - t_pre
        if not 0.0 <= ts <= T_sweep:
            return 0.0
        env = min(1.0, ts / t_fade, (T_sweep - ts) / t_fade) * (ts / T_sweep if ramp else 1.0)
        return amp * env * np.sin(np.pi * f1 / T_sweep * ts * ts)
    return u


def test_plant_sine_sweep_lugre_fit(cfg):
    """sine-sweep (750 N, 0-4 Hz, 8 s): sigma0 within 25 %, sigma1_0 within 50 % of the simulator."""
    from estimator.params import EpsParams
    from identification.lugre_fit import fit_lugre, prepare

    sig = run_closed_loop(cfg, chirp(4.0, 8.0, 750.0), 9.0)
    start = EpsParams()
    start.lugre.sigma0, start.lugre.sigma1_0, start.lugre.omega_sigma1 = 2.0, 0.03, 1.5
    fit = fit_lugre([prepare(sig, Mechanics(), t_range=(0.5, 8.5))], start)
    fr = cfg.friction
    assert abs(fit.params["sigma0"] / fr.sigma0 - 1) <= 0.25, fit.params
    assert abs(fit.params["sigma1_0"] / fr.sigma1_0 - 1) <= 0.5, fit.params
    lo, hi = fit.ci95["sigma0"]
    assert lo <= fr.sigma0 <= hi, (lo, fr.sigma0, hi, fit.params["sigma0"])
    assert fit.rmse < 0.6 * fit.rmse_start


def test_plant_freq_response_inertia(cfg):
    """freq-response (0-4 Nm ramp, 0-8 Hz, 10 s): J_1m within 10 % of the plant's eq. (1b) value;
    the 2-mass model follows the measured response closer than the condensed 1-mass one."""
    from identification.frf import analyse

    sig = run_closed_loop(cfg, chirp(8.0, 10.0, 4.0, ramp=True), 11.0, mode="freq-response", k=1e5,
                          d=6000.0)
    res = analyse(sig, Mechanics(), t_range=(0.5, 10.5))
    J_true = cfg.plant.J_1m()
    assert abs(res.J_1m / J_true - 1) <= 0.10, res.J_1m
    assert res.column is not None and abs(res.column["J_sw"] / cfg.plant.J_sw - 1) < 0.1
    assert res.model_error("2-mass") < 0.05
    assert res.model_error("2-mass") < res.model_error("1-mass")
