"""The structural mismatch variants of the simulated rig (`[sim.mismatch]`, rig/sim/mismatch*.py): each
does what its physics says. Truth comes from closed-form physics (mode frequencies, steady sliding,
filter theory), not from the estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from rig.sim.config import SimConfig, load_sim_config
from rig.sim.linear import frequency_response, linearise
from rig.sim.mismatch_config import MISMATCH_NAMES
from rig.sim.plant import Plant, simulate
from rig.sim.sensors import MEAS_NAMES, N_MEAS, sensor_run

DT = 1e-3


def _cfg(sensors: dict | None = None, friction: dict | None = None, **mismatch) -> SimConfig:
    """SimConfig with the named variants on ({} = defaults) and optional sensor/friction overrides."""
    data = {"mismatch": {k: {"enabled": True, **v} for k, v in mismatch.items()}}
    if sensors:
        data["sensors"] = sensors
    if friction:
        data["friction"] = friction
    return SimConfig.model_validate(data)


# ---------------------------------------------------------------------------------------------------
def test_all_off_by_default_preset_all_and_set_overrides():
    """The file and the defaults have every variant off; preset "all" switches each on unless pinned;
    `--set rig.sim.mismatch...` reaches the rig config; two_mass with backlash is refused by name."""
    assert load_sim_config().mismatch.enabled() == [] == SimConfig().mismatch.enabled()
    assert load_sim_config(overrides=["mismatch.preset=all"]).mismatch.enabled() == list(MISMATCH_NAMES)
    pinned = load_sim_config(overrides=["mismatch.preset=all", "mismatch.two_mass.enabled=false"])
    assert "two_mass" not in pinned.mismatch.enabled() and len(pinned.mismatch.enabled()) == 6
    # the engine's --set path: rig.* keys go to the rig config
    from procedures.session import prepare

    prep = prepare("sine-sweep", sets=["rig.sim.mismatch.ecu_lowpass.enabled=true",
                                       "rig.sim.mismatch.ecu_lowpass.cutoff=80Hz"])
    assert prep.rig_cfg.sim.mismatch.enabled() == ["ecu_lowpass"]
    assert prep.rig_cfg.sim.mismatch.ecu_lowpass.cutoff == 80.0
    with pytest.raises(EpsrigError, match="two_mass.*backlash"):
        load_sim_config(overrides=["mismatch.two_mass.enabled=true", "effects.backlash.enabled=true"])


def test_the_simulated_world_does_not_import_the_models():
    """The mismatch world is the rig's physics: importing the plant, its kernels and its config
    loads neither the estimator (nor its effect library) nor the identification."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    code = ("import sys, rig.sim.plant, rig.sim.mismatch, rig.sim.mismatch_config, rig.sim.linear; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('estimator', 'identification')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root,
                         env={**os.environ, "PYTHONPATH": root})
    assert out.stdout.strip() == "[]"


def test_stepping_equals_offline_with_all_variants_on():
    """The filter states of the sensor path are carried tick to tick: stepping the plant gives
    bit-identically the offline run, with every variant on; the 2-mass chain is rigid (x_t = x_r =
    phi_rot / i_APA exactly up to rounding)."""
    cfg = load_sim_config(overrides=["mismatch.preset=all"])
    n = 400
    t = np.arange(n) * DT
    T_em = 0.4 * np.sin(2 * np.pi * 3 * t)
    tr, me = simulate(cfg, T_em, F_lm=300.0, robot_mode=1, omega_sw_cmd=0.5, seed=3)
    p = Plant(cfg, seed=3)
    for i in range(n):
        p.step(DT, T_em[i], 300.0, 1, 0.5)
    assert p.measure() == {**{k: float(me[k][-1]) for k in MEAS_NAMES}, "t": float(tr["t"][-1])}
    np.testing.assert_allclose(tr["x_t"], tr["phi_rot"] / cfg.plant.i_APA, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(tr["x_t"], tr["x_r"])


# ---------------------------------------------------------------------------------------------------
def _modes(cfg) -> list[tuple[float, float]]:
    """(frequency Hz, damping ratio) of the oscillatory modes above 1 Hz of the linearised plant."""
    A, _, _ = linearise(cfg, robot_mode=0)
    ev = np.linalg.eigvals(A)
    ev = ev[ev.imag > 2 * np.pi * 1.0]
    return sorted((abs(e) / (2 * np.pi), -e.real / abs(e)) for e in ev)


def test_two_mass_has_one_resonance_at_the_two_mass_frequency():
    """5-mass chain: the wheel/torsion-bar mode plus the tie-rod, belt and ball-gear modes (four).
    2-mass: only the wheel against the lumped J_1m on the torsion bar, at
    w^2 = c_sen (1/J_sw + (i_pi/i_APA)^2 / J_1m) (a two-mass oscillator; the column and torsion-bar
    damping, zeta < 0.01, move |lambda| by less than 1e-4)."""
    five = _modes(SimConfig())
    assert len(five) == 4 and all(f > 100.0 for f, _ in five[1:]), five
    two = _modes(_cfg(two_mass={}))
    assert len(two) == 1, two
    pl = SimConfig().plant
    r = pl.i_pi / pl.i_APA
    f_2m = math.sqrt(pl.c_sen * (1 / pl.J_sw + r * r / pl.J_1m())) / (2 * math.pi)
    assert two[0][0] == pytest.approx(f_2m, rel=1e-3)


def test_two_mass_is_the_1mass_model_at_every_frequency():
    """With the torsion-bar torque measured, the 2-mass chain is eq. (1d) exactly: phi_rot / T_1m =
    1 / (J_1m s^2) up to 200 Hz within 1e-3 (the torsion-bar damping, b_sen w / c_sen < 2.2e-3, acts in
    quadrature and moves the magnitude by its square). The 5-mass chain leaves the 1-mass model by
    more than 5 % at 200 Hz (belt and ball-gear compliance)."""
    f = np.array([0.5, 2.0, 10.0, 30.0, 100.0, 200.0])
    J = SimConfig().plant.J_1m()

    def ratio(cfg):
        return np.abs(frequency_response(cfg, f, robot_mode=0)["G_T1m_phi"]) * J * (2 * np.pi * f) ** 2

    np.testing.assert_allclose(ratio(_cfg(two_mass={})), 1.0, atol=1e-3)
    assert abs(ratio(SimConfig())[-1] - 1) > 0.05


def test_two_mass_friction_sees_the_rotor_speed():
    """In pre-sliding (|z| << T_fs / sigma0) eq. (2a) reduces to dz/dt = omega_f, so the bristle
    deflection follows the angle of the body the friction acts on. In the 2-mass chain that is the
    rotor: |z - phi_rot| stays within 3.5 % of the motion amplitude (the neglected term
    |omega| sigma0 z / T_fs; 1.5 % measured), where a friction fed a speed one tick old lags the rotor
    by a tick of motion (6.4 % measured with this input)."""
    cfg = _cfg(two_mass={})
    n = 200
    t = np.arange(n) * DT
    T_em = 0.001 * np.sin(2 * np.pi * 25.0 * t)
    tr, _ = simulate(cfg, T_em, robot_mode=1, omega_sw_cmd=0.0)
    amp = np.max(np.abs(tr["phi_rot"]))
    assert amp < 0.05 * cfg.friction.k0_pos / cfg.friction.sigma0  # pre-sliding
    assert np.max(np.abs(tr["z"] - tr["phi_rot"])) < 0.035 * amp


# ---------------------------------------------------------------------------------------------------
def _slide(cfg, omega_sw: float, F_lm: float, T: float = 2.0) -> dict[str, float]:
    """Steady sliding: the steering robot turns the wheel at omega_sw, the linear motor pushes with
    F_lm, the EPS motor gives no torque. Truth averaged over the last 0.5 s."""
    n = int(T / DT)
    tr, _ = simulate(cfg, np.zeros(n), F_lm=F_lm, robot_mode=1, omega_sw_cmd=omega_sw)
    k = int(0.5 / DT)
    return {name: float(np.mean(v[-k:])) for name, v in tr.items()}


def test_friction_at_rotor_loads_the_belt():
    """With no motor torque the rotor's balance at constant speed is 0 = -T_belt - T_f (friction on
    the rotor) or 0 = -T_belt (friction on the nut, behind the belt): the belt carries the friction
    torque only in the mismatch variant. The residual rotor inertia term at constant speed is zero."""
    nut = _slide(SimConfig(), 1.0, 0.0)
    rot = _slide(_cfg(friction_at_rotor={}), 1.0, 0.0)
    assert nut["T_f"] > 0.05 and rot["T_f"] > 0.05  # sliding, forward
    assert abs(nut["T_belt"]) < 1e-3 * nut["T_f"]
    assert rot["T_belt"] == pytest.approx(-rot["T_f"], rel=1e-3)
    assert rot["omega_f"] == pytest.approx(rot["omega_rot"], rel=1e-9)


def test_quadrant_friction_level_depends_on_the_sign_of_the_load():
    """Steady sliding at omega_f > 0: T_f = k0 + kw omega + q kr |F| (eq. 3 with the quadrant factor,
    LuGre at steady state adds nothing with sigma2 = 0). F_lm > 0 gives F < 0 (quadrant 4, q4 = 2),
    F_lm < 0 gives F > 0 (quadrant 1, q1 = 1). The eq. (3) plant has the same level both ways."""
    f = SimConfig().friction
    cfg = _cfg(quadrant_friction={})
    q = cfg.mismatch.quadrant_friction
    for F_lm, factor in ((1000.0, q.q4), (-1000.0, q.q1)):
        s = _slide(cfg, 1.0, F_lm)
        assert np.sign(s["F_tie"]) == -np.sign(F_lm)
        expected = f.k0_pos + f.kw_pos * s["omega_f"] + factor * f.kr_pos * abs(s["F_tie"])
        assert s["T_f"] == pytest.approx(expected, rel=2e-3)
    d_mm = _slide(cfg, 1.0, 1000.0)["T_f"] - _slide(cfg, 1.0, -1000.0)["T_f"]
    d_eq3 = _slide(SimConfig(), 1.0, 1000.0)["T_f"] - _slide(SimConfig(), 1.0, -1000.0)["T_f"]
    assert d_mm == pytest.approx((q.q4 - q.q1) * f.kr_pos * 1000.0, rel=0.05)
    assert abs(d_eq3) < 0.05 * d_mm


@pytest.mark.parametrize("omega_sw", [0.1, 1.0])
def test_friction_truth_is_not_table_2(omega_sw):
    """Steady sliding with the alternative truth: T_f = k0 + kw |w|^n + kr |F| + rise exp(-|w/w_s|^delta)
    + sigma2 w (eq. 2d at steady state), and it differs from the Table 2 level by more than 10 %."""
    cfg = _cfg(friction_truth={"stribeck_rise": 0.03})  # the rise is off by default; exercise it
    ft = cfg.mismatch.friction_truth
    s = _slide(cfg, omega_sw, 0.0)
    w = s["omega_f"]
    expected = (ft.k0_pos + ft.kw_pos * w**ft.viscous_exponent + ft.kr_pos * abs(s["F_tie"])
                + ft.stribeck_rise * math.exp(-((w / ft.stribeck_omega) ** ft.stribeck_delta)) + ft.sigma2 * w)
    assert s["T_f"] == pytest.approx(expected, rel=2e-3)
    table2 = _slide(SimConfig(), omega_sw, 0.0)["T_f"]
    assert abs(s["T_f"] - table2) > 0.1 * table2


# ---------------------------------------------------------------------------------------------------
def test_torque_constant_error_shows_in_the_torque_balance():
    """The ECU reports T_em; the rotor gets (1 + error) T_em. Held wheel, no load, friction off: the
    torsion bar reacts the applied torque, T_sen = -(i_APA / i_pi) (1 + error) T_em_reported (eq. 1d
    at rest)."""
    cfg = _cfg(torque_constant={}, friction={"enabled": False})
    err = cfg.mismatch.torque_constant.error
    n = int(2.0 / DT)
    tr, me = simulate(cfg, np.full(n, 0.5), robot_mode=1, omega_sw_cmd=0.0)
    np.testing.assert_allclose(tr["T_em"][100:] / tr["T_em_ecu"][100:], 1 + err, rtol=1e-12)
    k = int(0.5 / DT)
    T_sen, T_em = np.mean(me["T_sen"][-k:]), np.mean(me["T_em"][-k:])
    ratio = -T_sen / T_em * cfg.plant.i_pi / cfg.plant.i_APA
    # noise: T_sen 0.01 Nm / sqrt(500) against 9.6 Nm, T_em 0.003 / sqrt(500) against 0.5 Nm: < 1e-3
    assert ratio == pytest.approx(1 + err, abs=2e-3)


# ---------------------------------------------------------------------------------------------------
def _ramp(n: int, omega: float, temp: float = 25.0) -> np.ndarray:
    """True values of a rotor turning at constant speed omega, everything else still."""
    raw = np.zeros((n, N_MEAS))
    t = np.arange(n) * DT
    raw[:, MEAS_NAMES.index("phi_rot")] = omega * t
    raw[:, MEAS_NAMES.index("omega_rot")] = omega
    raw[:, MEAS_NAMES.index("temp")] = temp
    return raw


def _acf1(e: np.ndarray) -> float:
    e = e - e.mean()
    return float(np.dot(e[1:], e[:-1]) / np.dot(e, e))


def test_resolver_speed_error_is_coloured_and_follows_the_angle_quantisation():
    """At a constant 3.7 rad/s the speed error of the default sensor is white (lag-1 autocorrelation
    within 4/sqrt(N) of 0); differentiating the quantised resolver angle gives an error whose lag-1
    autocorrelation is far from 0 and which, without angle noise, follows the angle quantisation
    error q = LSB round(phi / LSB) - phi of the same tick (q known from the truth; a first-order
    low-pass at 100 Hz keeps most of the current tick's difference, so the correlation is high)."""
    n, skip = 6000, 100
    omega = 3.7
    k_w = MEAS_NAMES.index("omega_rot")
    white = sensor_run(SimConfig(), _ramp(n, omega), seed=1)[skip:, k_w] - omega
    assert abs(_acf1(white)) < 4 / math.sqrt(n - skip)
    assert np.std(white) == pytest.approx(SimConfig().sensors.noise_omega_rot, rel=0.1)

    cfg = _cfg(resolver_speed={})
    res = sensor_run(cfg, _ramp(n, omega), seed=1)[skip:, k_w] - omega
    # a white angle error e differenced and low-passed (y = p y[-1] + (1 - p)(e - e[-1]) / dt) is an
    # ARMA(1, 1) with lag-1 autocorrelation -(1 - p) / 2; the tolerance is 4/sqrt(N) plus what the
    # quasi-periodic quantisation pattern and the 0.01 rad/s output LSB add
    p = math.exp(-2 * math.pi * cfg.mismatch.resolver_speed.cutoff * DT)
    assert _acf1(res) == pytest.approx(-(1 - p) / 2, abs=0.06)
    assert abs(_acf1(res)) > 3 * 4 / math.sqrt(n - skip)
    assert abs(np.mean(res)) < 0.02  # unbiased: the difference of a bounded error averages out

    cfg = _cfg(resolver_speed={}, sensors={"noise_phi_rot": 0.0})
    out = sensor_run(cfg, _ramp(n, omega), seed=1)
    s = cfg.sensors
    lsb = 2 * math.pi / (s.pole_pairs * 2.0**s.resolver_bits)
    phi = _ramp(n, omega)[:, MEAS_NAMES.index("phi_rot")]
    q = lsb * np.round(phi / lsb) - phi
    d = int(round(s.ecu_filter_delay / DT))  # the derived speed then passes the ECU delay
    e = out[skip:, k_w] - omega
    rho = np.corrcoef(e, q[skip - d:n - d])[0, 1]
    assert rho > 0.8, rho


def _phase_gain(cfg, f: float) -> tuple[float, float]:
    """Phase (rad) and gain of the measured T_sen against a true sine at f (noise and LSB off)."""
    n, skip = 4000, 1000
    raw = _ramp(n, 0.0)
    t = np.arange(n) * DT
    raw[:, 0] = np.sin(2 * np.pi * f * t)
    y = sensor_run(cfg, raw)[skip:, 0]
    X = np.column_stack([np.sin(2 * np.pi * f * t[skip:]), np.cos(2 * np.pi * f * t[skip:])])
    a, b = np.linalg.lstsq(X, y, rcond=None)[0]
    return math.atan2(b, a), math.hypot(a, b)


def test_ecu_lowpass_phase_at_cutoff_and_not_a_pure_delay():
    """A 2nd-order low-pass w_c^2 / (s^2 + 2 zeta w_c s + w_c^2) has phase -90 deg and gain 1/(2 zeta) at
    w_c for any zeta (Tustin prewarped at w_c keeps this exactly). Its apparent delay -phase/w changes
    with frequency; the default pure delay's does not. Constant signals pass unchanged from the first
    tick (the filter starts in its steady state)."""
    quiet = {"noise_T_sen": 0.0, "lsb_T_sen": 0.0, "noise_temp": 0.0}
    cfg = _cfg(ecu_lowpass={}, sensors=quiet)
    lp = cfg.mismatch.ecu_lowpass
    ph, g = _phase_gain(cfg, lp.cutoff)
    assert math.degrees(ph) == pytest.approx(-90.0, abs=0.2)
    assert g == pytest.approx(1 / (2 * lp.zeta), rel=2e-3)

    def delays(c):
        return [-_phase_gain(c, f)[0] / (2 * np.pi * f) for f in (5.0, 80.0)]

    d_lp = delays(cfg)
    assert abs(d_lp[1] / d_lp[0] - 1) > 0.1, d_lp
    d_pure = delays(SimConfig.model_validate({"sensors": quiet}))
    np.testing.assert_allclose(d_pure, SimConfig().sensors.ecu_filter_delay, rtol=1e-3)
    temp = sensor_run(cfg, _ramp(50, 0.0, temp=25.0))[:, MEAS_NAMES.index("temp")]
    np.testing.assert_allclose(temp, 25.0, rtol=1e-12)
