"""Linear model of the simulated plant's ODE (friction off, motor delay T_l = 0, end stops not touched),
read off the compiled kernel of rig/sim/plant.py by finite differences."""

from __future__ import annotations

import math

import numpy as np

from rig.sim.plant import NBUF, _advance, _truth
from rig.sim.plant_layout import N_TRUTH, STATE_NAMES, TRUTH_NAMES, Param, State, initial_state, plant_params

LIN_OUTPUTS: tuple[str, ...] = ("phi_rot", "omega_rot", "T_1m", "F_r", "T_sen", "x_r")
_H_LIN = 1e-8  # s: sub-step used to read the ODE right-hand side off the compiled kernel


#: the dynamic states of the plant ODE, each with its finite-difference perturbation (small enough
#: that neither the end stops nor the robot torque limit are reached)
_DYNAMIC_STATES: dict[str, float] = {
    "phi_sw": 1e-3, "omega_sw": 1e-2, "x_r": 1e-6, "v_r": 1e-4, "phi_ba": 1e-3, "omega_ba": 1e-2,
    "phi_rot": 1e-3, "omega_rot": 1e-2, "x_t": 1e-6, "v_t": 1e-4, "T_em": 1e-3, "F_lc": 1.0, "I_rob": 1e-3}
#: mismatch.two_mass: wheel, rotor, motor lag, force loop, robot integrator (the rigid chain follows
#: the rotor)
_TWO_MASS_STATES = ("phi_sw", "omega_sw", "phi_rot", "omega_rot", "T_em", "F_lc", "I_rob")


def _dyn_states(two_mass: bool) -> list[int]:
    """The state vector indices of the dynamic states."""
    return [State[n] for n in (_TWO_MASS_STATES if two_mass else _DYNAMIC_STATES)]


def linearise(cfg, robot_mode: int = 0):
    """Continuous-time linear model dx/dt = A x + B u, y = C x of the plant ODE, obtained by finite
    differences of the compiled kernel `rig.sim.plant._advance` itself (one sub-step of 10 ns:
    (x(h) - x)/h is the right-hand side to O(h)), so it checks the code rather than a re-derivation.

    The plant is linear once friction is off, the motor delay is zero (a pure delay does not change
    the T_1m -> phi_rot relation), the end stops and the robot torque limit are not reached and
    backlash is off. x = the 13 dynamic states (7 with mismatch.two_mass: wheel, rotor, motor lag,
    force loop, robot integrator), u = (T_em_demand, F_lm), y = LIN_OUTPUTS."""
    cfg = cfg.model_copy(deep=True)
    cfg.friction.enabled = False
    cfg.plant.T_l = 0.0
    cfg.effects.backlash.enabled = False
    cfg.effects.rotor_angle_ripple.enabled = False
    cfg.offform.ripple_fractional.enabled = False
    # the Dahl element's small-signal stiffness is c_ti: the linear joint is its linearisation
    cfg.offform.hysteretic_joint.enabled = False
    p = plant_params(cfg)
    h = _H_LIN
    p[Param.a_em] = -math.expm1(-h / cfg.plant.tau_em)
    p[Param.a_lm] = -math.expm1(-h / cfg.linear_motor.tau_lm)
    two_mass = cfg.mismatch.two_mass.enabled
    dyn = _dyn_states(two_mass)
    nx = len(dyn)
    S = State

    def state(x):
        s = initial_state(cfg)
        s[dyn] = x
        if two_mass:  # the rigid chain follows the rotor
            s[S.x_r] = s[S.x_t] = s[S.phi_rot] / p[Param.i_APA]
            s[S.v_r] = s[S.v_t] = s[S.omega_rot] / p[Param.i_APA]
            s[S.phi_ba], s[S.omega_ba] = s[S.phi_rot] / p[Param.i_be], s[S.omega_rot] / p[Param.i_be]
        return s

    def rhs(x, u):
        s = state(x)
        _advance(s, np.zeros(NBUF), p, 1, h, u[0], u[1], robot_mode, 0.0)
        return (s[dyn] - x) / h

    def out(x):
        y = np.zeros(N_TRUTH)
        _truth(state(x), p, y)
        return np.array([y[TRUTH_NAMES.index(n)] for n in LIN_OUTPUTS])

    scale = np.array([_DYNAMIC_STATES[STATE_NAMES[k]] for k in dyn])
    x0 = np.zeros(nx)
    f0 = rhs(x0, (0.0, 0.0))
    y0 = out(x0)
    A = np.empty((nx, nx))
    C = np.empty((len(LIN_OUTPUTS), nx))
    for k in range(nx):
        e = np.zeros(nx)
        e[k] = scale[k]
        A[:, k] = (rhs(e, (0.0, 0.0)) - f0) / scale[k]
        C[:, k] = (out(e) - y0) / scale[k]
    B = np.empty((nx, 2))
    B[:, 0] = (rhs(x0, (1e-3, 0.0)) - f0) / 1e-3
    B[:, 1] = (rhs(x0, (0.0, 1.0)) - f0) / 1.0
    return A, B, C


def frequency_response(cfg, freqs, robot_mode: int = 0) -> dict[str, np.ndarray]:
    """Complex frequency responses of the linearised plant ODE from the motor torque demand to each of
    LIN_OUTPUTS, and `G_T1m_phi` = phi_rot / T_1m (rad/Nm), the quantity of the paper's 1-mass model:
    1 / (J_1m s^2) by eq. (1d) with F_r = 0 (linear motor holding zero force)."""
    A, B, C = linearise(cfg, robot_mode)
    out = {n: np.empty(len(freqs), dtype=complex) for n in LIN_OUTPUTS}
    I = np.eye(A.shape[0])
    for i, f in enumerate(np.asarray(freqs, dtype=float)):
        g = C @ np.linalg.solve(1j * 2 * np.pi * f * I - A, B[:, 0])
        for k, n in enumerate(LIN_OUTPUTS):
            out[n][i] = g[k]
    out["G_T1m_phi"] = out["phi_rot"] / out["T_1m"]
    return out
