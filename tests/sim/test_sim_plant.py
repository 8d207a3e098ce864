"""Tests of the simulated plant physics: rig/sim/plant.py, lugre.py, sensors.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.sim.config import SimConfig, load_sim_config
from rig.sim.linear import frequency_response
from rig.sim.lugre import lugre_run
from rig.sim.plant import Plant, simulate

DT = 1e-3


def _cfg(**friction) -> SimConfig:
    cfg = SimConfig()
    for k, v in friction.items():
        setattr(cfg.friction, k, v)
    return cfg


def test_config_file_is_the_reference_and_J_1m_is_exact():
    """config/rig.sim.toml [sim] = the SimConfig defaults, and eq. (1b) gives J_1m = 1.32e-4."""
    cfg = load_sim_config()
    assert cfg == SimConfig()
    assert cfg.plant.J_1m() == pytest.approx(1.32e-4, rel=1e-12)
    assert cfg.plant.i_be * cfg.plant.i_sc() == pytest.approx(cfg.plant.i_APA, rel=1e-15)
    # friction TRUE values = paper Table 2
    f = cfg.friction
    assert (f.k0_pos, f.k0_neg, f.kr_pos, f.sigma0, f.sigma1_0) == (0.056, 0.1258, 4.993e-5, 4.5, 0.075)


# ---------------------------------------------------------------------------------------------------
# (a) below 10 Hz the plant matches the 1-mass model J_1m s^2 (paper Fig. 5 claim)
F_GRID = np.linspace(0.2, 10.0, 50)


def _ratio(fr) -> np.ndarray:
    """|phi_rot/T_1m| * J_1m * w^2: 1.0 where the plant behaves as the 1-mass model of eq. (1d)."""
    return np.abs(fr["G_T1m_phi"]) * SimConfig().plant.J_1m() * (2 * np.pi * F_GRID) ** 2


def test_1mass_match_below_10Hz_robot_holding_wheel():
    """Steering robot holds the wheel (velocity loop, omega_sw_cmd = 0), linear motor at zero force:
    the linearised plant ODE from T_1m (eq. 1a, using the torsion-bar torque T_sen the sensor sees) to
    phi_rot has |G| within 5 % of 1/(J_1m w^2) at every frequency of 0.2..10 Hz."""
    fr = frequency_response(SimConfig(), F_GRID, robot_mode=1)
    r = _ratio(fr)
    assert np.all(np.abs(r - 1) < 0.05), r
    # and the phase is that of a double integrator (-180 deg) within 3 deg
    assert np.all(np.abs(np.angle(-fr["G_T1m_phi"], deg=True)) < 3.0)


def test_1mass_match_below_10Hz_wheel_released():
    """Steering wheel released: same 5 % criterion, except where the free steering wheel acts as a
    torsional absorber (near sqrt(c_sen/J_sw) ~ 8 Hz) and cancels the joint input: there
    |T_1m / T_em| < 0.15, T_1m is a small difference of two large torques and the belt/ball-gear
    compliance (which the 1-mass model neglects) dominates the ratio. At least 85 % of the grid counts."""
    cfg = SimConfig()
    fr = frequency_response(cfg, F_GRID, robot_mode=0)
    r = _ratio(fr)
    well_posed = np.abs(fr["T_1m"]) >= 0.15  # per 1 Nm of motor torque demand
    assert well_posed.mean() >= 0.85
    assert np.all(np.abs(r[well_posed] - 1) < 0.05), r[well_posed]
    f_a = math.sqrt(cfg.plant.c_sen / cfg.plant.J_sw) / (2 * math.pi)
    assert np.all(np.abs(F_GRID[~well_posed] - f_a) < 0.15 * f_a)


def test_1mass_model_from_stepped_simulation():
    """The stepped, compiled plant (friction off, linear motor as a spring-damper as on the paper's
    Fig. 6 rig, robot holding the wheel) identified with a multisine: |phi_rot / (T_1m - F_r/i_APA)|
    within 5 % of 1/(J_1m w^2) at 1..10 Hz, and within 1 % of the linearisation."""
    cfg = _cfg(enabled=False)
    J, iA = cfg.plant.J_1m(), cfg.plant.i_APA
    freqs = np.array([1.0, 2.0, 3.0, 5.0, 7.0, 10.0])
    t_settle, t_win = 2.0, 4.0
    n = int((t_settle + t_win) / DT)
    t = np.arange(1, n + 1) * DT
    u = np.clip(t / 0.5, 0, 1) * sum(0.05 * np.cos(2 * np.pi * f * t + 1.3 * i) for i, f in enumerate(freqs))
    k = 3e4
    d = 2 * 0.5 * math.sqrt(k * J * iA**2)
    p = Plant(cfg, seed=0)
    phi, T = np.empty(n), np.empty(n)
    for i in range(n):
        tr = p.truth
        p.step(DT, u[i], -k * tr["x_r"] - d * tr["omega_rot"] / iA, 1, 0.0)
        tr = p.truth
        phi[i], T[i] = tr["phi_rot"], tr["T_1m"] - tr["F_r"] / iA
    sl = t > t_settle
    tt = t[sl]
    A = np.column_stack([np.ones_like(tt), tt]
                        + [g(2 * np.pi * f * tt) for f in freqs for g in (np.cos, np.sin)])

    def phasor(y):
        c = np.linalg.lstsq(A, y, rcond=None)[0][2:]
        return c[0::2] - 1j * c[1::2]

    G = phasor(phi[sl]) / phasor(T[sl])
    r = np.abs(G) * J * (2 * np.pi * freqs) ** 2
    assert np.all(np.abs(r - 1) < 0.05), r
    assert np.all(np.abs(np.angle(-G, deg=True)) < 5.0)


# ---------------------------------------------------------------------------------------------------
# (b) constant speed with a constant preload: torque-balance friction = configured static map (eq. 3)
@pytest.mark.parametrize("omega_rot", [3.0, 30.0, -3.0, -30.0])
@pytest.mark.parametrize("F_pre", [0.0, 2500.0, -1500.0])
def test_constant_speed_friction_equals_static_map(omega_rot, F_pre):
    """The preload-identification setting of the paper: robot at constant wheel speed, linear motor
    preload F_lm, EPS motor compensating it (T_em = -F_lm / i_APA). After 2 s the friction from the
    torque balance of eq. (1d), T_f = T_em + (i_pi/i_APA) T_sen - F_r/i_APA (no acceleration), equals
    eq. (3) at the measured speed and load.

    Tolerances: truth 1e-5 relative (the steady state is exact: the bristle state sits at
    z_ss = T_fs/sigma0, zdot = 0, and the compliant couplings carry static forces only; what is left is
    the decay of the start transient). Measured signals: 1 mNm over a 1 s mean, about 5 standard
    errors of the mean noise (T_em 3 mNm, T_sen 10 mNm * i_pi/i_APA, F_r 2 N / i_APA per sample)."""
    cfg = SimConfig()
    pl, f = cfg.plant, cfg.friction
    n = 3000
    omega_sw = omega_rot * pl.i_pi / pl.i_APA
    tr, me = simulate(cfg, np.full(n, -F_pre / pl.i_APA), F_pre, 1, omega_sw, seed=3)
    sl = slice(2000, n)
    w = tr["omega_rot"][sl]
    assert np.allclose(w, omega_rot, rtol=1e-5)
    F = tr["F_r"][sl].mean()
    assert F == pytest.approx(-F_pre, abs=1e-6)
    if omega_rot >= 0:
        ref = f.k0_pos + f.kw_pos * abs(omega_rot) + f.kr_pos * abs(F)
    else:
        ref = -(f.k0_neg + f.kw_neg * abs(omega_rot) + f.kr_neg * abs(F))
    k = pl.i_pi / pl.i_APA
    T_bal = tr["T_em"][sl] + k * tr["T_sen"][sl] - tr["F_r"][sl] / pl.i_APA
    assert np.allclose(T_bal, ref, rtol=1e-5, atol=0)
    assert np.allclose(tr["T_f"][sl], ref, rtol=1e-5)
    T_meas = (me["T_em"][sl] + k * me["T_sen"][sl] - me["F_r"][sl] / pl.i_APA).mean()
    assert T_meas == pytest.approx(ref, abs=1e-3)


def test_lugre_kernel_static_and_presliding():
    """eq. (2): at constant speed the LuGre output converges to the eq. (3) level; at a reversal the
    bristle state moves continuously (presliding), bounded by T_fs/sigma0."""
    f = SimConfig().friction
    h = 1e-4
    T, z = lugre_run(np.full(20000, 5.0), 1000.0, h, f)
    assert T[-1] == pytest.approx(f.k0_pos + f.kw_pos * 5 + f.kr_pos * 1000, rel=1e-9)
    t = np.arange(20000) * h
    T, z = lugre_run(0.5 * np.cos(2 * np.pi * 1.0 * t), 0.0, h, f)
    assert np.max(np.abs(T)) <= f.k0_neg + 0.05  # bounded by the static level (+ small damping term)
    assert np.max(np.abs(np.diff(T))) < 0.01     # no jump at the speed reversals


# ---------------------------------------------------------------------------------------------------
# (c) stability with sigma0 = 4.5 at the sub-step
def _hard_run(cfg, n=4000):
    """Stick-slip at low speed, fast reversals, released wheel, an end-stop hit."""
    t = np.arange(n) * DT
    T_dem = np.where(t < 1.0, 0.02 * np.sin(2 * np.pi * 0.5 * t), 2.0 * np.sign(np.sin(2 * np.pi * 3 * t)))
    T_dem[(t > 2.5) & (t < 3.2)] = 3.0          # drive into the end stop
    F_lm = 800.0 * np.sin(2 * np.pi * 2.0 * t)
    mode = (t < 2.0).astype(float)
    w_sw = 0.02 * np.sign(np.sin(2 * np.pi * 1.0 * t))
    return simulate(cfg, T_dem, F_lm, mode, w_sw)


def test_stable_with_sigma0_4_5_and_converged():
    """sigma0 = 4.5 (and 100x stiffer bristles) stay bounded through stick-slip, reversals and an
    end-stop hit; halving the sub-step (20 kHz) changes phi_rot by < 1 % of its range (accuracy)."""
    cfg = SimConfig()
    assert cfg.friction.sigma0 == 4.5
    tr, _ = _hard_run(cfg)
    for name in ("omega_rot", "phi_rot", "T_sen", "T_f", "x_r"):
        assert np.all(np.isfinite(tr[name])), name
    assert tr["end_stop"].max() == 1.0
    # the end stop holds the rack (3 Nm for 0.7 s hits it at ~0.5 m/s: a few mm of contact deflection)
    assert np.max(np.abs(tr["x_r"])) < cfg.plant.x_r_max + 5e-3
    # friction never exceeds its static level at the current speed and tie-rod load (+ bristle damping)
    f = cfg.friction
    T_fs_max = (max(f.k0_pos, f.k0_neg) + max(f.kw_pos, f.kw_neg) * np.abs(tr["omega_f"])
                + max(f.kr_pos, f.kr_neg) * np.abs(tr["F_tie"]))
    assert np.all(np.abs(tr["T_f"]) <= T_fs_max + 0.1)
    # stick: with a tiny torque the rotor creeps only by bristle deflection (< T_fs/sigma0)
    stick = tr["t"] < 1.0
    assert np.max(np.abs(tr["z"][stick])) <= (cfg.friction.k0_neg + 0.05) / cfg.friction.sigma0
    fine = cfg.model_copy(deep=True)
    fine.plant.substep_hz = 20000.0
    tr2, _ = _hard_run(fine)
    rng_phi = np.ptp(tr["phi_rot"])
    assert np.max(np.abs(tr2["phi_rot"] - tr["phi_rot"])) < 0.01 * rng_phi
    stiff = cfg.model_copy(deep=True)
    stiff.friction.sigma0 = 450.0
    tr3, _ = _hard_run(stiff)
    assert np.all(np.isfinite(tr3["omega_rot"])) and np.max(np.abs(tr3["omega_rot"])) < 2000


# ---------------------------------------------------------------------------------------------------
# (d) determinism per seed; different seeds differ only in noise
def _inputs(n=1500):
    t = np.arange(n) * DT
    return 0.5 * np.sin(2 * np.pi * 1.5 * t), 500 * np.cos(2 * np.pi * 0.7 * t), (t > 0.5) * 1.0, \
        0.3 * np.sin(2 * np.pi * 0.5 * t)


def test_determinism_and_seed_only_changes_noise():
    cfg = SimConfig()
    u = _inputs()
    tr1, me1 = simulate(cfg, *u, seed=7)
    tr2, me2 = simulate(cfg, *u, seed=7)
    tr3, me3 = simulate(cfg, *u, seed=8)
    for k in me1:
        assert np.array_equal(me1[k], me2[k]), k
    for k in tr1:
        assert np.array_equal(tr1[k], tr3[k]), k          # the physics does not depend on the seed
    s = cfg.sensors
    for k, noise in (("T_sen", s.noise_T_sen), ("T_em", s.noise_T_em), ("F_r", s.noise_F_r),
                     ("omega_rot", s.noise_omega_rot)):
        d = me3[k] - me1[k]
        assert np.any(d != 0), k
        # two independent draws: std of the difference ~ sqrt(2) * noise (+ quantisation)
        assert 1.0 * noise < np.std(d) < 2.0 * noise, (k, np.std(d), noise)


def test_online_stepping_equals_offline_simulate():
    """Plant.step (what the world calls each tick) and simulate() give bit-identical values."""
    cfg = SimConfig()
    u = _inputs(600)
    tr, me = simulate(cfg, *u, seed=5)
    p = Plant(cfg, seed=5)
    for i in range(600):
        p.step(DT, u[0][i], u[1][i], int(u[2][i]), u[3][i])
        if i in (0, 299, 599):
            m, t = p.measure(), p.truth
            for k in ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw",
                      "temp"):
                assert m[k] == me[k][i], (i, k)
                assert t[k] == tr[k][i], (i, k)


def test_sensor_imperfections():
    """Resolver quantisation of phi_rot, ECU filter delay, noise levels as configured."""
    cfg = SimConfig()
    n = 2000
    t = np.arange(n) * DT
    tr, me = simulate(cfg, 0.3 * np.sin(2 * np.pi * 2 * t), 0.0, 0, 0.0, seed=1)
    s = cfg.sensors
    lsb = 2 * math.pi / (s.pole_pairs * 2**s.resolver_bits)
    q = me["phi_rot"] / lsb
    assert np.allclose(q, np.round(q), atol=1e-6)
    # ECU signals are late by ecu_filter_delay: measured(t) best matches truth(t - 2 ms)
    lag = int(round(s.ecu_filter_delay / DT))
    errs = [np.std(me["omega_rot"][10:] - np.roll(tr["omega_rot"], k)[10:]) for k in range(6)]
    assert int(np.argmin(errs)) == lag
    assert errs[lag] == pytest.approx(s.noise_omega_rot, rel=0.15)
    # load cell is not delayed, noise as configured
    assert np.std(me["F_r"] - tr["F_r"]) == pytest.approx(s.noise_F_r, rel=0.1)


def test_step_rejects_wrong_dt():
    from epsrig.errors import EpsrigError

    p = Plant(SimConfig(), seed=0)
    with pytest.raises(EpsrigError):
        p.step(2e-3, 0.0, 0.0, 0, 0.0)


def test_motor_path_delay_and_lag():
    """T_em follows the demand after T_l, then with the first-order lag tau_em (63 % at T_l + tau_em)."""
    cfg = SimConfig()
    cfg.plant.T_l = 1e-3
    cfg.plant.tau_em = 2e-3
    p = Plant(cfg, seed=0)
    vals = []
    for _ in range(10):
        p.step(DT, 1.0, 0.0, 1, 0.0)
        vals.append(p.truth["T_em"])
    assert vals[0] == 0.0  # still inside the delay
    assert vals[2] == pytest.approx(1 - math.exp(-2e-3 / 2e-3), rel=1e-6)   # t = 3 ms: 2 ms after T_l


def test_step_rejects_non_finite_input():
    from epsrig.errors import EpsrigError

    p = Plant(SimConfig(), seed=0)
    with pytest.raises(EpsrigError, match="non-finite"):
        p.step(DT, float("nan"), 0.0, 0, 0.0)


def test_linear_motor_force_loop_robot_loop_and_end_stop():
    """Load-cell force follows -F_lm with the lag tau_lm; the robot tracks its speed command; the
    end-stop flag is set when the rack is driven beyond x_r_max and the stop holds it there."""
    cfg = SimConfig()
    n = 400
    tr, _ = simulate(cfg, np.zeros(n), 1000.0, 1, 0.0)
    tau = cfg.linear_motor.tau_lm
    assert tr["F_r"][1] == pytest.approx(-1000.0 * (1 - math.exp(-2e-3 / tau)), rel=1e-6)
    assert tr["F_r"][-1] == pytest.approx(-1000.0, rel=1e-9)
    tr, _ = simulate(cfg, np.zeros(1500), 0.0, 1, 0.5)
    assert np.allclose(tr["omega_sw"][1000:], 0.5, atol=1e-3)
    # steer into the +end stop with the robot: 1 rad/s at the wheel is 8 mm/s of rack
    tr, _ = simulate(cfg, np.zeros(12000), 0.0, 1, 1.0)
    hit = np.argmax(tr["end_stop"] > 0)
    assert hit > 0 and tr["x_r"][hit - 1] <= cfg.plant.x_r_max < tr["x_r"][hit]
    # static contact deflection: the saturated robot torque through the pinion on the stop spring
    defl = cfg.robot.T_max * cfg.plant.i_pi / cfg.plant.k_es
    assert tr["end_stop"][-1] == 1.0
    assert tr["x_r"][-1] - cfg.plant.x_r_max == pytest.approx(defl, rel=0.05)
    assert abs(tr["omega_rot"][-1]) < 0.1  # the rack stands at the stop, the robot torque saturates
    assert tr["T_robot"][-1] == pytest.approx(cfg.robot.T_max)
