"""Each hidden effect of the simulated rig changes the measured friction or signals the way its physics
says. Every test compares a run with the effect on against the same run with it off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.sim.config import SimConfig
from rig.sim.plant import Plant, simulate

DT = 1e-3


def _with(effect: str, **params) -> SimConfig:
    cfg = SimConfig()
    sec = getattr(cfg.effects, effect)
    sec.enabled = True
    for k, v in params.items():
        setattr(sec, k, v)
    return cfg


def _const_speed(cfg, omega_rot, F_pre=0.0, n=2500, t_skip=1.5, seed=0):
    """Preload identification setting: robot at constant speed, EPS compensating the preload.
    Returns (truth, measured, slice of the steady part, torque-balance friction from truth)."""
    pl = cfg.plant
    tr, me = simulate(cfg, np.full(n, -F_pre / pl.i_APA), F_pre, 1, omega_rot * pl.i_pi / pl.i_APA, seed=seed)
    sl = slice(int(t_skip / DT), n)
    T_bal = tr["T_em"] + pl.i_pi / pl.i_APA * tr["T_sen"] - tr["F_r"] / pl.i_APA
    return tr, me, sl, T_bal


def _meas_balance(cfg, me):
    pl = cfg.plant
    return me["T_em"] + pl.i_pi / pl.i_APA * me["T_sen"] - me["F_r"] / pl.i_APA


def test_stribeck_raises_friction_only_at_low_speed():
    """Stribeck (eq. 2b, T_s = T_c + rise): at sliding speeds well above omega_s the friction is the
    eq. (3) level (+ the vanishing exp tail); at low speed the breakaway torque rises by ~rise and the
    falling friction-speed slope against the torsion-bar compliance gives stick-slip, with a higher
    mean friction. Without the effect the same low-speed runs slide steadily."""
    rise, omega_s = 0.06, 2.0
    base, eff = SimConfig(), _with("stribeck", rise=rise, omega_s=omega_s)
    for w in (8.0, 20.0, -8.0, -20.0):
        _, _, sl, T0 = _const_speed(base, w, n=3000, t_skip=2.0)
        _, _, sl, T1 = _const_speed(eff, w, n=3000, t_skip=2.0)
        expect = math.copysign(rise * math.exp(-(w / omega_s) ** 2), w)
        assert np.mean(T1[sl] - T0[sl]) == pytest.approx(expect, abs=1e-6), w
    for w in (1.0, -1.0):
        tr0, _, sl, T0 = _const_speed(base, w, n=4000, t_skip=2.0)
        tr1, _, sl, T1 = _const_speed(eff, w, n=4000, t_skip=2.0)
        s = math.copysign(1.0, w)
        assert s * (np.mean(T1[sl]) - np.mean(T0[sl])) > 0.25 * rise, w          # higher mean friction
        assert np.max(s * T1[:1000]) - np.max(s * T0[:1000]) > 0.4 * rise, w      # higher breakaway
        assert np.std(tr0["omega_rot"][sl]) < 1e-3 * abs(w)                       # steady without
        assert np.std(tr1["omega_rot"][sl]) > 0.3 * abs(w)                        # stick-slip with


def test_position_friction_grows_towards_rack_ends():
    """Constant speed from centre towards the end: the extra friction follows dT_end*(x/x_max)^2."""
    dT = 0.08
    base, eff = SimConfig(), _with("position_friction", dT_end=dT, exponent=2.0)
    n = 3800
    tr0, _, sl, T0 = _const_speed(base, 40.0, n=n, t_skip=0.5)  # 16.7 mm/s: x_r from 0 to ~60 mm
    tr1, _, sl, T1 = _const_speed(eff, 40.0, n=n, t_skip=0.5)
    x = tr1["x_r"][sl]
    assert x.max() > 0.05
    extra = (T1 - T0)[sl]
    model = dT * (np.abs(x) / 0.075) ** 2
    assert np.max(np.abs(extra - model)) < 2e-3
    assert extra[-1] > 20 * abs(extra[0])  # grows with x_r, ~0 at the centre


def test_rotor_angle_ripple_is_periodic_in_phi_rot():
    """At constant speed the torque balance carries -T_rip: a sinusoid of order 6 in phi_rot."""
    amp, order = 0.03, 6
    base, eff = SimConfig(), _with("rotor_angle_ripple", amplitude=amp, order=order, phase=0.4)
    # 20 rad/s: the ripple-driven speed variation (~2 rad/s) stays well below the mean speed, so the
    # rotor never sticks (at a few rad/s cogging makes the motion jerky and friction flips sign)
    tr0, _, sl, T0 = _const_speed(base, 20.0)
    tr, me, sl, T1 = _const_speed(eff, 20.0)
    phi = tr["phi_rot"][sl]
    # remove the inertial part J_1m*domega/dt that the ripple-driven speed variation adds
    J = eff.plant.J_1m()
    acc = np.gradient(tr["omega_rot"], DT) - np.gradient(tr0["omega_rot"], DT)
    d = (T1 - T0 - J * acc)[sl]
    A = np.column_stack([np.sin(order * phi), np.cos(order * phi), np.ones_like(phi)])
    c = np.linalg.lstsq(A, d, rcond=None)[0]
    assert math.hypot(c[0], c[1]) == pytest.approx(amp, rel=0.15)
    assert math.atan2(-c[1], -c[0]) == pytest.approx(0.4, abs=0.15)   # d = -amp*sin(order*phi + 0.4)
    resid = d - A @ c
    assert np.std(resid) < 0.2 * amp
    # measured signals show it too (noise averaged by the fit), and not without the effect
    # measured ECU signals (all through the same 2 ms ECU delay, so phi_rot and torques stay aligned)
    dm = (_meas_balance(eff, me) - J * np.gradient(me["omega_rot"], DT))[sl]
    Am = np.column_stack([np.sin(order * me["phi_rot"][sl]), np.cos(order * me["phi_rot"][sl]),
                          np.ones_like(phi)])
    cm = np.linalg.lstsq(Am, dm, rcond=None)[0]
    assert math.hypot(cm[0], cm[1]) == pytest.approx(amp, rel=0.2)
    c0 = np.linalg.lstsq(A, T0[sl], rcond=None)[0]
    assert math.hypot(c0[0], c0[1]) < 0.05 * amp


def test_signal_delay_delays_one_ecu_signal_only():
    eff = _with("signal_delay", signal="omega_rot", delay=4e-3)
    n = 2000
    t = np.arange(n) * DT
    u = 0.3 * np.sin(2 * np.pi * 2 * t)
    tr, me = simulate(eff, u, 0.0, 0, 0.0, seed=2)

    def best_lag(name):
        errs = [np.std(me[name][20:] - np.roll(tr[name], k)[20:]) for k in range(12)]
        return int(np.argmin(errs))

    base_lag = round(eff.sensors.ecu_filter_delay / DT)
    assert best_lag("omega_rot") == base_lag + 4
    assert best_lag("phi_rot") == base_lag
    assert best_lag("T_em") == base_lag


def test_friction_drift_follows_temperature():
    """Climate-chamber ramp of the ambient with a fast thermal model: the temp signal rises and, with
    friction_drift on, the friction falls as 1 + alpha*(temp - temp_ref); without it, it stays."""
    alpha = -0.01

    def cfg_for(on):
        c = _with("friction_drift", alpha=alpha, temp_ref=25.0) if on else SimConfig()
        c.temperature.ambient_rate = 10.0  # degC/s
        c.temperature.C_th = 20.0
        c.temperature.R_th = 0.02           # tau = 0.4 s: temp follows the ambient
        return c

    tr0, me0, sl, T0 = _const_speed(cfg_for(False), 10.0, F_pre=1000.0, n=3000, t_skip=1.0)
    tr1, me1, sl, T1 = _const_speed(cfg_for(True), 10.0, F_pre=1000.0, n=3000, t_skip=1.0)
    temp = tr1["temp"][sl]
    assert temp[-1] - temp[0] > 15.0
    assert np.all(np.diff(me1["temp"][sl][::100]) >= 0)  # measured temp rises too
    ratio = T1[sl] / T0[sl]
    model = 1 + alpha * (temp - 25.0)
    assert np.max(np.abs(ratio - model)) < 0.01
    assert np.ptp(T0[sl]) < 1e-4  # without the effect the friction does not depend on temp


def test_temperature_rises_with_copper_loss():
    """Thermal model: continuous motor torque heats the gear towards temp_amb + R_th*P_cu."""
    cfg = SimConfig()
    cfg.temperature.C_th = 10.0
    cfg.temperature.R_th = 0.05   # tau = 0.5 s
    cfg.friction.enabled = False
    F = 4.0 * cfg.plant.i_APA      # EPS motor holds 4 Nm against the linear motor: no motion
    tr, _ = simulate(cfg, np.full(3000, 4.0), F, 1, 0.0)
    rise = cfg.temperature.R_th * cfg.temperature.P_cu_ref
    assert tr["temp"][-1] - 25.0 == pytest.approx(rise, rel=0.01)


@pytest.mark.parametrize("F_pre", [0.0, 1500.0, 3000.0])
def test_load_quadratic_grows_with_F_squared(F_pre):
    base, eff = SimConfig(), _with("load_quadratic", dT_ref=0.05, F_ref=3000.0)
    _, _, sl, T0 = _const_speed(base, 10.0, F_pre)
    _, _, sl, T1 = _const_speed(eff, 10.0, F_pre)
    assert np.mean(T1[sl] - T0[sl]) == pytest.approx(0.05 * (F_pre / 3000.0) ** 2, abs=2e-5)


def test_inertia_error_changes_the_acceleration_response():
    """Friction off, wheel released: regressing T_1m on domega_rot/dt gives the TRUE inertia,
    (1 + ratio) * J_1m with the effect, J_1m without."""
    n = 600
    t = np.arange(n) * DT
    u = 0.2 * np.sin(2 * np.pi * 3 * t)
    for on, factor in ((False, 1.0), (True, 1.3)):
        cfg = _with("inertia_error", ratio=0.3) if on else SimConfig()
        cfg.friction.enabled = False
        tr, _ = simulate(cfg, u, 0.0, 0, 0.0)
        acc = np.gradient(tr["omega_rot"], DT)
        J_fit = np.dot(acc[5:-5], tr["T_1m"][5:-5]) / np.dot(acc[5:-5], acc[5:-5])
        assert J_fit == pytest.approx(factor * cfg.plant.J_1m(), rel=0.03), on


def _lash_run(cfg, x_c, n=3000):
    """Robot swings the wheel across x_c, linear motor emulates a tyre spring around x_c on its
    encoder (F_lm = -k (x_t - x_c)), EPS passive. Returns the tie-rod minus rack position offset
    corrected for tie-rod compliance, and the load-cell force."""
    pl = cfg.plant
    p = Plant(cfg, seed=0)
    k = 2e5
    n_pre = 800
    dx, F = np.empty(n), np.empty(n)
    for i in range(n_pre + n):
        tr = p.truth
        F_lm = -k * (tr["x_t"] - x_c)
        if i < n_pre:  # move to x_c first
            w = 125.0 * (x_c - tr["x_r"]) * 5.0
        else:
            w = 125.0 * 0.006 * 2 * np.pi * 1.0 * math.cos(2 * np.pi * 1.0 * (i - n_pre) * DT)
        p.step(DT, 0.0, F_lm, 1, w)
        if i >= n_pre:
            tr = p.truth
            dx[i - n_pre] = tr["x_t"] - tr["phi_rot"] / pl.i_APA - (-tr["F_r"] / pl.c_ti)
            F[i - n_pre] = tr["F_r"]
    return dx, F


def test_backlash_gives_lash_at_centre_only():
    lash = 3e-4
    eff = _with("backlash", lash=lash, x_width=0.02)
    dx_on, F_on = _lash_run(eff, 0.0)
    dx_off, F_off = _lash_run(SimConfig(), 0.0)
    dx_far, F_far = _lash_run(eff, 0.05)
    def gap(dx, F):
        # tie-rod position relative to the rack when pressed one way minus the other (quasi-static)
        return np.mean(dx[500:][F[500:] < -100]) - np.mean(dx[500:][F[500:] > 100])

    # at centre the tie rod crosses the lash when the spring force reverses (lash at |x| < 6 mm is
    # 0.91..1.0 of the centre value)
    assert gap(dx_on, F_on) == pytest.approx(0.96 * lash, rel=0.1)
    # no lash without the effect, (nearly) none away from the centre: lash*exp(-(0.05/0.02)^2)
    assert abs(gap(dx_off, F_off)) < 0.05 * lash
    assert abs(gap(dx_far, F_far)) < 0.05 * lash
    # the sensors see it: measured x_r (linear-motor encoder at the tie rod) against phi_rot/i_APA


def test_torque_offset_shifts_T_sen_and_the_apparent_friction():
    off = 0.15
    base, eff = SimConfig(), _with("torque_offset", offset=off)
    tr0, me0, sl, _ = _const_speed(base, 10.0, seed=4)
    tr1, me1, sl, _ = _const_speed(eff, 10.0, seed=4)
    assert np.array_equal(tr0["T_sen"], tr1["T_sen"])  # sensor-path effect: the physics is unchanged
    assert np.mean(me1["T_sen"][sl] - me0["T_sen"][sl]) == pytest.approx(off, abs=3e-3)
    # the torque balance built from the measured signals is shifted by offset*i_pi/i_APA
    k = eff.plant.i_pi / eff.plant.i_APA
    dT = np.mean(_meas_balance(eff, me1)[sl] - _meas_balance(base, me0)[sl])
    assert dT == pytest.approx(off * k, abs=2e-4)


def test_every_effect_is_off_by_default_and_has_a_test():
    cfg = SimConfig()
    assert cfg.effects.enabled() == []
    names = {n.removeprefix("test_").split("_")[0] for n in globals() if n.startswith("test_")}
    for e in type(cfg.effects).model_fields:
        assert e.split("_")[0] in names, e
