"""`[sim.offform]`: truths of the simulated world in shapes the effect library does not have.

The hidden effects (`[sim.effects.*]`) have exactly the library's shapes, often with values on its
search grid, so a study on them cannot show that the diagnosis tells physics apart. Each truth here
is a physical effect next to one of those shapes, in a form the library cannot write exactly; the
library term closest to it is what a right diagnosis names (docs/explanation/off-form-truths.md
argues each). Every truth is off by default and switched on by its own `enabled`; the mismatch
preset does not touch them. Kernels: rig/sim/offform.py.

| truth                | near the library's        | what differs |
|----------------------|---------------------------|--------------|
| stribeck_stretched   | stribeck                  | exp(-|omega/omega_s|^delta), delta != 2, omega_s off the grid |
| ripple_fractional    | rotor_angle_ripple        | non-integer order, 2nd harmonic, part proportional to T_em |
| torque_lowpass       | signal_delay              | first-order low-pass on T_sen and T_em instead of a delay |
| load_sublinear       | load_quadratic            | friction ~ |F|^(2/3) (Hertz contact area) instead of F^2 |
| viscous_temperature  | friction_drift            | temperature scales the viscous part only |
| hysteretic_joint     | backlash                  | Dahl micro-slip in the tie-rod joint, no dead band |
| mesh_friction        | position_friction         | friction periodic in x_r at the pinion's tooth pitch |
"""

from __future__ import annotations

from pydantic import Field

from epsrig.config import Q, Section


class StribeckStretched(Section):
    """Breakaway above the Coulomb level with a stretched-exponential decay instead of eq. (2b)'s
    Gaussian: T_fs += rise * exp(-|omega_f / omega_s|^delta) (per direction the same rise). delta
    below 2 gives the slower, longer tail that mixed lubrication shows when the film builds up
    gradually with speed. The default omega_s lies between the library's grid points 2 and 3 rad/s."""

    enabled: bool = False
    rise: Q("Nm", ge=0) = 0.06                 # breakaway level above Coulomb at standstill
    omega_s: Q("rad/s", gt=0) = 2.5            # Stribeck speed
    delta: Q("1", ge=0.5, le=2) = 1.3          # decay exponent (2: the Gaussian of eq. 2b)


class RippleFractional(Section):
    """A torque ripple on the rotor locked to a shaft geared to it, so not an integer order of the
    rotor angle: the balls of the ball-screw nut pass at a non-integer order of the nut angle (as a
    rolling bearing's ball-pass frequency), which the belt (i_be = 2.5) maps to `order` per rotor
    revolution. Its amplitude has a part proportional to the torque the motor applies (the mesh
    modulates the torque it passes), and the contact's non-sinusoidal stiffness adds a 2nd harmonic:
        T_rip += (amplitude + per_torque * T_em) sin(order phi_rot + phase)
                 + amplitude_2 sin(2 order phi_rot + phase_2)
    (T_em the applied motor torque). Not in the reported T_em, like `rotor_angle_ripple`."""

    enabled: bool = False
    order: Q("1", gt=0, le=200) = 5.7           # periods per rotor revolution
    amplitude: Q("Nm", ge=0) = 0.02             # first harmonic at zero motor torque
    per_torque: Q("1", ge=-0.2, le=0.2) = 0.01  # Nm of ripple amplitude per Nm of motor torque
    phase: Q("rad") = 0.0                       # first harmonic's phase
    amplitude_2: Q("Nm", ge=0) = 0.008          # second harmonic (2 order)
    phase_2: Q("rad") = 0.5                     # second harmonic's phase


class TorqueLowpass(Section):
    """T_sen and T_em pass a first-order low-pass of time constant `tau` (the torque sensor's and
    the current measurement's analogue bandwidth) on top of the ECU filter, so they lag omega_rot and
    phi_rot by a phase atan(omega tau), not by a fixed time: the apparent delay atan(omega tau)/omega
    falls from tau at low frequency (2.6 ms at 40 Hz for tau = 3 ms). Exact for a signal linear
    between the 1 kHz samples; starts in its steady state."""

    enabled: bool = False
    tau: Q("s", gt=0, le=0.02) = 3.0e-3   # time constant of the low-pass


class LoadSublinear(Section):
    """Friction growing with the real contact area of Hertzian contacts (ball screw, rack yoke),
    which grows as the load to the power 2/3: T_fs += dT_ref * (|F| / F_ref)^exponent, F the
    tie-rod force. Concave in |F| where `load_quadratic` is convex."""

    enabled: bool = False
    dT_ref: Q("Nm", ge=0) = 0.05              # extra level at F_ref
    F_ref: Q("N", gt=0) = 3000.0              # reference load
    exponent: Q("1", gt=0, lt=1) = 2.0 / 3.0  # 2/3: Hertzian contact area


class ViscousTemperature(Section):
    """Temperature thins the grease and so lowers the viscous part of the friction only; the Coulomb
    and load parts (boundary friction of the contacts) stay:
        kw(temp) = kw * max(0.05, 1 - coefficient * (temp - temp_ref)),
    applied to the viscous term of the static map (kw |omega| of eq. 3, kw |omega|^n of the
    `friction_truth` variant) and to LuGre's sigma2 (zero in Table 2). temp is the thermal model's
    (`[sim.temperature]`); the floor keeps the first-order law from reaching zero viscosity."""

    enabled: bool = False
    coefficient: Q("1/degC", ge=0, le=0.1) = 0.02   # relative viscosity drop per degree
    temp_ref: Q("degC") = 25.0                       # temperature of the nominal kw


class HystereticJoint(Section):
    """The rack/tie-rod joint (ball joint with a rubber bushing) as an elastic spring in parallel
    with a Dahl micro-slip element instead of a linear spring: of the joint stiffness c_ti the share
    `share` slips at force `F_slip`,
        dF_h/dd = share c_ti (1 - F_h / F_slip sign(dd)),   F_ti = (1 - share) c_ti d + F_h + b_ti dd/dt
    (d = x_r - x_t). Small motions see c_ti, large ones (1 - share) c_ti, and a force cycle traces a
    loop of area 4 F_slip (X - (F_slip/c_h) tanh(c_h X / F_slip)) at amplitude X, c_h = share c_ti.
    No dead band: the stiffness never falls below (1 - share) c_ti. Not with `effects.backlash` (one
    joint law) nor `mismatch.two_mass` (no joint)."""

    enabled: bool = False
    share: Q("1", gt=0, lt=1) = 0.5   # part of c_ti that micro-slips
    F_slip: Q("N", gt=0) = 200.0      # force the slipping part saturates at


class MeshFriction(Section):
    """The pinion/rack mesh's friction changes as the teeth roll through the mesh (sliding speed
    and the number of teeth in contact), once per tooth: the static level is modulated periodically
    in the rack position at the rack's tooth pitch p = 2 pi / (i_pi * teeth),
        T_fs += amplitude * sin(2 pi x_r / p + phase).
    With i_pi = 125 rad/m (pitch radius 8 mm) and 6 teeth, p = 8.38 mm: transverse module 2.67 mm,
    a normal module of 2.5 mm at a 20 deg helix angle, as steering pinions have."""

    enabled: bool = False
    amplitude: Q("Nm", ge=0) = 0.01      # friction level modulation, motor side
    teeth: int = Field(6, ge=3, le=20)   # pinion teeth: mesh periods per pinion revolution
    phase: Q("rad") = 0.0                # mesh phase at x_r = 0


class OffformSection(Section):
    stribeck_stretched: StribeckStretched = StribeckStretched()
    ripple_fractional: RippleFractional = RippleFractional()
    torque_lowpass: TorqueLowpass = TorqueLowpass()
    load_sublinear: LoadSublinear = LoadSublinear()
    viscous_temperature: ViscousTemperature = ViscousTemperature()
    hysteretic_joint: HystereticJoint = HystereticJoint()
    mesh_friction: MeshFriction = MeshFriction()

    def enabled(self) -> list[str]:
        return [n for n in OFFFORM_NAMES if getattr(self, n).enabled]


OFFFORM_NAMES: tuple[str, ...] = tuple(OffformSection.model_fields)
