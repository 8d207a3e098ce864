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
from rig.sim.linear import LIN_OUTPUTS as LIN_OUTPUTS
from rig.sim.linear import frequency_response as frequency_response
from rig.sim.linear import linearise as linearise
from rig.sim.lugre import bristle_update, friction_torque, static_map
from rig.sim.mismatch import alt_static_map, quadrant_load_extra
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
# parameter vector layout
(P_J_SW, P_B_SW, P_C_SEN, P_B_SEN, P_I_PI, P_M_R, P_I_BE, P_I_SC, P_J_BA, P_J_ROT, P_C_BE, P_B_BE, P_C_SC,
 P_B_SC, P_M_T, P_C_TI, P_B_TI, P_T_EM_MAX, P_X_MAX, P_K_ES, P_B_ES, P_A_EM, P_A_LM, P_F_MAX, P_KP, P_KI,
 P_T_ROB_MAX, P_N_DELAY,
 P_FR_ON, P_K0P, P_K0N, P_KWP, P_KWN, P_KRP, P_KRN, P_SIGMA0, P_SIGMA1, P_OMEGA_S1, P_SIGMA2,
 P_STR_ON, P_STR_RISE, P_STR_OMEGA, P_POS_ON, P_POS_DT, P_POS_EXP, P_POS_X0, P_RIP_ON, P_RIP_AMP,
 P_RIP_ORDER, P_RIP_PHASE, P_DRIFT_ON, P_DRIFT_ALPHA, P_DRIFT_TREF, P_LQ_ON, P_LQ_DT, P_LQ_FREF,
 P_BL_ON, P_BL_LASH, P_BL_XW,
 P_C_TH, P_R_TH, P_P_CU_REF, P_T_EM_REF, P_TEMP_AMB, P_AMB_RATE, P_I_APA,
 # structural mismatch variants ([sim.mismatch])
 P_MM_2MASS, P_J_LUMP, P_MM_F_ROT, P_KT_RATIO, P_Q4_ON, P_Q1, P_Q2, P_Q3, P_Q4, P_FT_ON, P_FT_N,
 P_FT_RISE, P_FT_OMEGA, P_FT_DELTA, N_P) = range(81)

# state vector layout
(S_PHI_SW, S_W_SW, S_X_R, S_V_R, S_PHI_BA, S_W_BA, S_PHI_ROT, S_W_ROT, S_X_T, S_V_T, S_Z, S_T_EM, S_F_LC,
 S_I_ROB, S_TEMP, S_TIME, S_DIDX, S_T_F, S_T_ROB, S_F_TI, S_ES, S_T_RIP, S_TICK, N_S) = range(24)

NBUF = 1024  # motor delay line length in sub-steps (a power of two)
MASK = NBUF - 1

TRUTH_NAMES: tuple[str, ...] = (
    "T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw", "temp", "T_f",
    "end_stop", "z", "x_t", "F_tie", "T_robot", "T_rip", "omega_f", "T_1m", "omega_ba", "t", "T_em_ecu",
    "T_belt")
N_TRUTH = len(TRUTH_NAMES)
(T_T_SEN, T_T_EM, T_OMEGA_ROT, T_PHI_ROT, T_F_R, T_X_R, T_DELTA_SW, T_OMEGA_SW, T_TEMP, T_T_F, T_END_STOP,
 T_Z, T_X_T, T_F_TIE, T_T_ROBOT, T_T_RIP, T_OMEGA_F, T_T_1M, T_OMEGA_BA, T_T, T_T_EM_ECU,
 T_T_BELT) = range(N_TRUTH)
# the true quantity each sensor sees: the rack position sensor is the linear-motor encoder at the
# tie-rod end (x_t), so tie-rod compliance and lash lie between x_r (measured) and phi_rot / i_APA;
# the ECU reports T_em from the current with the nominal torque constant (T_em_ecu), while truth T_em
# is the torque the motor applies (they differ with mismatch.torque_constant)
MEAS_SOURCE: dict[str, str] = {n: n for n in MEAS_NAMES} | {"x_r": "x_t", "T_em": "T_em_ecu"}
_MEAS_FROM_TRUTH = np.array([TRUTH_NAMES.index(MEAS_SOURCE[n]) for n in MEAS_NAMES], dtype=np.int64)


def plant_params(cfg) -> np.ndarray:
    """Pack a SimConfig into the kernel's parameter vector (sub-step h = 1/substep_hz)."""
    pl, fr, e, m = cfg.plant, cfg.friction, cfg.effects, cfg.mismatch
    h = 1.0 / pl.substep_hz
    p = np.zeros(N_P)
    J_extra = e.inertia_error.ratio * pl.J_1m() if e.inertia_error.enabled else 0.0
    J_rot = pl.J_rot + J_extra
    ft = m.friction_truth
    if ft.enabled:  # the non-Table-2 truth replaces the [sim.friction] numbers
        fr = fr.model_copy(update={k: getattr(ft, k) for k in (
            "k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg", "sigma0", "sigma1_0",
            "omega_sigma1", "sigma2")})
    q = m.quadrant_friction
    vals = {
        P_J_SW: pl.J_sw, P_B_SW: pl.b_sw, P_C_SEN: pl.c_sen, P_B_SEN: pl.b_sen, P_I_PI: pl.i_pi,
        P_M_R: pl.m_r, P_I_BE: pl.i_be, P_I_SC: pl.i_sc(), P_J_BA: pl.J_ba, P_J_ROT: J_rot,
        P_C_BE: pl.c_be, P_B_BE: pl.b_be, P_C_SC: pl.c_sc, P_B_SC: pl.b_sc, P_M_T: pl.i_ti**2 * pl.J_wh,
        P_C_TI: pl.c_ti, P_B_TI: pl.b_ti, P_T_EM_MAX: pl.T_em_max, P_X_MAX: pl.x_r_max, P_K_ES: pl.k_es,
        P_B_ES: pl.b_es, P_A_EM: 1.0 - math.exp(-h / pl.tau_em),
        P_A_LM: 1.0 - math.exp(-h / cfg.linear_motor.tau_lm), P_F_MAX: cfg.linear_motor.F_max,
        P_KP: cfg.robot.Kp, P_KI: cfg.robot.Ki, P_T_ROB_MAX: cfg.robot.T_max,
        P_N_DELAY: float(round(pl.T_l / h)),
        P_FR_ON: float(fr.enabled), P_K0P: fr.k0_pos, P_K0N: fr.k0_neg, P_KWP: fr.kw_pos, P_KWN: fr.kw_neg,
        P_KRP: fr.kr_pos, P_KRN: fr.kr_neg, P_SIGMA0: fr.sigma0, P_SIGMA1: fr.sigma1_0,
        P_OMEGA_S1: fr.omega_sigma1, P_SIGMA2: fr.sigma2,
        P_STR_ON: float(e.stribeck.enabled), P_STR_RISE: e.stribeck.rise, P_STR_OMEGA: e.stribeck.omega_s,
        P_POS_ON: float(e.position_friction.enabled), P_POS_DT: e.position_friction.dT_end,
        P_POS_EXP: e.position_friction.exponent, P_POS_X0: e.position_friction.x_0,
        P_RIP_ON: float(e.rotor_angle_ripple.enabled), P_RIP_AMP: e.rotor_angle_ripple.amplitude,
        P_RIP_ORDER: float(e.rotor_angle_ripple.order), P_RIP_PHASE: e.rotor_angle_ripple.phase,
        P_DRIFT_ON: float(e.friction_drift.enabled), P_DRIFT_ALPHA: e.friction_drift.alpha,
        P_DRIFT_TREF: e.friction_drift.temp_ref,
        P_LQ_ON: float(e.load_quadratic.enabled), P_LQ_DT: e.load_quadratic.dT_ref,
        P_LQ_FREF: e.load_quadratic.F_ref,
        P_BL_ON: float(e.backlash.enabled), P_BL_LASH: e.backlash.lash, P_BL_XW: e.backlash.x_width,
        P_C_TH: cfg.temperature.C_th, P_R_TH: cfg.temperature.R_th, P_P_CU_REF: cfg.temperature.P_cu_ref,
        P_T_EM_REF: cfg.temperature.T_em_ref, P_TEMP_AMB: cfg.temperature.temp_ambient,
        P_AMB_RATE: cfg.temperature.ambient_rate, P_I_APA: pl.i_APA,
        P_MM_2MASS: float(m.two_mass.enabled), P_J_LUMP: pl.J_1m() + J_extra,
        P_MM_F_ROT: float(m.friction_at_rotor.enabled),
        P_KT_RATIO: 1.0 + m.torque_constant.error if m.torque_constant.enabled else 1.0,
        P_Q4_ON: float(q.enabled), P_Q1: q.q1, P_Q2: q.q2, P_Q3: q.q3, P_Q4: q.q4,
        P_FT_ON: float(ft.enabled), P_FT_N: ft.viscous_exponent, P_FT_RISE: ft.stribeck_rise,
        P_FT_OMEGA: ft.stribeck_omega, P_FT_DELTA: ft.stribeck_delta,
    }
    for k, v in vals.items():
        p[k] = v
    return p


def initial_state(cfg) -> np.ndarray:
    s = np.zeros(N_S)
    s[S_TEMP] = cfg.temperature.temp_initial
    return s


# ---------------------------------------------------------------------------------------------------
@njit(cache=True, fastmath=True)
def _advance(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd):
    """n_sub sub-steps of length h with the tick's inputs held; updates s and dbuf in place."""
    # inputs, saturated by the devices
    Tmax = p[P_T_EM_MAX]
    T_dem = min(max(T_dem, -Tmax), Tmax)
    Fmax = p[P_F_MAX]
    F_lm = min(max(F_lm, -Fmax), Fmax)
    n_delay = int(p[P_N_DELAY])

    inv_J_sw = 1.0 / p[P_J_SW]
    c_sen = p[P_C_SEN]
    b_sen = p[P_B_SEN]
    i_pi = p[P_I_PI]
    inv_m_r = 1.0 / p[P_M_R]
    i_be = p[P_I_BE]
    inv_i_sc = 1.0 / p[P_I_SC]
    inv_J_ba = 1.0 / p[P_J_BA]
    inv_J_rot = 1.0 / p[P_J_ROT]
    c_be = p[P_C_BE]
    b_be = p[P_B_BE]
    c_sc = p[P_C_SC]
    b_sc = p[P_B_SC]
    inv_m_t = 1.0 / p[P_M_T]
    c_ti = p[P_C_TI]
    b_ti = p[P_B_TI]
    x_max = p[P_X_MAX]
    b_sw = p[P_B_SW]
    fr_on = p[P_FR_ON] != 0.0
    bl_on = p[P_BL_ON] != 0.0
    two_mass = p[P_MM_2MASS] != 0.0
    f_rot = p[P_MM_F_ROT] != 0.0
    w_f_rot = f_rot or two_mass  # 2-mass: the nut is the rotor (its own speed is set per tick only)
    kt_on = p[P_KT_RATIO] != 1.0
    q4_on = p[P_Q4_ON] != 0.0
    ft_on = p[P_FT_ON] != 0.0
    inv_i_APA = 1.0 / p[P_I_APA]
    inv_J_lump = 1.0 / p[P_J_LUMP]

    phi_sw = s[S_PHI_SW]
    w_sw = s[S_W_SW]
    x_r = s[S_X_R]
    v_r = s[S_V_R]
    phi_ba = s[S_PHI_BA]
    w_ba = s[S_W_BA]
    phi_rot = s[S_PHI_ROT]
    w_rot = s[S_W_ROT]
    x_t = s[S_X_T]
    v_t = s[S_V_T]
    z = s[S_Z]
    T_em = s[S_T_EM]
    F_lc = s[S_F_LC]
    I_rob = s[S_I_ROB]
    didx = int(s[S_DIDX])
    temp = s[S_TEMP]
    drift = drift_factor(temp, p[P_DRIFT_ALPHA], p[P_DRIFT_TREF]) if p[P_DRIFT_ON] != 0.0 else 1.0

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
        T_em += p[P_A_EM] * (T_del - T_em)
        # linear motor force loop on the load cell (F_r = -F_lm in steady state)
        F_lc += p[P_A_LM] * (-F_lm - F_lc)

        # coupling forces (2-mass: the rack is rigid on the rotor, the load acts on it directly)
        T_tb = c_sen * (phi_sw - i_pi * x_r) + b_sen * (w_sw - i_pi * v_r)
        F_sc = c_sc * (phi_ba * inv_i_sc - x_r) + b_sc * (w_ba * inv_i_sc - v_r)
        T_be = c_be * (phi_rot - i_be * phi_ba) + b_be * (w_rot - i_be * w_ba)
        if two_mass:
            F_ti = F_lc
        elif bl_on:
            half = 0.5 * lash_width(x_r, p[P_BL_LASH], p[P_BL_XW])
            F_ti = dead_band_force(x_r - x_t, v_r - v_t, half, c_ti, b_ti)
        else:
            F_ti = c_ti * (x_r - x_t) + b_ti * (v_r - v_t)
        F_es = 0.0
        if x_r > x_max:
            F_es = p[P_K_ES] * (x_r - x_max) + p[P_B_ES] * v_r
            if F_es < 0.0:
                F_es = 0.0
        elif x_r < -x_max:
            F_es = p[P_K_ES] * (x_r + x_max) + p[P_B_ES] * v_r
            if F_es > 0.0:
                F_es = 0.0

        # steering robot velocity loop
        if mode == 1:
            e = w_cmd - w_sw
            I_rob += p[P_KI] * e * h
            Tr = p[P_T_ROB_MAX]
            I_rob = min(max(I_rob, -Tr), Tr)
            T_rob = min(max(p[P_KP] * e + I_rob, -Tr), Tr)
        else:
            I_rob = 0.0
            T_rob = 0.0

        # friction (motor side, acting at the ball-screw nut or, mismatch, at the rotor), LuGre eq. (2)
        # with map eq. (3) (or the non-Table-2 truth's map)
        w_f = w_rot if w_f_rot else i_be * w_ba
        if fr_on:
            if ft_on:
                T_fs = alt_static_map(w_f, F_ti, p[P_K0P], p[P_K0N], p[P_KWP], p[P_KWN], p[P_KRP], p[P_KRN],
                                      p[P_FT_N], p[P_FT_RISE], p[P_FT_OMEGA], p[P_FT_DELTA])
            else:
                T_fs = static_map(w_f, F_ti, p[P_K0P], p[P_K0N], p[P_KWP], p[P_KWN], p[P_KRP], p[P_KRN])
            if q4_on:
                T_fs += quadrant_load_extra(w_f, F_ti, p[P_KRP], p[P_KRN], p[P_Q1], p[P_Q2], p[P_Q3], p[P_Q4])
            if p[P_LQ_ON] != 0.0:
                T_fs += load_quadratic(F_ti, p[P_LQ_DT], p[P_LQ_FREF])
            if p[P_POS_ON] != 0.0:
                T_fs += position_friction(x_r, p[P_POS_DT], p[P_POS_EXP], p[P_POS_X0], x_max)
            if p[P_STR_ON] != 0.0:
                T_fs = stribeck_level(T_fs, w_f, p[P_STR_RISE], p[P_STR_OMEGA])
            T_fs *= drift
            z_new = bristle_update(z, w_f, T_fs, p[P_SIGMA0], h)
            T_f = friction_torque(z, z_new, w_f, h, p[P_SIGMA0], p[P_SIGMA1], p[P_OMEGA_S1], p[P_SIGMA2])
            z = z_new
        else:
            T_f = 0.0
        P_f_sum += abs(T_f * w_f)

        if p[P_RIP_ON] != 0.0:
            T_rip = ripple_torque(phi_rot, p[P_RIP_AMP], p[P_RIP_ORDER], p[P_RIP_PHASE])

        # the torque the motor applies (the ECU's T_em uses the nominal torque constant)
        T_act = T_em * p[P_KT_RATIO] if kt_on else T_em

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
    P_cu = p[P_P_CU_REF] * (T_em / p[P_T_EM_REF]) ** 2
    P = P_cu + P_f_sum / n_sub
    tau = p[P_R_TH] * p[P_C_TH]
    T_amb = p[P_TEMP_AMB] + p[P_AMB_RATE] * (s[S_TIME] + 0.5 * dt)
    T_inf = T_amb + p[P_R_TH] * P
    temp = T_inf + (temp - T_inf) * math.exp(-dt / tau)

    s[S_PHI_SW] = phi_sw
    s[S_W_SW] = w_sw
    s[S_X_R] = x_r
    s[S_V_R] = v_r
    s[S_PHI_BA] = phi_ba
    s[S_W_BA] = w_ba
    s[S_PHI_ROT] = phi_rot
    s[S_W_ROT] = w_rot
    s[S_X_T] = x_t
    s[S_V_T] = v_t
    s[S_Z] = z
    s[S_T_EM] = T_em
    s[S_F_LC] = F_lc
    s[S_I_ROB] = I_rob
    s[S_TEMP] = temp
    s[S_TIME] += dt
    s[S_DIDX] = float(didx & MASK)
    s[S_T_F] = T_f
    s[S_T_ROB] = T_rob
    s[S_F_TI] = F_ti
    s[S_ES] = 1.0 if abs(x_r) > x_max else 0.0
    s[S_T_RIP] = T_rip
    s[S_TICK] += 1.0


@njit(cache=True)
def _truth(s, p, out):
    T_sen = p[P_C_SEN] * (s[S_PHI_SW] - p[P_I_PI] * s[S_X_R])
    T_em = s[S_T_EM] * p[P_KT_RATIO]
    out[T_T_SEN] = T_sen
    out[T_T_EM] = T_em
    out[T_OMEGA_ROT] = s[S_W_ROT]
    out[T_PHI_ROT] = s[S_PHI_ROT]
    out[T_F_R] = s[S_F_LC]
    out[T_X_R] = s[S_X_R]
    out[T_DELTA_SW] = s[S_PHI_SW]
    out[T_OMEGA_SW] = s[S_W_SW]
    out[T_TEMP] = s[S_TEMP]
    out[T_T_F] = s[S_T_F]
    out[T_END_STOP] = s[S_ES]
    out[T_Z] = s[S_Z]
    out[T_X_T] = s[S_X_T]
    out[T_F_TIE] = s[S_F_TI]
    out[T_T_ROBOT] = s[S_T_ROB]
    out[T_T_RIP] = s[S_T_RIP]
    out[T_OMEGA_F] = s[S_W_ROT] if p[P_MM_F_ROT] != 0.0 else p[P_I_BE] * s[S_W_BA]
    out[T_T_1M] = T_em + (p[P_I_PI] / p[P_I_APA]) * T_sen
    out[T_OMEGA_BA] = s[S_W_BA]
    out[T_T] = s[S_TIME]
    out[T_T_EM_ECU] = s[S_T_EM]
    out[T_T_BELT] = (p[P_C_BE] * (s[S_PHI_ROT] - p[P_I_BE] * s[S_PHI_BA])
                     + p[P_B_BE] * (s[S_W_ROT] - p[P_I_BE] * s[S_W_BA]))


@njit(cache=True)
def _tick(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd, truth, hist, ss, sp, noise, raw, meas):
    """One engine tick: plant sub-steps, true values, sensor values."""
    _advance(s, dbuf, p, n_sub, h, T_dem, F_lm, mode, w_cmd)
    _truth(s, p, truth)
    for k in range(N_MEAS):
        raw[k] = truth[_MEAS_FROM_TRUTH[k]]
    sense_tick(raw, int(s[S_TICK]) - 1, hist, ss, sp, noise, meas)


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
        return float(self._s[S_TIME])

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
                      ("plant.py", "lugre.py", "effects.py", "sensors.py", "mismatch.py"),
                      os.path.dirname(os.path.abspath(__file__)))
