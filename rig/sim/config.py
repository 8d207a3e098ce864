"""`SimConfig`: the `[sim]` part of `config/rig.sim.toml` — the TRUE physics of the simulated rig.

Everything here describes "the real world" of the simulator. The estimator's model (`config/eps.toml`)
is a separate file: the two agree on the reference values (the paper's Table 2, docs/explanation/model.md), and
differ wherever a hidden effect (`[sim.effects.*]`) is switched on.

Sections (all SI; a string with a unit such as "75 mm" is accepted, see `epsrig.config.Q`):

- `plant`        5-mass mechanics of paper Fig. 2 / Table 1, motor path (T_l, tau_em), end stops.
- `friction`     TRUE friction of the rig: static map eq. (3) (Table 2) + LuGre eq. (2).
- `robot`        steering robot velocity loop on the steering wheel.
- `linear_motor` force loop of the linear motor closed on the load cell.
- `sensors`      noise, quantisation and ECU filter delay of every measured signal.
- `temperature`  lumped thermal model of the steering gear (gives the `temp` signal).
- `effects.<name>` hidden effects, each `enabled = false` by default.
- `mismatch.<name>` structural variants no model here knows (rig/sim/mismatch_config.py), all off.
- `offform.<name>` truths next to the library's shapes but not in them (rig/sim/offform_config.py), all off.

J_1m reduction (paper eq. 1b): J_1m = m_r/i_APA^2 + (i_ti/i_APA)^2 J_wh + J_rot + J_ba/i_be^2.
The defaults are picked so that every term is an exact decimal:
    m_r/i_APA^2          = 2.88 / 2400^2             = 5.0e-7
    (i_ti/i_APA)^2 J_wh  = (12/2400)^2 * 0.04        = 1.0e-6
    J_ba/i_be^2          = 2.5e-4 / 2.5^2            = 4.0e-5
    J_rot                =                             9.05e-5
On the rig the linear motor pushes the tie rod through the load cell; there are no road wheels, so the
mass between load cell and rack is only tie rod + clevis (m_t = i_ti^2 J_wh = 5.76 kg, tie-rod mode
sqrt(c_ti/m_t)/2pi = 148 Hz, far above the 10 Hz band of the 1-mass model).
    J_1m                 =                             1.32e-4 kg m^2
(`PlantSection.J_1m()` computes it; `tests/sim/test_sim_plant.py` checks it.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from epsrig.config import Q, Section, apply_overrides, read_toml, validate
from rig.config import RigConfig
from rig.sim.mismatch_config import MismatchSection
from rig.sim.offform_config import OffformSection


class PlantSection(Section):
    """5-mass EPS mechanics (paper Fig. 2, Table 1) plus the motor torque path and the end stops.

    Masses: steering wheel/column `J_sw`; pinion + rack `m_r` (pinion rigid on the rack,
    phi_pi = i_pi * x_r); ball-screw nut `J_ba`; rotor `J_rot`; tie rods + road wheels `J_wh`
    (translational equivalent m_t = i_ti^2 * J_wh at the tie-rod end where the load cell sits).
    Couplings: torsion bar (c_sen, b_sen), ball gear (c_sc, b_sc, ratio i_sc = i_APA / i_be),
    belt (c_be, b_be, motor side, ratio i_be), tie-rod joints (c_ti, b_ti).
    """

    J_sw: Q("kg m^2", gt=0) = 0.045          # steering wheel + upper column + robot adapter
    b_sw: Q("Nms/rad", ge=0) = 0.02          # column bearing viscous damping
    c_sen: Q("Nm/rad", gt=0) = 115.0         # torsion bar stiffness (2 Nm/deg)
    b_sen: Q("Nms/rad", ge=0) = 2.0e-4       # torsion bar material damping (steel, loss factor ~1e-4)
    i_pi: Q("rad/m", gt=0) = 125.0           # pinion ratio
    m_r: Q("kg", gt=0) = 2.88                # rack + pinion mass
    i_APA: Q("rad/m", gt=0) = 2400.0         # rack to rotor ratio = i_be * i_sc
    i_be: Q("1", gt=0) = 2.5                 # belt ratio (rotor turns per ball-screw turn)
    J_ba: Q("kg m^2", gt=0) = 2.5e-4         # ball-screw nut + big pulley
    J_rot: Q("kg m^2", gt=0) = 9.05e-5       # rotor + small pulley
    c_be: Q("Nm/rad", gt=0) = 300.0          # belt stiffness, referred to the rotor
    b_be: Q("Nms/rad", ge=0) = 0.015         # belt damping, referred to the rotor
    c_sc: Q("N/m", gt=0) = 5.0e7             # ball gear axial stiffness
    b_sc: Q("Ns/m", ge=0) = 1200.0           # ball gear axial damping
    i_ti: Q("rad/m", gt=0) = 12.0            # tie-rod ratio (road-wheel angle per rack travel)
    J_wh: Q("kg m^2", gt=0) = 0.04           # tie rods + load-cell clevis about the steering axis (rig: no road wheels)
    c_ti: Q("N/m", gt=0) = 5.0e6             # tie-rod joint stiffness (rack to tie rod)
    b_ti: Q("Ns/m", ge=0) = 2400.0           # tie-rod joint damping
    T_l: Q("s", ge=0, le=0.01) = 5.0e-4      # motor delay time (current loop / PWM dead time)
    tau_em: Q("s", gt=0, le=0.1) = 1.5e-3    # motor time constant (current loop lag)
    T_em_max: Q("Nm", gt=0) = 6.0            # motor torque limit (ECU current limit)
    x_r_max: Q("m", gt=0, le=0.5) = 0.075    # rack travel to each side: end stops at +-x_r_max
    k_es: Q("N/m", gt=0) = 2.0e7             # end-stop contact stiffness
    b_es: Q("Ns/m", ge=0) = 4000.0           # end-stop contact damping (only while in contact)
    substep_hz: Q("Hz", ge=1000, le=200000) = 10000.0  # fixed integration sub-step rate

    def J_1m(self) -> float:
        """Paper eq. (1b): the 1-mass effective inertia on the motor side (kg m^2)."""
        return (self.m_r / self.i_APA**2 + (self.i_ti / self.i_APA) ** 2 * self.J_wh + self.J_rot
                + self.J_ba / self.i_be**2)

    def i_sc(self) -> float:
        """Ball gear ratio (rad/m): i_APA = i_be * i_sc."""
        return self.i_APA / self.i_be


class FrictionSection(Section):
    """TRUE friction of the rig, lumped on the motor side (at the ball-screw nut).

    Static map, paper eq. (3): T_fs = k0 + kw*|omega| + kr*|F| per direction of omega, with F the
    tie-rod force (equals the load-cell force F_r in steady state). Dynamics: LuGre eq. (2).
    `enabled = false` removes friction entirely (linear plant, used for frequency-response tests).
    """

    enabled: bool = True
    k0_pos: Q("Nm", ge=0) = 0.056
    k0_neg: Q("Nm", ge=0) = 0.1258
    kw_pos: Q("Nms/rad", ge=0) = 4.195e-4
    kw_neg: Q("Nms/rad", ge=0) = 6.658e-5
    kr_pos: Q("Nm/N", ge=0) = 4.993e-5
    kr_neg: Q("Nm/N", ge=0) = 4.345e-5
    sigma0: Q("Nm/rad", gt=0) = 4.5
    sigma1_0: Q("Nms/rad", ge=0) = 0.075
    omega_sigma1: Q("rad/s", gt=0) = 0.75
    sigma2: Q("Nms/rad", ge=0) = 0.0


class RobotSection(Section):
    """Steering robot: PI velocity loop on the steering wheel speed, torque limited.

    T_robot = sat(Kp*(omega_sw_cmd - omega_sw) + I), dI/dt = Ki*(omega_sw_cmd - omega_sw), I clamped
    to +-T_max (anti-windup). Released (robot_mode 0): T_robot = 0, the wheel turns freely.
    """

    Kp: Q("Nms/rad", ge=0) = 6.0
    Ki: Q("Nm/rad", ge=0) = 150.0
    T_max: Q("Nm", gt=0) = 30.0


class LinearMotorSection(Section):
    """Linear motor on the tie rod: force loop closed on the load cell.

    The load-cell force follows the demand F_lm with a first-order lag tau_lm (force-loop bandwidth
    1/(2 pi tau_lm)), limited to +-F_max. Sign: F_lm > 0 pushes the rack to +x_r, which is a
    load-cell force F_r = -F_lm (F_r > 0 when the linear motor pushes the rack towards -x_r).
    """

    tau_lm: Q("s", gt=0, le=1.0) = 2.0e-3
    F_max: Q("N", gt=0) = 8000.0


class SensorsSection(Section):
    """Sensor imperfections (rig/sim/sensors.py). Noise values are standard deviations of white
    noise per 1 kHz sample; `lsb_*` are quantisation steps (0 = none)."""

    noise_T_sen: Q("Nm", ge=0) = 0.01        # torsion-bar sensor (Hall) noise
    lsb_T_sen: Q("Nm", ge=0) = 0.005         # ECU signal resolution of T_sen
    noise_T_em: Q("Nm", ge=0) = 0.003        # motor torque estimate from phase-current noise
    lsb_T_em: Q("Nm", ge=0) = 0.001
    resolver_bits: int = Field(12, ge=4, le=24)  # RDC resolution per electrical revolution
    pole_pairs: int = Field(3, ge=1, le=32)      # resolver/motor pole pairs: LSB = 2pi/(pp*2^bits)
    noise_phi_rot: Q("rad", ge=0) = 2.0e-4   # resolver angle noise before quantisation
    noise_omega_rot: Q("rad/s", ge=0) = 0.1  # ECU speed estimate noise (resolver differentiation)
    lsb_omega_rot: Q("rad/s", ge=0) = 0.01
    ecu_filter_delay: Q("s", ge=0, le=0.05) = 2.0e-3  # ECU signal filter group delay (all ECU signals)
    noise_temp: Q("degC", ge=0) = 0.05
    lsb_temp: Q("degC", ge=0) = 0.1
    noise_F_r: Q("N", ge=0) = 2.0            # load cell + amplifier noise
    lsb_F_r: Q("N", ge=0) = 0.1
    noise_x_r: Q("m", ge=0) = 1.0e-6         # rack position (linear motor encoder)
    lsb_x_r: Q("m", ge=0) = 1.0e-6
    encoder_bits_sw: int = Field(17, ge=8, le=24)  # steering robot encoder bits per revolution
    noise_omega_sw: Q("rad/s", ge=0) = 0.002


class TemperatureSection(Section):
    """Lumped thermal model of the steering gear housing:
    C_th * dtemp/dt = P_cu + P_f - (temp - temp_amb(t)) / R_th,
    P_cu = P_cu_ref * (T_em / T_em_ref)^2 (motor copper loss), P_f = |T_f * omega| (friction heat),
    temp_amb(t) = temp_ambient + ambient_rate * t (climate chamber ramp)."""

    temp_initial: Q("degC") = 25.0
    temp_ambient: Q("degC") = 25.0
    ambient_rate: Q("degC/s") = 0.0
    C_th: Q("J/K", gt=0) = 2000.0
    R_th: Q("K/W", gt=0) = 0.5
    P_cu_ref: Q("W", ge=0) = 40.0
    T_em_ref: Q("Nm", gt=0) = 4.0


# ---------------------------------------------------------------------------------------------------
# Hidden effects: each physically modelled in the plant or the sensor path (rig/sim/effects.py).
class Stribeck(Section):
    """Static friction above the Coulomb level at low speed, eq. (2b):
    T_fs = T_c + rise * exp(-(omega/omega_s)^2), T_c = eq. (3) map."""

    enabled: bool = False
    rise: Q("Nm", ge=0) = 0.06
    omega_s: Q("rad/s", gt=0) = 2.0


class PositionFriction(Section):
    """Friction rising towards the rack ends (rack bushing / yoke preload varying along the rack):
    T_fs += dT_end * (|x_r - x_0| / x_r_max)^exponent."""

    enabled: bool = False
    dT_end: Q("Nm", ge=0) = 0.08
    exponent: Q("1", gt=0) = 2.0
    x_0: Q("m") = 0.0


class RotorAngleRipple(Section):
    """Cogging / torque ripple of the EPS motor: a torque on the rotor not seen in T_em,
    T_rip = amplitude * sin(order * phi_rot + phase)."""

    enabled: bool = False
    amplitude: Q("Nm", ge=0) = 0.03
    order: int = Field(6, ge=1, le=200)   # periods per mechanical revolution
    phase: Q("rad") = 0.0


class SignalDelay(Section):
    """One ECU signal arrives late against the others (own filter / later CAN frame)."""

    enabled: bool = False
    signal: Literal["T_sen", "T_em", "omega_rot", "phi_rot"] = "omega_rot"
    delay: Q("s", ge=0, le=0.04) = 4.0e-3


class FrictionDrift(Section):
    """Friction changing with temperature (grease viscosity, seal hardness):
    T_fs *= max(0.05, 1 + alpha * (temp - temp_ref))."""

    enabled: bool = False
    alpha: Q("1/degC") = -0.01
    temp_ref: Q("degC") = 25.0


class LoadQuadratic(Section):
    """Friction growing with the square of the load (Hertzian contact in the ball gear):
    T_fs += dT_ref * (F / F_ref)^2."""

    enabled: bool = False
    dT_ref: Q("Nm", ge=0) = 0.05
    F_ref: Q("N", gt=0) = 3000.0


class InertiaError(Section):
    """True inertia unlike the nominal one: the rotor carries ratio * J_1m extra inertia."""

    enabled: bool = False
    ratio: Q("1", gt=-0.5, le=5.0) = 0.2


class Backlash(Section):
    """On-centre lash between rack and tie rods (rack centre wear): a dead band in the tie-rod joint of
    total width lash(x_r) = lash * exp(-(x_r / x_width)^2)."""

    enabled: bool = False
    lash: Q("m", ge=0, le=0.01) = 3.0e-4
    x_width: Q("m", gt=0) = 0.02


class TorqueOffset(Section):
    """Torque-sensor zero offset (Hall sensor / magnet offset): T_sen measured = T_sen + offset."""

    enabled: bool = False
    offset: Q("Nm") = 0.15


class EffectsSection(Section):
    stribeck: Stribeck = Stribeck()
    position_friction: PositionFriction = PositionFriction()
    rotor_angle_ripple: RotorAngleRipple = RotorAngleRipple()
    signal_delay: SignalDelay = SignalDelay()
    friction_drift: FrictionDrift = FrictionDrift()
    load_quadratic: LoadQuadratic = LoadQuadratic()
    inertia_error: InertiaError = InertiaError()
    backlash: Backlash = Backlash()
    torque_offset: TorqueOffset = TorqueOffset()

    def enabled(self) -> list[str]:
        return [n for n in type(self).model_fields if getattr(self, n).enabled]


EFFECT_NAMES: tuple[str, ...] = tuple(EffectsSection.model_fields)


class SimConfig(Section):
    """The `[sim]` table of rig.sim.toml: physics of the simulated rig."""

    plant: PlantSection = PlantSection()
    friction: FrictionSection = FrictionSection()
    robot: RobotSection = RobotSection()
    linear_motor: LinearMotorSection = LinearMotorSection()
    sensors: SensorsSection = SensorsSection()
    temperature: TemperatureSection = TemperatureSection()
    effects: EffectsSection = EffectsSection()
    mismatch: MismatchSection = MismatchSection()
    offform: OffformSection = OffformSection()

    @model_validator(mode="after")
    def _check(self):
        if self.plant.T_l * self.plant.substep_hz > 1000:
            raise ValueError("plant.T_l is longer than 1000 sub-steps")
        if self.mismatch.two_mass.enabled and self.effects.backlash.enabled:
            raise ValueError("mismatch.two_mass has no tie-rod joint for effects.backlash: set "
                             "mismatch.two_mass.enabled = false or effects.backlash.enabled = false")
        if self.offform.hysteretic_joint.enabled and (self.mismatch.two_mass.enabled or self.effects.backlash.enabled):
            other = "mismatch.two_mass" if self.mismatch.two_mass.enabled else "effects.backlash"
            raise ValueError(f"offform.hysteretic_joint is a law of the tie-rod joint, and {other} "
                             f"{'has no such joint' if other == 'mismatch.two_mass' else 'is another one'}: "
                             f"set {other}.enabled = false or offform.hysteretic_joint.enabled = false")
        return self


class SimRigConfig(RigConfig):
    """The simulated rig (``kind = "sim"``): the rig config and the plant physics ([sim],
    :class:`SimConfig`)."""

    kind: Literal["sim"] = "sim"
    transport: Literal["protocol", "direct"] = "protocol"  # "protocol": the drivers over CAN, CANopen
    #                                                        and serial; "direct": decoded signals, no frames
    sim: SimConfig = Field(default_factory=SimConfig)


def load_sim_config(path: Path | str | None = None, overrides: list[str] | None = None) -> SimConfig:
    """The `[sim]` table of a rig TOML file (default `config/rig.sim.toml`) as a SimConfig.

    `overrides` are 'key=value' relative to `[sim]`, e.g. "effects.stribeck.enabled=true".
    """
    from epsrig.config import config_path

    path = Path(path) if path is not None else config_path("rig.sim.toml")
    data = read_toml(path).get("sim", {})
    data = apply_overrides(data, overrides)
    return validate(data, SimConfig, f"{path} [sim]" + (" (with --set)" if overrides else ""))
