"""The off-form truths of the simulated rig (`[sim.offform]`, rig/sim/offform*.py): each does what its
physics says, in the shape that is not the effect library's. Truth from closed-form physics (steady
sliding, filter theory, the Dahl loop), never from the estimator or the library."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from rig.sim.config import SimConfig, load_sim_config
from rig.sim.offform_config import OFFFORM_NAMES
from rig.sim.plant import Plant, simulate
from rig.sim.sensors import MEAS_NAMES, N_MEAS, sensor_run

DT = 1e-3


def _cfg(name: str | None = None, temperature: dict | None = None, **params) -> SimConfig:
    """SimConfig with the off-form truth `name` on (its parameters overridden by `params`)."""
    data: dict = {"offform": {name: {"enabled": True, **params}}} if name else {}
    if temperature:
        data["temperature"] = temperature
    return SimConfig.model_validate(data)


def _sliding(cfg, omega_rot, F_pre=0.0, n=3000, t_skip=2.0):
    """Robot at constant speed, EPS holding the preload: (truth, steady slice, the friction from the
    true torque balance of eq. 1d without the inertia term)."""
    pl = cfg.plant
    tr, _ = simulate(cfg, np.full(n, -F_pre / pl.i_APA), F_pre, 1, omega_rot * pl.i_pi / pl.i_APA)
    return tr, slice(int(t_skip / DT), n), tr["T_em"] + pl.i_pi / pl.i_APA * tr["T_sen"] - tr["F_r"] / pl.i_APA


def _extra(cfg, omega_rot, F_pre=0.0, n=3000, t_skip=2.0, inertia=False):
    """What the truth adds to the balance against the plain plant on the same run; `inertia`: less
    the J_1m domega the truth's own speed variation adds (rigid chain). Returns (truth, slice, extra)."""
    tr0, sl, T0 = _sliding(_cfg(), omega_rot, F_pre, n, t_skip)
    tr, sl, T1 = _sliding(cfg, omega_rot, F_pre, n, t_skip)
    d = T1 - T0
    if inertia:
        d = d - cfg.plant.J_1m() * (np.gradient(tr["omega_rot"], DT) - np.gradient(tr0["omega_rot"], DT))
    return tr, sl, d


def _amplitude(arg, d):
    """Least-squares (sin, cos) amplitude of d at the phase arg (with a constant)."""
    A = np.column_stack([np.sin(arg), np.cos(arg), np.ones_like(arg)])
    c = np.linalg.lstsq(A, d, rcond=None)[0]
    return math.hypot(c[0], c[1])


# ---------------------------------------------------------------------------------------------------
def test_off_by_default_not_in_the_mismatch_preset_and_refused_with_another_joint():
    assert load_sim_config().offform.enabled() == [] == SimConfig().offform.enabled()
    assert load_sim_config(overrides=["mismatch.preset=all"]).offform.enabled() == []
    from procedures.session import prepare

    prep = prepare("sine-sweep", sets=["rig.sim.offform.torque_lowpass.enabled=true",
                                       "rig.sim.offform.torque_lowpass.tau=5ms"])
    assert prep.rig_cfg.sim.offform.enabled() == ["torque_lowpass"]
    assert prep.rig_cfg.sim.offform.torque_lowpass.tau == pytest.approx(5e-3)
    for other in ("mismatch.two_mass", "effects.backlash"):
        with pytest.raises(EpsrigError, match=f"hysteretic_joint.*{other}"):
            load_sim_config(overrides=["offform.hysteretic_joint.enabled=true", f"{other}.enabled=true"])


def test_stepping_equals_offline_with_every_truth_on():
    """The Dahl force and the torque low-pass are states carried tick to tick: stepping the plant gives
    bit-identically the offline run, with every truth on over the mismatch world."""
    cfg = load_sim_config(overrides=["mismatch.preset=all", "mismatch.two_mass.enabled=false",
                                     *(f"offform.{n}.enabled=true" for n in OFFFORM_NAMES)])
    n = 400
    T_em = 0.4 * np.sin(2 * np.pi * 3 * np.arange(n) * DT)
    tr, me = simulate(cfg, T_em, F_lm=300.0, robot_mode=1, omega_sw_cmd=0.5, seed=3)
    p = Plant(cfg, seed=3)
    for i in range(n):
        p.step(DT, T_em[i], 300.0, 1, 0.5)
    assert p.measure() == {**{k: float(me[k][-1]) for k in MEAS_NAMES}, "t": float(tr["t"][-1])}


def test_stribeck_stretched_decays_with_its_own_exponent():
    """rise exp(-|omega/omega_s|^delta): the log of the log of the extra level against log speed has
    the slope delta (1.3), where eq. (2b)'s Gaussian has 2. Below ~8 rad/s the long falling tail
    makes the rotor stick-slip against the torsion bar, so steady sliding is measured above it, both
    directions; the truth's balance is exact there (the plain plant cancels to 1e-12 Nm)."""
    rise, omega_s, delta = 0.06, 2.5, 1.3
    cfg = _cfg("stribeck_stretched", rise=rise, omega_s=omega_s, delta=delta)
    speeds = (9.0, 12.0, 16.0)
    for sign in (1.0, -1.0):
        levels = []
        for w in speeds:
            tr, sl, d = _extra(cfg, sign * w)
            assert np.std(tr["omega_rot"][sl]) < 1e-3 * w   # steady sliding
            levels.append(sign * np.mean(d[sl]))
            assert levels[-1] == pytest.approx(rise * math.exp(-((w / omega_s) ** delta)), rel=1e-4), w
        slope = np.polyfit(np.log(speeds), np.log(-np.log(np.array(levels) / rise)), 1)[0]
        assert slope == pytest.approx(delta, abs=0.01)


def test_ripple_fractional_peaks_at_its_order_and_twice_it():
    """At 20 rad/s the balance (less the J_1m domega of the ripple's speed variation) carries -T_rip.
    Its spectrum over phi_rot (8 revolutions, main lobe +-0.13 orders) peaks at 5.70 and 11.40, not at
    an integer (order 6 has less than half the peak); the amplitudes are the truth's within 5 % / 8 % (what the rigid-chain inertia correction
    leaves of the compliant chain, (f / f_mode)^2 with the lowest mode above 1 Hz at 143 Hz: 1.6 % at
    18 Hz, 6 % at 36 Hz, plus the leakage between the two)."""
    order = 5.7
    cfg = _cfg("ripple_fractional")
    tr, sl, d = _extra(cfg, 20.0, n=4000, t_skip=1.5, inertia=True)
    phi, d = tr["phi_rot"][sl], d[sl]
    orders = np.arange(1.0, 15.0, 0.01)
    amp = np.array([_amplitude(o * phi, d) for o in orders])
    peak = orders[np.argmax(amp)]
    assert peak == pytest.approx(order, abs=0.02)
    near2 = np.abs(orders - 2 * peak) < 1.0
    assert orders[near2][np.argmax(amp[near2])] == pytest.approx(2 * order, abs=0.02)
    # the amplitudes from one fit of both (a single-tone scan leaks the first harmonic into the second)
    a = peak * phi
    c = np.linalg.lstsq(np.column_stack([np.sin(a), np.cos(a), np.sin(2 * a), np.cos(2 * a), np.ones_like(a)]),
                        d, rcond=None)[0]
    assert math.hypot(c[0], c[1]) == pytest.approx(0.02, rel=0.05)     # T_em = 0 here
    assert math.hypot(c[2], c[3]) == pytest.approx(0.008, rel=0.08)
    assert np.max(amp[np.abs(orders - 6.0) < 0.03]) < 0.5 * amp.max()   # no integer order 6


def test_ripple_fractional_grows_with_the_motor_torque():
    """The first harmonic's signed amplitude is amplitude + per_torque * T_em: fitted over preloads that
    set T_em = -1.25, 0, +1.25 Nm its slope is per_torque (0.01) within 5 %, the 2nd harmonic stays."""
    cfg = _cfg("ripple_fractional", phase=0.0)
    T_em, a1, a2 = [], [], []
    for F_pre in (3000.0, 0.0, -3000.0):
        tr, sl, d = _extra(cfg, 20.0, F_pre, n=4000, t_skip=1.5, inertia=True)
        a = 5.7 * tr["phi_rot"][sl]
        A = np.column_stack([np.sin(a), np.cos(a), np.sin(2 * a + 0.5), np.cos(2 * a + 0.5), np.ones_like(a)])
        c = np.linalg.lstsq(A, d[sl], rcond=None)[0]
        T_em.append(np.mean(tr["T_em"][sl]))
        a1.append(-c[0])   # the balance carries -T_rip
        a2.append(math.hypot(c[2], c[3]))
    slope, icpt = np.polyfit(T_em, a1, 1)
    assert slope == pytest.approx(0.01, rel=0.05)
    assert icpt == pytest.approx(0.02, rel=0.05)
    assert np.ptp(a2) < 0.05 * 0.008


def _quiet_lowpass(tau):
    quiet = {k: 0.0 for k in type(SimConfig().sensors).model_fields if k.startswith(("noise_", "lsb_"))}
    return SimConfig.model_validate({"sensors": quiet, "offform": {"torque_lowpass": {"enabled": True, "tau": tau}}})


def test_torque_lowpass_is_a_first_order_lag_not_a_delay():
    """The same sine on T_sen, T_em and omega_rot through the sensor path: the torques against the
    speed (which passes only the ECU delay) are 1/(1 + j omega tau): phase within 0.01 deg, gain within
    the attenuation of a signal taken linear between samples, (omega dt)^2 / 12 (1.3 % at 50 Hz). The
    apparent delay -phase/omega falls with frequency (a delay's would not), and omega_rot is unfiltered."""
    tau = 3e-3
    cfg = _quiet_lowpass(tau)
    n = 4000
    t = np.arange(n) * DT
    sl = slice(1000, n)
    apparent = []
    for f in (2.0, 5.0, 20.0, 50.0):
        raw = np.zeros((n, N_MEAS))
        x = np.sin(2 * np.pi * f * t)
        for k in ("T_sen", "T_em", "omega_rot"):
            raw[:, MEAS_NAMES.index(k)] = x
        me = sensor_run(cfg, raw)
        A = np.column_stack([np.sin(2 * np.pi * f * t[sl]), np.cos(2 * np.pi * f * t[sl])])

        def phasor(y, A=A):
            a = np.linalg.lstsq(A, y[sl], rcond=None)[0]
            return complex(a[0], a[1])

        w = 2 * np.pi * f
        ref = phasor(me[:, MEAS_NAMES.index("omega_rot")])
        for k in ("T_sen", "T_em"):
            H = phasor(me[:, MEAS_NAMES.index(k)]) / ref
            assert abs(H) * math.hypot(1.0, w * tau) == pytest.approx(1.0, abs=1.05 * (w * DT) ** 2 / 12 + 1e-5)
            assert math.degrees(np.angle(H)) == pytest.approx(-math.degrees(math.atan(w * tau)), abs=0.01)
        apparent.append(-np.angle(H) / w)
        # the speed passes the ECU delay alone (2 ticks)
        delay = round(cfg.sensors.ecu_filter_delay / DT)
        np.testing.assert_allclose(me[delay:, MEAS_NAMES.index("omega_rot")], x[:-delay], atol=1e-12)
    assert apparent[0] == pytest.approx(tau, rel=0.01)
    assert apparent[-1] < 0.85 * apparent[0]


@pytest.mark.parametrize("F_pre", [500.0, 1500.0, 3000.0])
def test_load_sublinear_level(F_pre):
    """Steady sliding at 10 rad/s: the extra level is dT_ref (|F| / F_ref)^(2/3) (the plain plant
    cancels to 1e-12 Nm)."""
    _, sl, d = _extra(_cfg("load_sublinear"), 10.0, F_pre)
    assert np.mean(d[sl]) == pytest.approx(0.05 * (F_pre / 3000.0) ** (2 / 3), abs=1e-8)


def test_load_sublinear_is_concave_with_exponent_two_thirds():
    """The log-log slope of the extra level over the load is 2/3: concave where load_quadratic's is 2."""
    loads = (500.0, 1000.0, 2000.0, 3000.0)
    levels = [np.mean(d[sl]) for _, sl, d in (_extra(_cfg("load_sublinear"), 10.0, F) for F in loads)]
    assert np.polyfit(np.log(loads), np.log(levels), 1)[0] == pytest.approx(2 / 3, abs=1e-3)


def test_viscous_temperature_scales_the_viscous_part_only():
    """Ambient ramp of 10 degC/s with a fast thermal model (tau = 0.4 s): the gear warms by ~20 degC.
    The extra friction is -c (temp - temp_ref) kw |omega| (within 2e-5 Nm of up to 1.6 mNm: temp per
    tick against per sub-step), so it triples from 10 to 30 rad/s; a drift of the whole level
    (friction_drift's shape) would change by the ratio of the levels, 1.08."""
    c = 0.02
    ramp = {"ambient_rate": 10.0, "C_th": 20.0, "R_th": 0.02}
    cfg = _cfg("viscous_temperature", temperature=ramp, coefficient=c, temp_ref=25.0)
    changes = {}
    for w in (10.0, 30.0, -30.0):
        tr0, sl, T0 = _sliding(_cfg(temperature=ramp), w, 1000.0, n=3000, t_skip=1.0)
        tr, sl, T1 = _sliding(cfg, w, 1000.0, n=3000, t_skip=1.0)
        temp = tr["temp"][sl]
        assert temp[-1] - temp[0] > 15.0
        kw = cfg.friction.kw_pos if w > 0 else cfg.friction.kw_neg
        model = math.copysign(1.0, w) * (-c * (temp - 25.0)) * kw * abs(w)
        assert np.max(np.abs((T1 - T0)[sl] - model)) < 2e-5, w
        changes[w] = (T1 - T0)[sl][-1] / (-c * (temp[-1] - 25.0))
    assert changes[30.0] / changes[10.0] == pytest.approx(3.0, rel=0.02)


def _joint_cycle(cfg, f=0.5, F=1000.0, n=5000):
    """Wheel held by the robot, the linear motor cycling +-F at f: the last cycle's joint deflection
    d = x_r - x_t and its force less the damper, F_ti - b_ti dd/dt."""
    t = np.arange(n) * DT
    tr, _ = simulate(cfg, 0.0, F * np.sin(2 * np.pi * f * t), 1, 0.0)
    sl = slice(n - int(1 / (f * DT)) - 1, n)
    d = (tr["x_r"] - tr["x_t"])[sl]
    return d, tr["F_tie"][sl] - cfg.plant.b_ti * np.gradient(d, DT)


def test_hysteretic_joint_loop_has_the_dahl_area_and_no_dead_band():
    """One force cycle: the loop area is the Dahl element's 4 F_slip (X - (F_slip/c_h) tanh(c_h X/F_slip))
    within 2 % (X and the damper from 1 kHz samples); the linear joint's loop has none. No dead band:
    the joint's chord stiffness never falls below (1 - share) c_ti (2 %), and on the loading branch the
    deflection crosses |F| < 20 N within 2 * 20 N / ((1 - share) c_ti); the lash's dead band of the
    `backlash` effect has zero stiffness over its width."""
    share, F_slip = 0.5, 200.0
    cfg = _cfg("hysteretic_joint", share=share, F_slip=F_slip)
    c_el, c_h = (1 - share) * cfg.plant.c_ti, share * cfg.plant.c_ti

    def area(d, Fe):
        return float(np.sum(0.5 * (Fe[1:] + Fe[:-1]) * np.diff(d)))

    def chord_min(d, Fe):
        dd = np.diff(d)
        moving = np.abs(dd) > 0.02 * np.max(np.abs(dd))
        return float(np.min(np.diff(Fe)[moving] / dd[moving]))

    def band(d, Fe):
        up = np.r_[False, np.diff(d) > 0] & (np.abs(Fe) < 20.0)
        return float(np.ptp(d[up]))

    d, Fe = _joint_cycle(cfg)
    X = 0.5 * np.ptp(d)
    assert area(d, Fe) == pytest.approx(4 * F_slip * (X - F_slip / c_h * math.tanh(c_h * X / F_slip)), rel=0.02)
    assert chord_min(d, Fe) > 0.98 * c_el
    assert band(d, Fe) < 2 * 20.0 / c_el
    d0, Fe0 = _joint_cycle(_cfg())
    assert abs(area(d0, Fe0)) < 0.01 * area(d, Fe)
    lash = SimConfig.model_validate({"effects": {"backlash": {"enabled": True}}})
    dl, Fl = _joint_cycle(lash)
    assert chord_min(dl, Fl) < 0.1 * c_el and band(dl, Fl) > 0.5 * lash.effects.backlash.lash


def test_mesh_friction_is_periodic_in_x_r_at_the_tooth_pitch():
    """40 rad/s from the centre: the rack travels 55 mm, 6.5 tooth pitches of 2 pi / (i_pi teeth) =
    8.38 mm. The extra friction's spectrum over x_r peaks there within 1 % (main lobe +-15 %, moved by
    what the inertia correction leaves, 4 % of the amplitude) with the amplitude within 3 %."""
    cfg = _cfg("mesh_friction", amplitude=0.01, teeth=6)
    tr, sl, d = _extra(cfg, 40.0, n=3800, t_skip=0.5, inertia=True)
    x, d = tr["x_r"][sl], d[sl]
    assert np.ptp(x) > 0.05
    pitch = 2 * math.pi / (cfg.plant.i_pi * 6)
    periods = np.linspace(0.004, 0.02, 1601)
    amp = np.array([_amplitude(2 * math.pi / p * x, d) for p in periods])
    assert periods[np.argmax(amp)] == pytest.approx(pitch, rel=0.01)
    assert amp.max() == pytest.approx(0.01, rel=0.03)


def test_every_truth_is_off_by_default_and_has_a_test():
    names = {n.removeprefix("test_") for n in globals() if n.startswith("test_")}
    for t in OFFFORM_NAMES:
        assert any(n.startswith(t) for n in names), t
