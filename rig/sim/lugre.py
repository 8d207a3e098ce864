"""The simulator's own LuGre friction (paper eq. 2) with the load-dependent, asymmetric static map
(paper eq. 3). This is "the real world": it must not import `estimator` or `identification`.

All kernels are numba-compiled scalar functions, called from the plant's sub-step loop
(`rig/sim/plant.py`); `lugre_run` runs them over arrays for tests.

Bristle update. Eq. (2a) with the speed w held over a sub-step h is linear in z:
    z' = w - (|w| sigma0 / T_fs) z
with the exact solution
    z(h) = z_ss + (z0 - z_ss) exp(-|w| sigma0 h / T_fs),   z_ss = sign(w) T_fs / sigma0.
(For w = 0 z stays constant.) It never overshoots z_ss, so it is unconditionally stable for any
sigma0, T_fs and h, in particular with sigma0 = 4.5 Nm/rad at a 0.1 ms sub-step.
The friction torque, eq. (2d), uses the sub-step mean bristle rate zdot = (z(h) - z0) / h:
    T_f = sigma0 z(h) + sigma1(w) zdot + sigma2 w,   sigma1(w) = sigma1_0 exp(-(w/omega_sigma1)^2) (2c).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

T_FS_MIN = 1e-9  # Nm: floor of the static level (T_fs = 0 would divide by zero in eq. 2a)


@njit(cache=True, inline="always")
def static_map(omega, F, k0_pos, k0_neg, kw_pos, kw_neg, kr_pos, kr_neg):
    """Paper eq. (3): static friction level (Nm, >= 0) at motor speed omega (rad/s), load F (N)."""
    if omega >= 0.0:
        return k0_pos + kw_pos * abs(omega) + kr_pos * abs(F)
    return k0_neg + kw_neg * abs(omega) + kr_neg * abs(F)


@njit(cache=True, inline="always")
def bristle_update(z, omega, T_fs, sigma0, h):
    """Exact solution of eq. (2a) over a sub-step h with omega held: returns z(h)."""
    if omega == 0.0:
        return z
    if T_fs < T_FS_MIN:
        T_fs = T_FS_MIN
    z_ss = math.copysign(T_fs / sigma0, omega)
    a = abs(omega) * sigma0 * h / T_fs
    if a > 50.0:  # exp(-50) < 2e-22: fully relaxed within the sub-step
        return z_ss
    return z_ss + (z - z_ss) * math.exp(-a)


@njit(cache=True, inline="always")
def friction_torque(z_old, z_new, omega, h, sigma0, sigma1_0, omega_sigma1, sigma2):
    """Eq. (2c), (2d): friction torque from the bristle state and its sub-step mean rate."""
    zdot = (z_new - z_old) / h
    r = omega / omega_sigma1
    sigma1 = sigma1_0 * math.exp(-r * r) if r * r < 50.0 else 0.0
    return sigma0 * z_new + sigma1 * zdot + sigma2 * omega


@njit(cache=True)
def _lugre_run(omega, F, h, p, z0):
    n = omega.shape[0]
    T_f = np.empty(n)
    z = z0
    for i in range(n):
        T_fs = static_map(omega[i], F[i], p[0], p[1], p[2], p[3], p[4], p[5])
        z_new = bristle_update(z, omega[i], T_fs, p[6], h)
        T_f[i] = friction_torque(z, z_new, omega[i], h, p[6], p[7], p[8], p[9])
        z = z_new
    return T_f, z


def lugre_run(omega, F, h: float, friction, z0: float = 0.0):
    """LuGre friction (eq. 2 with the eq. 3 map) for a given speed trace omega (rad/s) and load F (N),
    sampled every h seconds; `friction` is a `FrictionSection`. Returns (T_f array, final z)."""
    p = np.array([friction.k0_pos, friction.k0_neg, friction.kw_pos, friction.kw_neg, friction.kr_pos,
                  friction.kr_neg, friction.sigma0, friction.sigma1_0, friction.omega_sigma1,
                  friction.sigma2])
    omega = np.ascontiguousarray(omega, dtype=np.float64)
    F = np.ascontiguousarray(np.broadcast_to(F, omega.shape), dtype=np.float64)
    return _lugre_run(omega, F, float(h), p, float(z0))
