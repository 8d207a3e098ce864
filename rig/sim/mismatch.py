"""Compiled kernels of the structural mismatch variants (`[sim.mismatch]`, rig/sim/mismatch_config.py).

The plant (`rig/sim/plant.py`) and the sensor path (`rig/sim/sensors.py`) call these when a variant
is on; with every variant off none of them runs. Like the rest of rig/sim this is "the real world":
it must not import `estimator`, the effect library or `identification`.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def quadrant_load_extra(omega, F, kr_pos, kr_neg, q1, q2, q3, q4):
    """Extra static friction (Nm) of the 4-quadrant load map: (q - 1) * kr * |F| with q the factor of
    the quadrant (sign omega, sign F) and kr the eq. (3) load coefficient of the speed direction;
    added to the eq. (3) level it scales that level's load term by q."""
    if omega >= 0.0:
        q = q1 if F >= 0.0 else q4
        return (q - 1.0) * kr_pos * abs(F)
    q = q2 if F >= 0.0 else q3
    return (q - 1.0) * kr_neg * abs(F)


@njit(cache=True, inline="always")
def alt_static_map(omega, F, k0_pos, k0_neg, kw_pos, kw_neg, kr_pos, kr_neg, n, rise, omega_s, delta):
    """Static friction level (Nm) of the non-Table-2 truth: per direction of omega (rad/s)
    k0 + kw |omega|^n + kr |F| + rise exp(-|omega / omega_s|^delta); omega in rad/s, so kw keeps the
    unit Nm s/rad of eq. (3) (its value is the viscous torque at 1 rad/s)."""
    a = abs(omega)
    T = k0_pos + kw_pos * a**n + kr_pos * abs(F) if omega >= 0.0 else k0_neg + kw_neg * a**n + kr_neg * abs(F)
    x = a / omega_s
    # (a pow per sub-step is the costly part of this map: skip it for the exponential decay)
    return T + rise * math.exp(-(x if delta == 1.0 else x**delta))


def lowpass2_coeffs(cutoff: float, zeta: float, dt: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of H(s) = w_c^2 / (s^2 + 2 zeta w_c s + w_c^2) discretised by Tustin with
    prewarping at w_c = 2 pi cutoff: s = K (1 - 1/z) / (1 + 1/z), K = w_c / tan(w_c dt / 2), so the
    digital response equals the analogue one exactly at w_c (gain 1/(2 zeta), phase -90 deg)."""
    w_c = 2.0 * math.pi * cutoff
    k = 1.0 / math.tan(0.5 * w_c * dt)  # K / w_c
    a0 = k * k + 2.0 * zeta * k + 1.0
    return 1.0 / a0, 2.0 / a0, 1.0 / a0, 2.0 * (1.0 - k * k) / a0, (k * k - 2.0 * zeta * k + 1.0) / a0


@njit(cache=True, inline="always")
def lowpass2_step(x, z, k, b0, b1, b2, a1, a2):
    """One sample of the biquad (transposed direct form II); z[k], z[k + 1] are its two states."""
    y = b0 * x + z[k]
    z[k] = b1 * x - a1 * y + z[k + 1]
    z[k + 1] = b2 * x - a2 * y
    return y


@njit(cache=True, inline="always")
def lowpass2_hold(x, z, k, b0, b1, b2, a1, a2):
    """Set the biquad's states to its steady state for a constant input x (output x: DC gain 1)."""
    z[k + 1] = (b2 - a2) * x
    z[k] = (b1 - a1) * x + z[k + 1]
