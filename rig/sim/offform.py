"""Compiled kernels of the off-form truths (`[sim.offform]`, rig/sim/offform_config.py).

The plant (`rig/sim/plant.py`) calls the friction, ripple and joint kernels in its sub-step, the
sensor path (`rig/sim/sensors.py`) the torque low-pass per tick; with every truth off none of them
runs. Like the rest of rig/sim this is "the real world": it imports neither the estimator, the
effect library nor the identification.
"""

from __future__ import annotations

import math

from numba import njit

from rig.sim.plant_layout import Param


@njit(cache=True, inline="always")
def stretched_rise(omega, rise, omega_s, delta):
    """Breakaway level above Coulomb (Nm) at speed omega (rad/s): rise exp(-|omega/omega_s|^delta)."""
    return rise * math.exp(-((abs(omega) / omega_s) ** delta))


@njit(cache=True, inline="always")
def fractional_ripple(phi_rot, T_em, order, amplitude, per_torque, phase, amplitude_2, phase_2):
    """Ripple torque on the rotor (Nm) at a non-integer `order` of phi_rot (rad), its amplitude
    growing with the applied motor torque T_em (Nm), plus the 2nd harmonic."""
    a = order * phi_rot
    return ((amplitude + per_torque * T_em) * math.sin(a + phase)
            + amplitude_2 * math.sin(2.0 * a + phase_2))


@njit(cache=True, inline="always")
def sublinear_load(F, dT_ref, F_ref, exponent):
    """Extra friction level (Nm) of Hertzian contact area: dT_ref (|F| / F_ref)^exponent, F in N."""
    return dT_ref * (abs(F) / F_ref) ** exponent


@njit(cache=True, inline="always")
def viscous_factor(temp, coefficient, temp_ref):
    """Scale of the viscous friction at temperature temp (degC): 1 - c (temp - temp_ref), floored at
    0.05 (the linear law is a first-order expansion; grease never loses its viscosity)."""
    f = 1.0 - coefficient * (temp - temp_ref)
    return f if f > 0.05 else 0.05


@njit(cache=True, inline="always")
def viscous_term(omega, kw_pos, kw_neg, n):
    """The viscous part of the static map (Nm): kw |omega|^n per direction (n = 1: eq. 3)."""
    a = abs(omega) if n == 1.0 else abs(omega) ** n
    return kw_pos * a if omega >= 0.0 else kw_neg * a


@njit(cache=True, inline="always")
def mesh_level(x_r, amplitude, k_mesh, phase):
    """Friction level change (Nm) of the pinion mesh at rack position x_r (m); k_mesh = 2 pi / pitch
    (rad/m) = i_pi * teeth."""
    return amplitude * math.sin(k_mesh * x_r + phase)


@njit(cache=True, inline="always")
def dahl_force(F_h, dd, c_h, F_slip):
    """Force (N) of the Dahl micro-slip element after a joint displacement increment dd (m): the exact
    solution of dF_h/dd = c_h (1 - F_h / F_slip sign(dd)) over dd, which never overshoots
    +-F_slip (stable for any step)."""
    if dd == 0.0:
        return F_h
    s = math.copysign(F_slip, dd)
    a = c_h * abs(dd) / F_slip
    if a > 50.0:  # exp(-50) < 2e-22: saturated within the step
        return s
    return s + (F_h - s) * math.exp(-a)


def lowpass1_coeffs(tau: float, dt: float) -> tuple[float, float, float]:
    """(b0, b1, p) of the first-order low-pass 1/(1 + s tau) sampled every dt, exact for an input
    that is linear between the samples: y[n] = p y[n-1] + b0 x[n] + b1 x[n-1], p = exp(-dt/tau).
    (With x = x0 + (x1 - x0) t/dt the solution of tau y' = x - y is x(t) - tau (x1 - x0)/dt plus a
    decaying exp(-t/tau) term, which gives these b.) DC gain b0 + b1 = 1 - p, i.e. 1."""
    p = math.exp(-dt / tau)
    g = tau / dt * (1.0 - p)
    return 1.0 - g, g - p, p


@njit(cache=True, inline="always")
def lowpass1_step(x, z, k, b0, b1, p):
    """One sample of the first-order low-pass; z[k] is its output, z[k + 1] the previous input."""
    y = p * z[k] + b0 * x + b1 * z[k + 1]
    z[k] = y
    z[k + 1] = x
    return y


@njit(cache=True, inline="always")
def offform_level(w_f, F, x_r, visc, n_visc, p):
    """What the off-form friction truths add to the static level T_fs (Nm) at friction speed w_f,
    load F and rack position x_r; visc: the viscous scale at this tick's temperature."""
    dT = 0.0
    if p[Param.of_stribeck_on] != 0.0:
        dT += stretched_rise(w_f, p[Param.of_stribeck_rise], p[Param.of_stribeck_omega_s], p[Param.of_stribeck_delta])
    if p[Param.of_load_on] != 0.0:
        dT += sublinear_load(F, p[Param.of_load_dT_ref], p[Param.of_load_F_ref], p[Param.of_load_exponent])
    if p[Param.of_mesh_on] != 0.0:
        dT += mesh_level(x_r, p[Param.of_mesh_amplitude], p[Param.of_mesh_k], p[Param.of_mesh_phase])
    if p[Param.of_visc_on] != 0.0:
        dT += (visc - 1.0) * viscous_term(w_f, p[Param.kw_pos], p[Param.kw_neg], n_visc)
    return dT
