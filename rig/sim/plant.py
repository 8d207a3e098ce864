"""The simulated EPS plant: 5-mass mechanics (paper Fig. 2), motor path, LuGre friction, linear motor,
steering robot, end stops, thermal model, hidden effects (docs/explanation/simulated-plant.md).

State and equations (SI; x in m, angles in rad; motor-side torques in Nm):

    phi_sw, omega_sw   steering wheel + column            J_sw
    x_r, v_r           rack + pinion (phi_pi = i_pi x_r)   m_r
    phi_ba, omega_ba   ball-screw nut                      J_ba
    phi_rot, omega_rot rotor                               J_rot (+ inertia_error)
    x_t, v_t           tie rods + road wheels              m_t = i_ti^2 J_wh

    T_tb = c_sen (phi_sw - i_pi x_r) + b_sen (omega_sw - i_pi v_r)          torsion bar
    T_sen = c_sen (phi_sw - i_pi x_r)                                        what the sensor measures (twist)
    F_sc = c_sc (phi_ba / i_sc - x_r) + b_sc (omega_ba / i_sc - v_r)        ball gear, i_sc = i_APA / i_be
    T_be = c_be (phi_rot - i_be phi_ba) + b_be (omega_rot - i_be omega_ba)   belt (rotor side)
    F_ti = c_ti (x_r - x_t) + b_ti (v_r - v_t)   (dead band with `backlash`) tie-rod joints
    F_es = end-stop contact force for |x_r| > x_r_max (spring k_es, damper b_es, push only)
    T_f  = LuGre eq. (2) with the eq. (3) map at omega_f = i_be omega_ba and load F_ti (rig/sim/lugre.py)

    J_sw  domega_sw  = T_robot - T_tb - b_sw omega_sw
    m_r   dv_r       = i_pi T_tb + F_sc - F_ti - F_es
    J_ba  domega_ba  = i_be T_be - F_sc / i_sc - i_be T_f
    J_rot domega_rot = T_em + T_rip - T_be
    m_t   dv_t       = F_ti - F_r                (F_r = load-cell force, + opposes +x_r)

    T_em:  demand saturated at +-T_em_max, delayed by T_l (delay line), lag tau_em (exact first order)
    F_r:   linear-motor force loop on the load cell: tau_lm dF_r/dt = -F_lm - F_r, |F_lm| <= F_max
    robot: PI velocity loop on omega_sw (robot_mode 1) or released (0)
    temp:  C_th dtemp/dt = P_cu + |T_f omega_f| - (temp - temp_amb)/R_th (per tick, exact)

Summing the motor-side equations gives paper eq. (1d) with J_1m of eq. (1b) when the couplings are
rigid: J_1m domega_rot = T_em + (i_pi/i_APA) T_sen - F_r / i_APA - T_f.

Mismatch variants (`[sim.mismatch]`, rig/sim/mismatch_config.py; all off by default):
    two_mass:          J_sw domega_sw as above, and one rigid body for the rest,
                       J_1m domega_rot = kt T_em + T_rip + (i_pi/i_APA) T_tb - (F_r + F_es)/i_APA - T_f
                       (x_r = phi_rot / i_APA, phi_ba = phi_rot / i_be, x_t = x_r; friction load F_r)
    friction_at_rotor: T_f at omega_f = omega_rot, in the rotor's balance instead of the nut's
    torque_constant:   the rotor gets kt T_em, kt = 1 + error; the ECU reports T_em (truth T_em_ecu)
    quadrant_friction, friction_truth: other static maps (rig/sim/mismatch.py)

Off-form truths (`[sim.offform]`, rig/sim/offform_config.py; all off by default):
    stribeck_stretched, load_sublinear, mesh_friction: added to the static level T_fs
    viscous_temperature: the viscous part of T_fs (and sigma2) times 1 - c (temp - temp_ref)
    ripple_fractional: added to T_rip (non-integer order, 2nd harmonic, part ~ the applied T_em)
    hysteretic_joint:  F_ti = (1 - share) c_ti (x_r - x_t) + F_h + b_ti (v_r - v_t), F_h a Dahl element
    (torque_lowpass acts in the sensor path, rig/sim/sensors.py)

Integration: fixed sub-steps h = 1/substep_hz (10 kHz default; the stiffest mode, the rack on the ball
gear, tie rods and end stop, is ~800 Hz, omega*h ~ 0.5 < 2), semi-implicit (symplectic) Euler for the
mechanics, exact exponential updates for the bristle state (eq. 2a), the motor and force lags.
Inputs are held over a tick (the engine's 1 ms).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

from epsrig.numba_cache import bind_cache_to_sources
from rig.sim.effects import (
    dead_band_force,
    drift_factor,
    lash_width,
    load_quadratic,
    position_friction,
    ripple_torque,
    stribeck_level,
)
from rig.sim.lugre import bristle_update, friction_torque, static_map
from rig.sim.mismatch import alt_static_map, quadrant_load_extra
from rig.sim.offform import dahl_force, fractional_ripple, offform_level, viscous_factor
from rig.sim.plant_layout import N_TRUTH, TRUTH_NAMES, Param, State, Truth, initial_state, plant_params
from rig.sim.sensors import (
    HIST,
    MEAS_NAMES,
    N_ECU,
    N_MEAS,
    N_SS,
    NoiseSource,
    _sense_run,
    sense_tick,
    sensor_params,
)

# ---------------------------------------------------------------------------------------------------
NBUF = 1024  # motor delay line length in sub-steps (a power of two)
MASK = NBUF - 1

# the true quantity each sensor sees: the rack position sensor is the linear-motor encoder at the
# tie-rod end (x_t), so tie-rod compliance and lash lie between x_r (measured) and phi_rot / i_APA;
# the ECU reports T_em from the current with the nominal torque constant (T_em_ecu), while truth T_em
# is the torque the motor applies (they differ with mismatch.torque_constant)
MEAS_SOURCE: dict[str, str] = {n: n for n in MEAS_NAMES} | {"x_r": "x_t", "T_em": "T_em_ecu"}
_MEAS_FROM_TRUTH = np.array([TRUTH_NAMES.index(MEAS_SOURCE[n]) for n in MEAS_NAMES], dtype=np.int64)


# ---------------------------------------------------------------------------------------------------
@njit(cache=True, fastmath=True)
def _advance(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd):
    """n_sub sub-steps of length h with the tick's inputs held; updates s and dbuf in place."""
    # inputs, saturated by the devices
    Tmax = p[Param.T_em_max]
    T_dem = min(max(T_dem, -Tmax), Tmax)
    Fmax = p[Param.F_max]
    F_lm = min(max(F_lm, -Fmax), Fmax)
    n_delay = int(p[Param.n_delay])

    inv_J_sw = 1.0 / p[Param.J_sw]
    c_sen = p[Param.c_sen]
    b_sen = p[Param.b_sen]
    i_pi = p[Param.i_pi]
    inv_m_r = 1.0 / p[Param.m_r]
    i_be = p[Param.i_be]
    inv_i_sc = 1.0 / p[Param.i_sc]
    inv_J_ba = 1.0 / p[Param.J_ba]
    inv_J_rot = 1.0 / p[Param.J_rot]
    c_be = p[Param.c_be]
    b_be = p[Param.b_be]
    c_sc = p[Param.c_sc]
    b_sc = p[Param.b_sc]
    inv_m_t = 1.0 / p[Param.m_t]
    c_ti = p[Param.c_ti]
    b_ti = p[Param.b_ti]
    x_max = p[Param.x_r_max]
    b_sw = p[Param.b_sw]
    fr_on = p[Param.friction_on] != 0.0
    bl_on = p[Param.backlash_on] != 0.0
    two_mass = p[Param.two_mass_on] != 0.0
    f_rot = p[Param.friction_at_rotor_on] != 0.0
    w_f_rot = f_rot or two_mass  # 2-mass: the nut is the rotor (its own speed is set per tick only)
    kt_on = p[Param.kt_ratio] != 1.0
    q4_on = p[Param.quadrant_on] != 0.0
    ft_on = p[Param.truth_on] != 0.0
    inv_i_APA = 1.0 / p[Param.i_APA]
    inv_J_lump = 1.0 / p[Param.J_lump]

    phi_sw = s[State.phi_sw]
    w_sw = s[State.omega_sw]
    x_r = s[State.x_r]
    v_r = s[State.v_r]
    phi_ba = s[State.phi_ba]
    w_ba = s[State.omega_ba]
    phi_rot = s[State.phi_rot]
    w_rot = s[State.omega_rot]
    x_t = s[State.x_t]
    v_t = s[State.v_t]
    z = s[State.z]
    T_em = s[State.T_em]
    F_lc = s[State.F_lc]
    I_rob = s[State.I_rob]
    didx = int(s[State.delay_index])
    temp = s[State.temp]
    drift = (drift_factor(temp, p[Param.drift_alpha], p[Param.drift_temp_ref]) if p[Param.drift_on] != 0.0
             else 1.0)
    of_level = (p[Param.of_stribeck_on] != 0.0 or p[Param.of_load_on] != 0.0 or p[Param.of_mesh_on] != 0.0
                or p[Param.of_visc_on] != 0.0)
    visc = (viscous_factor(temp, p[Param.of_visc_coefficient], p[Param.of_visc_temp_ref])
            if p[Param.of_visc_on] != 0.0 else 1.0)
    n_visc = p[Param.truth_viscous_exponent] if ft_on else 1.0
    sigma2 = p[Param.sigma2] * visc
    rip_on = p[Param.ripple_on] != 0.0
    of_rip_on = p[Param.of_ripple_on] != 0.0
    hj_on = p[Param.of_joint_on] != 0.0
    F_h = s[State.F_hyst]

    P_f_sum = 0.0
    T_f = 0.0
    T_rob = 0.0
    F_ti = 0.0
    F_es = 0.0
    T_rip = 0.0
    for _ in range(n_sub):
        # motor torque path: delay line T_l, then first-order lag tau_em
        dbuf[didx & MASK] = T_dem
        T_del = dbuf[(didx - n_delay) & MASK]
        didx += 1
        T_em += p[Param.a_em] * (T_del - T_em)
        # linear motor force loop on the load cell (F_r = -F_lm in steady state)
        F_lc += p[Param.a_lm] * (-F_lm - F_lc)

        # coupling forces (2-mass: the rack is rigid on the rotor, the load acts on it directly)
        T_tb = c_sen * (phi_sw - i_pi * x_r) + b_sen * (w_sw - i_pi * v_r)
        F_sc = c_sc * (phi_ba * inv_i_sc - x_r) + b_sc * (w_ba * inv_i_sc - v_r)
        T_be = c_be * (phi_rot - i_be * phi_ba) + b_be * (w_rot - i_be * w_ba)
        if two_mass:
            F_ti = F_lc
        elif bl_on:
            half = 0.5 * lash_width(x_r, p[Param.backlash_lash], p[Param.backlash_x_width])
            F_ti = dead_band_force(x_r - x_t, v_r - v_t, half, c_ti, b_ti)
        elif hj_on:
            # semi-implicit Euler moved x_r - x_t by exactly (v_r - v_t) h in the last sub-step
            F_h = dahl_force(F_h, (v_r - v_t) * h, p[Param.of_joint_c_h], p[Param.of_joint_F_slip])
            F_ti = p[Param.of_joint_c_el] * (x_r - x_t) + F_h + b_ti * (v_r - v_t)
        else:
            F_ti = c_ti * (x_r - x_t) + b_ti * (v_r - v_t)
        F_es = 0.0
        if x_r > x_max:
            F_es = p[Param.k_es] * (x_r - x_max) + p[Param.b_es] * v_r
            if F_es < 0.0:
                F_es = 0.0
        elif x_r < -x_max:
            F_es = p[Param.k_es] * (x_r + x_max) + p[Param.b_es] * v_r
            if F_es > 0.0:
                F_es = 0.0

        # steering robot velocity loop
        if mode == 1:
            e = w_cmd - w_sw
            I_rob += p[Param.Ki] * e * h
            Tr = p[Param.T_robot_max]
            I_rob = min(max(I_rob, -Tr), Tr)
            T_rob = min(max(p[Param.Kp] * e + I_rob, -Tr), Tr)
        else:
            I_rob = 0.0
            T_rob = 0.0

        # friction (motor side, acting at the ball-screw nut or, mismatch, at the rotor), LuGre eq. (2)
        # with map eq. (3) (or the non-Table-2 truth's map)
        w_f = w_rot if w_f_rot else i_be * w_ba
        if fr_on:
            if ft_on:
                T_fs = alt_static_map(w_f, F_ti, p[Param.k0_pos], p[Param.k0_neg], p[Param.kw_pos],
                                      p[Param.kw_neg], p[Param.kr_pos], p[Param.kr_neg],
                                      p[Param.truth_viscous_exponent], p[Param.truth_stribeck_rise],
                                      p[Param.truth_stribeck_omega], p[Param.truth_stribeck_delta])
            else:
                T_fs = static_map(w_f, F_ti, p[Param.k0_pos], p[Param.k0_neg], p[Param.kw_pos],
                                  p[Param.kw_neg], p[Param.kr_pos], p[Param.kr_neg])
            if q4_on:
                T_fs += quadrant_load_extra(w_f, F_ti, p[Param.kr_pos], p[Param.kr_neg], p[Param.q1],
                                            p[Param.q2], p[Param.q3], p[Param.q4])
            if p[Param.load_quadratic_on] != 0.0:
                T_fs += load_quadratic(F_ti, p[Param.load_quadratic_dT_ref], p[Param.load_quadratic_F_ref])
            if p[Param.position_on] != 0.0:
                T_fs += position_friction(x_r, p[Param.position_dT_end], p[Param.position_exponent],
                                          p[Param.position_x_0], x_max)
            if p[Param.stribeck_on] != 0.0:
                T_fs = stribeck_level(T_fs, w_f, p[Param.stribeck_rise], p[Param.stribeck_omega_s])
            if of_level:
                T_fs += offform_level(w_f, F_ti, x_r, visc, n_visc, p)
            T_fs *= drift
            z_new = bristle_update(z, w_f, T_fs, p[Param.sigma0], h)
            T_f = friction_torque(z, z_new, w_f, h, p[Param.sigma0], p[Param.sigma1_0], p[Param.omega_sigma1],
                                  sigma2)
            z = z_new
        else:
            T_f = 0.0
        P_f_sum += abs(T_f * w_f)

        # the torque the motor applies (the ECU's T_em uses the nominal torque constant)
        T_act = T_em * p[Param.kt_ratio] if kt_on else T_em

        if rip_on:
            T_rip = ripple_torque(phi_rot, p[Param.ripple_amplitude], p[Param.ripple_order],
                                  p[Param.ripple_phase])
        if of_rip_on:
            T_rip = ((T_rip if rip_on else 0.0)
                     + fractional_ripple(phi_rot, T_act, p[Param.of_ripple_order], p[Param.of_ripple_amplitude],
                                         p[Param.of_ripple_per_torque], p[Param.of_ripple_phase],
                                         p[Param.of_ripple_amplitude_2], p[Param.of_ripple_phase_2]))

        # accelerations, then semi-implicit Euler
        a_sw = (T_rob - T_tb - b_sw * w_sw) * inv_J_sw
        w_sw += a_sw * h
        phi_sw += w_sw * h
        if two_mass:
            # eq. (1d) with the torsion bar: one rigid body J_1m (eq. 1b) on the motor side
            a_rot = (T_act + T_rip + i_pi * inv_i_APA * T_tb - (F_lc + F_es) * inv_i_APA - T_f) * inv_J_lump
            w_rot += a_rot * h
            phi_rot += w_rot * h
            x_r = phi_rot * inv_i_APA
            v_r = w_rot * inv_i_APA
            continue
        T_f_ba = 0.0 if f_rot else T_f
        T_f_rot = T_f if f_rot else 0.0
        a_r = (i_pi * T_tb + F_sc - F_ti - F_es) * inv_m_r
        a_ba = (i_be * (T_be - T_f_ba) - F_sc * inv_i_sc) * inv_J_ba
        a_rot = (T_act + T_rip - T_be - T_f_rot) * inv_J_rot
        a_t = (F_ti - F_lc) * inv_m_t
        v_r += a_r * h
        w_ba += a_ba * h
        w_rot += a_rot * h
        v_t += a_t * h
        x_r += v_r * h
        phi_ba += w_ba * h
        phi_rot += w_rot * h
        x_t += v_t * h
    if two_mass:  # the rigid chain's positions and speeds follow the rotor
        phi_ba, w_ba = phi_rot / i_be, w_rot / i_be
        x_t, v_t = x_r, v_r

    # thermal model over the tick (exact for the tick-mean loss)
    dt = n_sub * h
    P_cu = p[Param.P_cu_ref] * (T_em / p[Param.T_em_ref]) ** 2
    P = P_cu + P_f_sum / n_sub
    tau = p[Param.R_th] * p[Param.C_th]
    T_amb = p[Param.temp_ambient] + p[Param.ambient_rate] * (s[State.time] + 0.5 * dt)
    T_inf = T_amb + p[Param.R_th] * P
    temp = T_inf + (temp - T_inf) * math.exp(-dt / tau)

    s[State.phi_sw] = phi_sw
    s[State.omega_sw] = w_sw
    s[State.x_r] = x_r
    s[State.v_r] = v_r
    s[State.phi_ba] = phi_ba
    s[State.omega_ba] = w_ba
    s[State.phi_rot] = phi_rot
    s[State.omega_rot] = w_rot
    s[State.x_t] = x_t
    s[State.v_t] = v_t
    s[State.z] = z
    s[State.T_em] = T_em
    s[State.F_lc] = F_lc
    s[State.I_rob] = I_rob
    s[State.temp] = temp
    s[State.time] += dt
    s[State.delay_index] = float(didx & MASK)
    s[State.T_f] = T_f
    s[State.T_robot] = T_rob
    s[State.F_ti] = F_ti
    s[State.end_stop] = 1.0 if abs(x_r) > x_max else 0.0
    s[State.T_rip] = T_rip
    s[State.F_hyst] = F_h
    s[State.tick] += 1.0


@njit(cache=True)
def _truth(s, p, out):
    T_sen = p[Param.c_sen] * (s[State.phi_sw] - p[Param.i_pi] * s[State.x_r])
    T_em = s[State.T_em] * p[Param.kt_ratio]
    out[Truth.T_sen] = T_sen
    out[Truth.T_em] = T_em
    out[Truth.omega_rot] = s[State.omega_rot]
    out[Truth.phi_rot] = s[State.phi_rot]
    out[Truth.F_r] = s[State.F_lc]
    out[Truth.x_r] = s[State.x_r]
    out[Truth.delta_sw] = s[State.phi_sw]
    out[Truth.omega_sw] = s[State.omega_sw]
    out[Truth.temp] = s[State.temp]
    out[Truth.T_f] = s[State.T_f]
    out[Truth.end_stop] = s[State.end_stop]
    out[Truth.z] = s[State.z]
    out[Truth.x_t] = s[State.x_t]
    out[Truth.F_tie] = s[State.F_ti]
    out[Truth.T_robot] = s[State.T_robot]
    out[Truth.T_rip] = s[State.T_rip]
    out[Truth.omega_f] = (s[State.omega_rot] if p[Param.friction_at_rotor_on] != 0.0
                          else p[Param.i_be] * s[State.omega_ba])
    out[Truth.T_1m] = T_em + (p[Param.i_pi] / p[Param.i_APA]) * T_sen
    out[Truth.omega_ba] = s[State.omega_ba]
    out[Truth.t] = s[State.time]
    out[Truth.T_em_ecu] = s[State.T_em]
    out[Truth.T_belt] = (p[Param.c_be] * (s[State.phi_rot] - p[Param.i_be] * s[State.phi_ba])
                     + p[Param.b_be] * (s[State.omega_rot] - p[Param.i_be] * s[State.omega_ba]))


@njit(cache=True)
def _tick(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd, truth, hist, ss, sp, noise, raw, meas):
    """One engine tick: plant sub-steps, true values, sensor values."""
    _advance(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd)
    _truth(s, p, truth)
    for k in range(N_MEAS):
        raw[k] = truth[_MEAS_FROM_TRUTH[k]]
    sense_tick(raw, int(s[State.tick]) - 1, hist, ss, sp, noise, meas)


@njit(cache=True)
def _run(s, dbuf, p, n_sub, h, u, hist, ss, sp, noise, truth_out, meas_out):
    """Offline: one _tick per row of u = (T_em_demand, F_lm, robot_mode, omega_sw_cmd); the results
    go to the rows of truth_out (n, N_TRUTH) and meas_out (n, N_MEAS)."""
    raw = np.empty(N_MEAS)
    for i in range(u.shape[0]):
        _tick(s, dbuf, p, n_sub, h, u[i, 0], u[i, 1], int(u[i, 2]), u[i, 3], truth_out[i], hist, ss, sp,
              noise[i], raw, meas_out[i])


# ---------------------------------------------------------------------------------------------------
class Plant:
    """The simulated EPS plant. `step` advances the truth by dt with compiled sub-steps;
    `truth` gives the true values, `measure()` the sensor values of the last tick."""

    def __init__(self, cfg, seed: int = 0, dt: float = 1e-3):
        self.cfg = cfg
        self.seed = int(seed)
        self.dt = float(dt)
        self.n_sub = max(1, int(round(self.dt * cfg.plant.substep_hz)))
        self.h = self.dt / self.n_sub
        self._p = plant_params(cfg)
        self._sp = sensor_params(cfg, self.dt)
        self._s = initial_state(cfg)
        self._dbuf = np.zeros(NBUF)
        self._hist = np.zeros((HIST, N_ECU))
        self._ss = np.zeros(N_SS)
        self._noise = NoiseSource(self.seed)
        self._raw = np.zeros(N_MEAS)
        self._truth = np.zeros(N_TRUTH)
        self._meas = np.zeros(N_MEAS)
        _truth(self._s, self._p, self._truth)
        # before the first tick the sensors show the initial truth without noise
        self._meas[:] = self._truth[_MEAS_FROM_TRUTH]

    @property
    def t(self) -> float:
        return float(self._s[State.time])

    def step(self, dt: float, T_em_demand: float, F_lm: float, robot_mode: int, omega_sw_cmd: float) -> None:
        """Advance by dt (must equal the dt of the constructor, 1 ms by default).

        T_em_demand: motor torque asked for (Nm, motor side); F_lm: linear-motor force (N, + pushes
        the rack to +x_r); robot_mode: 0 released, 1 velocity loop on omega_sw_cmd (rad/s)."""
        if abs(dt - self.dt) > 1e-12:
            from epsrig.errors import EpsrigError

            raise EpsrigError(f"sim plant: step dt {dt} s differs from the plant tick {self.dt} s")
        if not (math.isfinite(T_em_demand) and math.isfinite(F_lm) and math.isfinite(omega_sw_cmd)):
            from epsrig.errors import EpsrigError

            raise EpsrigError(f"sim plant: non-finite input T_em_demand={T_em_demand} F_lm={F_lm} "
                              f"omega_sw_cmd={omega_sw_cmd}")
        _tick(self._s, self._dbuf, self._p, self.n_sub, self.h, float(T_em_demand), float(F_lm),
              int(robot_mode), float(omega_sw_cmd), self._truth, self._hist, self._ss, self._sp,
              self._noise.row(), self._raw, self._meas)

    @property
    def truth(self) -> dict[str, float]:
        """True values after the last step (T_sen, T_em, omega_rot, phi_rot, F_r, x_r, delta_sw,
        omega_sw, temp, T_f, end_stop, and internals: z, x_t, F_tie, T_robot, T_rip, omega_f, T_1m,
        T_em_ecu (what the ECU reports as T_em), T_belt)."""
        return dict(zip(TRUTH_NAMES, self._truth.tolist(), strict=True))

    @property
    def measured_array(self) -> np.ndarray:
        """The sensor values of the last tick in ``MEAS_NAMES`` order: the plant's own array, written
        in place by every `step` (read it, do not keep values from it)."""
        return self._meas

    def measured(self) -> list[float]:
        """The values of `measure()` in ``MEAS_NAMES`` order, without the dict (and without "t"): for
        a caller that reads a few of them by position every tick."""
        return self._meas.tolist()

    def measure(self, t: float | None = None) -> dict[str, float]:
        """Sensor values of the last tick (noise, quantisation, ECU filter delay). `t` is accepted for
        the world's convenience; the values are those of the latest completed tick."""
        out = dict(zip(MEAS_NAMES, self._meas.tolist(), strict=True))
        out["t"] = self.t
        return out


def simulate(cfg, T_em_demand, F_lm=0.0, robot_mode=0, omega_sw_cmd=0.0, seed: int = 0,
             dt: float = 1e-3) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Offline run of the same kernel over input arrays (one value per tick, scalars broadcast).

    Returns (truth, measured): dicts of arrays, truth keyed by TRUTH_NAMES, measured by MEAS_NAMES
    plus "t". Bit-identical to stepping `Plant(cfg, seed, dt)` with the same inputs."""
    T_em_demand = np.asarray(T_em_demand, dtype=np.float64)
    shape = np.broadcast_shapes(T_em_demand.shape, np.shape(F_lm), np.shape(robot_mode), np.shape(omega_sw_cmd))
    if len(shape) != 1:
        from epsrig.errors import EpsrigError

        raise EpsrigError(f"sim simulate: inputs must be 1-D arrays of ticks (or scalars), got shape {shape}")
    n = int(shape[0])
    u = np.empty((n, 4))
    u[:, 0] = np.broadcast_to(T_em_demand, n)
    u[:, 1] = np.broadcast_to(np.asarray(F_lm, dtype=np.float64), n)
    u[:, 2] = np.broadcast_to(np.asarray(robot_mode, dtype=np.float64), n)
    u[:, 3] = np.broadcast_to(np.asarray(omega_sw_cmd, dtype=np.float64), n)
    plant = Plant(cfg, seed, dt)
    noise = plant._noise.rows(n)
    truth = np.empty((n, N_TRUTH))
    meas = np.empty((n, N_MEAS))
    _run(plant._s, plant._dbuf, plant._p, plant.n_sub, plant.h, u, plant._hist, plant._ss, plant._sp, noise, truth,
         meas)
    # column views of the row-major result (no copy)
    tr = {name: truth[:, i] for i, name in enumerate(TRUTH_NAMES)}
    me = {name: meas[:, i] for i, name in enumerate(MEAS_NAMES)}
    me["t"] = tr["t"]
    return tr, me


# ---------------------------------------------------------------------------------------------------
# the plant kernels inline the kernels of these files: their cache must follow every one of them
bind_cache_to_sources((_advance, _truth, _tick, _run, _sense_run),
                      ("plant.py", "plant_layout.py", "lugre.py", "effects.py", "sensors.py", "mismatch.py",
                       "offform.py"),
                      os.path.dirname(os.path.abspath(__file__)))
