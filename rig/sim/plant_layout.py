"""The vector layouts of the plant kernels (rig/sim/plant.py), each one ordered tuple of names: the
parameter vector, the state vector and the true values.

The indices are derived from the tuples (an `IntEnum` per layout, ``Param.J_sw == 0`` ...), so a
name is written once and the kernels read ``p[Param.J_sw]``: numba takes the members as
compile-time constants. `plant_params` fills the parameter vector from a `SimConfig` by name.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

PARAM_NAMES: tuple[str, ...] = (
    # mechanics (paper Fig. 2 / Table 1), motor path, end stops, linear motor, robot loop
    "J_sw", "b_sw", "c_sen", "b_sen", "i_pi", "m_r", "i_be", "i_sc", "J_ba", "J_rot", "c_be", "b_be", "c_sc",
    "b_sc", "m_t", "c_ti", "b_ti", "T_em_max", "x_r_max", "k_es", "b_es", "a_em", "a_lm", "F_max", "Kp", "Ki",
    "T_robot_max", "n_delay",
    # friction: the eq. (3) map and LuGre eq. (2)
    "friction_on", "k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg", "sigma0", "sigma1_0",
    "omega_sigma1", "sigma2",
    # hidden effects ([sim.effects])
    "stribeck_on", "stribeck_rise", "stribeck_omega_s", "position_on", "position_dT_end", "position_exponent",
    "position_x_0", "ripple_on", "ripple_amplitude", "ripple_order", "ripple_phase", "drift_on",
    "drift_alpha",
    "drift_temp_ref", "load_quadratic_on", "load_quadratic_dT_ref", "load_quadratic_F_ref", "backlash_on",
    "backlash_lash", "backlash_x_width",
    # thermal model
    "C_th", "R_th", "P_cu_ref", "T_em_ref", "temp_ambient", "ambient_rate", "i_APA",
    # structural mismatch variants ([sim.mismatch])
    "two_mass_on", "J_lump", "friction_at_rotor_on", "kt_ratio", "quadrant_on", "q1", "q2", "q3", "q4",
    "truth_on", "truth_viscous_exponent", "truth_stribeck_rise", "truth_stribeck_omega",
    "truth_stribeck_delta",
    # off-form truths ([sim.offform], rig/sim/offform_config.py)
    "of_stribeck_on", "of_stribeck_rise", "of_stribeck_omega_s", "of_stribeck_delta", "of_ripple_on",
    "of_ripple_order", "of_ripple_amplitude", "of_ripple_per_torque", "of_ripple_phase", "of_ripple_amplitude_2",
    "of_ripple_phase_2", "of_load_on", "of_load_dT_ref", "of_load_F_ref", "of_load_exponent", "of_visc_on",
    "of_visc_coefficient", "of_visc_temp_ref", "of_joint_on", "of_joint_c_el", "of_joint_c_h", "of_joint_F_slip",
    "of_mesh_on", "of_mesh_amplitude", "of_mesh_k", "of_mesh_phase",
)
Param = IntEnum("Param", PARAM_NAMES, start=0)
N_P = len(PARAM_NAMES)

STATE_NAMES: tuple[str, ...] = (
    # the dynamic states (positions and speeds of the five masses, bristle state, lags, integrator)
    "phi_sw", "omega_sw", "x_r", "v_r", "phi_ba", "omega_ba", "phi_rot", "omega_rot", "x_t", "v_t", "z",
    "T_em",
    "F_lc", "I_rob", "temp",
    # bookkeeping and the last sub-step's internals
    "time", "delay_index", "T_f", "T_robot", "F_ti", "end_stop", "T_rip", "tick",
    # the Dahl element's force of the off-form hysteretic joint
    "F_hyst",
)
State = IntEnum("State", STATE_NAMES, start=0)
N_S = len(STATE_NAMES)

TRUTH_NAMES: tuple[str, ...] = (
    "T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw", "temp", "T_f",
    "end_stop", "z", "x_t", "F_tie", "T_robot", "T_rip", "omega_f", "T_1m", "omega_ba", "t", "T_em_ecu",
    "T_belt")
Truth = IntEnum("Truth", TRUTH_NAMES, start=0)
N_TRUTH = len(TRUTH_NAMES)


def plant_params(cfg) -> np.ndarray:
    """Pack a SimConfig into the kernel's parameter vector (sub-step h = 1/substep_hz)."""
    pl, fr, e, m = cfg.plant, cfg.friction, cfg.effects, cfg.mismatch
    h = 1.0 / pl.substep_hz
    J_extra = e.inertia_error.ratio * pl.J_1m() if e.inertia_error.enabled else 0.0
    ft = m.friction_truth
    if ft.enabled:  # the non-Table-2 truth replaces the [sim.friction] numbers
        fr = fr.model_copy(update={k: getattr(ft, k) for k in (
            "k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg", "sigma0", "sigma1_0",
            "omega_sigma1", "sigma2")})
    q, lm, rob, th = m.quadrant_friction, cfg.linear_motor, cfg.robot, cfg.temperature
    vals = {
        "J_sw": pl.J_sw, "b_sw": pl.b_sw, "c_sen": pl.c_sen, "b_sen": pl.b_sen, "i_pi": pl.i_pi,
        "m_r": pl.m_r, "i_be": pl.i_be, "i_sc": pl.i_sc(), "J_ba": pl.J_ba, "J_rot": pl.J_rot + J_extra,
        "c_be": pl.c_be, "b_be": pl.b_be, "c_sc": pl.c_sc, "b_sc": pl.b_sc, "m_t": pl.i_ti**2 * pl.J_wh,
        "c_ti": pl.c_ti, "b_ti": pl.b_ti, "T_em_max": pl.T_em_max, "x_r_max": pl.x_r_max, "k_es": pl.k_es,
        "b_es": pl.b_es, "a_em": 1.0 - math.exp(-h / pl.tau_em), "a_lm": 1.0 - math.exp(-h / lm.tau_lm),
        "F_max": lm.F_max, "Kp": rob.Kp, "Ki": rob.Ki, "T_robot_max": rob.T_max,
        "n_delay": float(round(pl.T_l / h)), "friction_on": float(fr.enabled), "k0_pos": fr.k0_pos,
        "k0_neg": fr.k0_neg, "kw_pos": fr.kw_pos, "kw_neg": fr.kw_neg, "kr_pos": fr.kr_pos,
        "kr_neg": fr.kr_neg, "sigma0": fr.sigma0, "sigma1_0": fr.sigma1_0, "omega_sigma1": fr.omega_sigma1,
        "sigma2": fr.sigma2, "stribeck_on": float(e.stribeck.enabled), "stribeck_rise": e.stribeck.rise,
        "stribeck_omega_s": e.stribeck.omega_s, "position_on": float(e.position_friction.enabled),
        "position_dT_end": e.position_friction.dT_end, "position_exponent": e.position_friction.exponent,
        "position_x_0": e.position_friction.x_0, "ripple_on": float(e.rotor_angle_ripple.enabled),
        "ripple_amplitude": e.rotor_angle_ripple.amplitude,
        "ripple_order": float(e.rotor_angle_ripple.order), "ripple_phase": e.rotor_angle_ripple.phase,
        "drift_on": float(e.friction_drift.enabled), "drift_alpha": e.friction_drift.alpha,
        "drift_temp_ref": e.friction_drift.temp_ref, "load_quadratic_on": float(e.load_quadratic.enabled),
        "load_quadratic_dT_ref": e.load_quadratic.dT_ref, "load_quadratic_F_ref": e.load_quadratic.F_ref,
        "backlash_on": float(e.backlash.enabled), "backlash_lash": e.backlash.lash,
        "backlash_x_width": e.backlash.x_width, "C_th": th.C_th, "R_th": th.R_th, "P_cu_ref": th.P_cu_ref,
        "T_em_ref": th.T_em_ref, "temp_ambient": th.temp_ambient, "ambient_rate": th.ambient_rate,
        "i_APA": pl.i_APA, "two_mass_on": float(m.two_mass.enabled), "J_lump": pl.J_1m() + J_extra,
        "friction_at_rotor_on": float(m.friction_at_rotor.enabled),
        "kt_ratio": 1.0 + m.torque_constant.error if m.torque_constant.enabled else 1.0,
        "quadrant_on": float(q.enabled), "q1": q.q1, "q2": q.q2, "q3": q.q3, "q4": q.q4,
        "truth_on": float(ft.enabled), "truth_viscous_exponent": ft.viscous_exponent,
        "truth_stribeck_rise": ft.stribeck_rise, "truth_stribeck_omega": ft.stribeck_omega,
        "truth_stribeck_delta": ft.stribeck_delta,
    } | _offform_params(cfg)
    return np.array([vals[n] for n in PARAM_NAMES], dtype=np.float64)


def _offform_params(cfg) -> dict[str, float]:
    """The `[sim.offform]` part of the parameter vector (the joint's two stiffnesses split c_ti)."""
    o, c_ti = cfg.offform, cfg.plant.c_ti
    st, rp, ld, vt, hj, mf = (o.stribeck_stretched, o.ripple_fractional, o.load_sublinear, o.viscous_temperature,
                              o.hysteretic_joint, o.mesh_friction)
    return {
        "of_stribeck_on": float(st.enabled), "of_stribeck_rise": st.rise, "of_stribeck_omega_s": st.omega_s,
        "of_stribeck_delta": st.delta, "of_ripple_on": float(rp.enabled), "of_ripple_order": rp.order,
        "of_ripple_amplitude": rp.amplitude, "of_ripple_per_torque": rp.per_torque, "of_ripple_phase": rp.phase,
        "of_ripple_amplitude_2": rp.amplitude_2, "of_ripple_phase_2": rp.phase_2, "of_load_on": float(ld.enabled),
        "of_load_dT_ref": ld.dT_ref, "of_load_F_ref": ld.F_ref, "of_load_exponent": ld.exponent,
        "of_visc_on": float(vt.enabled), "of_visc_coefficient": vt.coefficient, "of_visc_temp_ref": vt.temp_ref,
        "of_joint_on": float(hj.enabled), "of_joint_c_el": (1.0 - hj.share) * c_ti, "of_joint_c_h": hj.share * c_ti,
        "of_joint_F_slip": hj.F_slip, "of_mesh_on": float(mf.enabled), "of_mesh_amplitude": mf.amplitude,
        "of_mesh_k": cfg.plant.i_pi * mf.teeth, "of_mesh_phase": mf.phase,
    }


def initial_state(cfg) -> np.ndarray:
    s = np.zeros(N_S)
    s[State.temp] = cfg.temperature.temp_initial
    return s
