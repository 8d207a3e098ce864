"""Hidden physical effects of the simulated rig, as compiled scalar kernels.

Each effect is physics inside the plant (`rig/sim/plant.py` calls these in its sub-step) or inside
the sensor path (`rig/sim/sensors.py`), never a noise term added at the output. Config:
`[sim.effects.<name>]` in rig.sim.toml (`rig/sim/config.py`). Where they act:

| effect              | where                  | physics |
|---------------------|------------------------|---------|
| stribeck            | friction, T_fs         | T_fs = T_c + rise*exp(-(omega/omega_s)^2)  (eq. 2b) |
| position_friction   | friction, T_fs         | T_fs += dT_end*(|x_r - x_0|/x_r_max)^exponent |
| friction_drift      | friction, T_fs         | T_fs *= max(0.05, 1 + alpha*(temp - temp_ref)), temp from the thermal model |
| load_quadratic      | friction, T_fs         | T_fs += dT_ref*(F/F_ref)^2 |
| rotor_angle_ripple  | rotor torque balance   | T_rip = amplitude*sin(order*phi_rot + phase), not in T_em |
| backlash            | tie-rod joint force    | dead band of width lash*exp(-(x_r/x_width)^2) in the rack/tie-rod joint |
| inertia_error       | rotor inertia          | J_rot_true = J_rot + ratio*J_1m (plant.Plant parameter packing) |
| signal_delay        | sensor path            | one ECU signal delayed by `delay` on top of the ECU filter delay |
| torque_offset       | sensor path            | T_sen measured = torsion-bar torque + offset |
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def stribeck_level(T_c, omega, rise, omega_s):
    """Eq. (2b) with T_s = T_c + rise: static level above Coulomb friction at low speed."""
    r = omega / omega_s
    return T_c + rise * math.exp(-r * r)


@njit(cache=True, inline="always")
def position_friction(x_r, dT_end, exponent, x_0, x_r_max):
    """Extra friction level (Nm) at rack position x_r: bushing/yoke preload rising towards the ends."""
    return dT_end * (abs(x_r - x_0) / x_r_max) ** exponent


@njit(cache=True, inline="always")
def drift_factor(temp, alpha, temp_ref):
    """Friction scale factor at temperature temp (grease viscosity): 1 + alpha*(temp - temp_ref)."""
    f = 1.0 + alpha * (temp - temp_ref)
    return f if f > 0.05 else 0.05


@njit(cache=True, inline="always")
def load_quadratic(F, dT_ref, F_ref):
    """Extra friction level (Nm) growing with the square of the load F (N)."""
    r = F / F_ref
    return dT_ref * r * r


@njit(cache=True, inline="always")
def ripple_torque(phi_rot, amplitude, order, phase):
    """Cogging / torque ripple on the rotor (Nm), periodic in the rotor angle."""
    return amplitude * math.sin(order * phi_rot + phase)


@njit(cache=True, inline="always")
def lash_width(x_r, lash, x_width):
    """Total lash (m) of the rack/tie-rod joint at rack position x_r (centre wear)."""
    r = x_r / x_width
    return lash * math.exp(-r * r)


@njit(cache=True, inline="always")
def dead_band_force(d, dv, half, c, b):
    """Force (N) through a joint with a dead band +-half: spring c and damper b act only in contact.
    d = x_rack - x_tierod (m), dv its rate. The contact force never pulls (no sticking contact)."""
    if d > half:
        F = c * (d - half) + b * dv
        return F if F > 0.0 else 0.0
    if d < -half:
        F = c * (d + half) + b * dv
        return F if F < 0.0 else 0.0
    return 0.0
