"""`[sim.mismatch]`: structural differences between the simulated rig and the estimator's model.

The hidden effects (`[sim.effects.*]`) are shapes the effect library knows. The variants here are
ones neither the estimator nor the library models, so that the estimator, the identification and
the diagnosis are tested on a plant that differs from their model in structure, not only in numbers.
Each is off by default and switched on by its own `enabled`; `preset = "all"` switches on every
variant whose `enabled` the file or `--set` did not give explicitly. What each does physically is in
docs/explanation/mismatch-world.md; the kernels are in rig/sim/mismatch.py.

| variant           | replaces                                   | with |
|-------------------|--------------------------------------------|------|
| two_mass          | 5-mass chain (wheel, rack, nut, rotor, tie rod) | wheel + one rigid body of inertia J_1m (eq. 1b) on the torsion bar |
| friction_at_rotor | friction at the ball-screw nut (behind the belt) | friction at the rotor (in front of the belt) |
| resolver_speed    | white noise on the true omega_rot          | backward difference of the reported resolver angle, first-order low-pass |
| ecu_lowpass       | pure ECU delay `ecu_filter_delay`          | 2nd-order low-pass (Tustin, prewarped at cutoff) on every ECU signal |
| torque_constant   | applied torque = reported T_em             | applied torque = (1 + error) * reported T_em |
| quadrant_friction | load term kr*|F| per speed sign             | load term scaled per quadrant (sign omega, sign F) |
| friction_truth    | Table 2 numbers, eq. (3) shape             | other numbers, viscous |omega|^n, generalised Stribeck rise |
"""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from epsrig.config import Q, Section


class TwoMass(Section):
    """Steering wheel + column (J_sw) on the torsion bar (c_sen, b_sen) against ONE rigid body that
    lumps pinion, rack, ball-screw nut, belt, rotor and tie rods: inertia J_1m of eq. (1b) on the
    motor side (plus `inertia_error`). Belt, ball gear and tie-rod compliances are gone, so the only
    mode is the wheel/torsion-bar one. No tie-rod joint: incompatible with the `backlash` effect."""

    enabled: bool = False


class FrictionAtRotor(Section):
    """The friction torque (same map, same LuGre) acts on the rotor at omega_rot instead of on the
    ball-screw nut at i_be * omega_ba: the belt compliance then lies between friction and rack.
    (With `two_mass` rotor and nut are one body and this changes nothing.)"""

    enabled: bool = False


class ResolverSpeed(Section):
    """The ECU's omega_rot is the backward difference of the resolver angle it reports (phi_rot after
    delay/filter, noise and quantisation) over one tick, through a first-order low-pass of cutoff
    `cutoff`: the speed error is coloured and correlated with the angle quantisation. The white
    `noise_omega_rot` is not added; `lsb_omega_rot` still quantises the result."""

    enabled: bool = False
    cutoff: Q("Hz", gt=0, le=2000) = 100.0  # first-order low-pass corner of the speed estimate


class EcuLowpass(Section):
    """Every ECU signal (T_sen, T_em, omega_rot, phi_rot, temp) passes a 2nd-order low-pass
    H(s) = w_c^2 / (s^2 + 2 zeta w_c s + w_c^2), w_c = 2 pi cutoff, discretised by Tustin with
    prewarping at w_c, instead of the pure delay `ecu_filter_delay` (which is then not applied;
    `signal_delay` still is). Its phase is not linear in frequency, so no time shift cancels it.
    Defaults: Butterworth (zeta = 1/sqrt 2) whose analogue DC group delay 2 zeta / w_c = 2.0 ms is the
    default pure delay (1.92 ms after the Tustin mapping)."""

    enabled: bool = False
    cutoff: Q("Hz", gt=1, le=450) = 112.5
    zeta: Q("1", gt=0.05, le=5) = 0.7071067811865476


class TorqueConstant(Section):
    """The ECU computes T_em from the phase current with the nominal torque constant; the motor's
    true constant differs by `error` (magnet temperature, tolerance). The plant applies
    (1 + error) * T_em, the ECU reports T_em."""

    enabled: bool = False
    error: Q("1", gt=-0.5, lt=0.5) = 0.04


class QuadrantFriction(Section):
    """Friction that depends on the direction of the load: the load term kr*|F| of eq. (3) is scaled
    by a factor per quadrant of (sign omega_f, sign F), F the tie-rod force (= F_r in steady state).
    q1: omega > 0, F > 0 (motor drives against the load), q2: omega < 0, F > 0 (load back-drives),
    q3: omega < 0, F < 0 (drives), q4: omega > 0, F < 0 (back-driven). The defaults model a rack
    pressed into its yoke for one sign of the rack force: the load friction doubles for F < 0."""

    enabled: bool = False
    q1: Q("1", ge=0, le=10) = 1.0
    q2: Q("1", ge=0, le=10) = 1.0
    q3: Q("1", ge=0, le=10) = 2.0
    q4: Q("1", ge=0, le=10) = 2.0


class FrictionTruth(Section):
    """Friction truth values other than Table 2, with a shape eq. (3) and the estimator's LuGre do not
    have: T_fs = k0 + kw |omega|^viscous_exponent + kr |F| + rise exp(-|omega/omega_s|^delta) per
    direction of omega (omega in rad/s; the viscous term is kw * 1 rad/s * |omega / 1 rad/s|^n, so kw
    keeps its unit; the rise is off by default), LuGre with constant sigma1 (omega_sigma1 very large) and sigma2 > 0.
    Replaces `[sim.friction]` numbers when enabled (`[sim.friction] enabled = false` still removes
    friction)."""

    enabled: bool = False
    k0_pos: Q("Nm", ge=0) = 0.085
    k0_neg: Q("Nm", ge=0) = 0.095
    kw_pos: Q("Nms/rad", ge=0) = 1.2e-3
    kw_neg: Q("Nms/rad", ge=0) = 9.0e-4
    kr_pos: Q("Nm/N", ge=0) = 3.5e-5
    kr_neg: Q("Nm/N", ge=0) = 6.0e-5
    viscous_exponent: Q("1", gt=0, le=2) = 0.6   # grease shear thinning: sub-linear viscous rise
    # breakaway above the Coulomb level; 0 by default: a low-speed rise is the hidden `stribeck`
    # effect's job (a library shape), and this variant must stay outside what the library models
    stribeck_rise: Q("Nm", ge=0) = 0.0
    stribeck_omega: Q("rad/s", gt=0) = 5.0
    stribeck_delta: Q("1", gt=0, le=4) = 1.0     # exponential (delta = 1) instead of Gaussian decay
    sigma0: Q("Nm/rad", gt=0) = 2.0
    sigma1_0: Q("Nms/rad", ge=0) = 0.02
    omega_sigma1: Q("rad/s", gt=0) = 1.0e6       # sigma1 constant over the speed range
    sigma2: Q("Nms/rad", ge=0) = 2.0e-4


class MismatchSection(Section):
    preset: Literal["none", "all"] = "none"
    two_mass: TwoMass = TwoMass()
    friction_at_rotor: FrictionAtRotor = FrictionAtRotor()
    resolver_speed: ResolverSpeed = ResolverSpeed()
    ecu_lowpass: EcuLowpass = EcuLowpass()
    torque_constant: TorqueConstant = TorqueConstant()
    quadrant_friction: QuadrantFriction = QuadrantFriction()
    friction_truth: FrictionTruth = FrictionTruth()

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data):
        """preset = "all": every mismatch section whose `enabled` the config does not set is on (set
        in the input, before validation, so the model is never written to once built)."""
        if not (isinstance(data, dict) and data.get("preset") == "all"):
            return data
        data = dict(data)
        for name in MISMATCH_NAMES:
            sec = data.get(name)
            if sec is None:
                data[name] = {"enabled": True}
            elif isinstance(sec, dict) and "enabled" not in sec:
                data[name] = {**sec, "enabled": True}
            elif isinstance(sec, Section) and "enabled" not in sec.model_fields_set:
                data[name] = sec.model_copy(update={"enabled": True})
        return data

    def enabled(self) -> list[str]:
        return [n for n in MISMATCH_NAMES if getattr(self, n).enabled]


MISMATCH_NAMES: tuple[str, ...] = ("two_mass", "friction_at_rotor", "resolver_speed", "ecu_lowpass",
                                   "torque_constant", "quadrant_friction", "friction_truth")
