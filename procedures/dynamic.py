"""Dynamic validation procedures: `sine-sweep` (paper Fig. 9-11), `step` (Fig. 12) and
`freq-response` (Fig. 5-6).

`sine-sweep` and `step`: the linear motor applies a rack force profile in force mode while the EPS
motor emulates a linear spring-damper through the override, T_override = -(k x_r + d v_r) / i_APA
(a rack force of the spring-damper, brought to the motor side by i_APA), so the rack cannot run into
its end stops; the steering wheel is free; the estimator runs online. The load cell sees
F_r ~ -F_lm (eq. 1d sign), so a profile value F (N) is sent as F_lm = -F: the logged F_r follows the
profile.

`freq-response`: the EPS motor is excited with a torque sine sweep through the override while the
linear motor acts as the spring-damper, F_lm = -(k x_r + d v_r). The commanded torque is logged on
`/commands` (T_override) next to T_em, omega_rot and phi_rot on `/signals`, which is what the
frequency-domain comparison (T_em -> omega_rot, T_em -> F_r) needs.
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from epsrig.config import Q
from estimator.params import Mechanics
from rig.config import Limits

from .base import (
    Procedure,
    ProcedureParams,
    Step,
    Tick,
    chirp_phase,
    fade,
    rack_speed,
    smooth_ramp,
    spring_damper_force,
)
from .safety import LM_FORCE, ROBOT_FREE


class SpringDamper(ProcedureParams):
    k_spring: Q("N/m", gt=0) = 80000.0  # N/m   stiffness of the emulated spring (rack side)
    d_damper: Q("Ns/m", ge=0) = 8000.0  # Ns/m  damping of the emulated damper (rack side)
    t_pre: Q("s", ge=0, le=60) = 1.0  # s     quiet time before the excitation (estimator settles)
    t_post: Q("s", ge=0, le=60) = 1.0  # s     quiet time after the excitation


def _peak_slope(f, T: float, h: float = 1e-3) -> float:
    """Largest |df/dt| of a command profile over [0, T] (sampled at the 1 kHz tick)."""
    n = int(T / h)
    prev = f(0.0)
    best = 0.0
    for i in range(1, n + 1):
        v = f(i * h)
        best = max(best, abs(v - prev) / h)
        prev = v
    return best


def _eps_spring_damper(k: Tick, p: SpringDamper) -> None:
    F = spring_damper_force(float(k.rd.x_r), rack_speed(k.rd, k.mech), p.k_spring, p.d_damper)
    k.cmd.override_enable, k.cmd.T_override = True, F / k.mech.i_APA
    k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_FREE, 0.0


def _spring_checks(p: SpringDamper, F_peak: float, lim: Limits, mech: Mechanics, who: str) -> list[str]:
    """Quasi-static rack excursion and the actuator effort of the spring-damper."""
    out = []
    x = F_peak / p.k_spring
    if x > 0.8 * lim.x_r_soft:
        out.append(f"k_spring: {F_peak:.0f} N on {p.k_spring:.0f} N/m moves the rack {x * 1e3:.1f} mm, "
                   f"more than 80 % of the soft limit {lim.x_r_soft * 1e3:.1f} mm")
    if who == "eps" and F_peak / mech.i_APA > lim.T_override_max:
        out.append(f"spring-damper: {F_peak / mech.i_APA:.2f} Nm exceeds the override torque limit "
                   f"{lim.T_override_max:.2f} Nm")
    if who == "lm" and F_peak > lim.F_lm_max:
        out.append(f"spring-damper: {F_peak:.0f} N exceeds the linear-motor force limit "
                   f"{lim.F_lm_max:.0f} N")
    return out


def _quiet(name: str, T: float, p: SpringDamper, lm_law=None) -> Step:
    def law(k: Tick):
        if lm_law is None:
            _eps_spring_damper(k, p)
            k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, 0.0
        else:
            lm_law(k)
    return Step(name, "settle", T, law)


# ---------------------------------------------------------------------------------------------------
def _check_sweep(p):
    """Shared check of the chirp parameters of sine-sweep and freq-response."""
    if p.f1 <= p.f0:
        raise ValueError(f"f1 ({p.f1} Hz) must be above f0 ({p.f0} Hz)")
    if 2 * p.t_fade > p.T_sweep:
        raise ValueError("t_fade: fade-in and fade-out together must fit into T_sweep")
    return p


class SineSweepParams(SpringDamper):
    F_amp: Q("N", gt=0) = 750.0  # N   amplitude of the rack force sweep (paper: 750)
    f0: Q("Hz", ge=0) = 0.0  # Hz  start frequency
    f1: Q("Hz", gt=0) = 4.0  # Hz  end frequency
    T_sweep: Q("s", gt=0, le=3600) = 30.0  # s   sweep duration (linear chirp)
    t_fade: Q("s", ge=0, le=60) = 1.0  # s   raised-cosine fade-in/-out of the amplitude

    @model_validator(mode="after")
    def _check(self):
        return _check_sweep(self)


class SineSweep(Procedure):
    name = "sine-sweep"
    title = "LM rack-force sine sweep, EPS as spring-damper, wheel free, estimator online"
    paper = "Results, Fig. 9-11"
    Params = SineSweepParams

    def plan(self, p: SineSweepParams, mech: Mechanics) -> list[Step]:
        def sweep(k: Tick):
            _eps_spring_damper(k, p)
            t = k.t_step
            F = p.F_amp * fade(t, p.T_sweep, p.t_fade) * math.sin(chirp_phase(t, p.f0, p.f1, p.T_sweep))
            k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, -F
        return [_quiet("pre", p.t_pre, p),
                Step("sweep", "measure", p.T_sweep, sweep,
                     {"F_amp": p.F_amp, "f0": p.f0, "f1": p.f1, "T_sweep": p.T_sweep}),
                _quiet("post", p.t_post, p)]

    def check(self, p: SineSweepParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = _spring_checks(p, p.F_amp, lim, mech, "eps")
        if p.F_amp > lim.F_lm_max:
            out.append(f"F_amp: {p.F_amp:.0f} N exceeds the linear-motor force limit {lim.F_lm_max:.0f} N")
        rate = _peak_slope(lambda t: p.F_amp * fade(t, p.T_sweep, p.t_fade)
                           * math.sin(chirp_phase(t, p.f0, p.f1, p.T_sweep)), p.T_sweep)
        if rate > lim.dF_lm_max:
            out.append(f"F_amp/f1: the sweep needs {rate:.0f} N/s, above the LM slew limit "
                       f"{lim.dF_lm_max:.0f} N/s")
        return out


# ---------------------------------------------------------------------------------------------------
class StepParams(SpringDamper):
    levels: list[float] = Field([750.0, 1500.0, 750.0, 0.0, -750.0, -1500.0, -750.0, 0.0],
                                min_length=1, json_schema_extra={"unit": "N"})  # N  rack force levels, held one after the other
    t_rise: Q("s", gt=0, le=10) = 0.1  # s  raised-cosine transition between levels ("step-like")
    t_hold: Q("s", gt=0, le=600) = 3.0  # s  hold time of each level (standstill phase)


class StepForce(Procedure):
    name = "step"
    title = "step-like LM rack force, EPS as spring-damper, standstill phases"
    paper = "Results, Fig. 12"
    Params = StepParams

    def plan(self, p: StepParams, mech: Mechanics) -> list[Step]:
        steps = [_quiet("pre", p.t_pre, p)]
        prev = 0.0
        for i, F in enumerate(p.levels):
            def rise(k: Tick, a=prev, b=F):
                _eps_spring_damper(k, p)
                k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, -smooth_ramp(k.t_step, p.t_rise, a, b)

            def hold(k: Tick, b=F):
                _eps_spring_damper(k, p)
                k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, -b
            steps.append(Step(f"rise {i + 1}: {F:.0f} N", "ramp", p.t_rise, rise, {"F_level": F, "F_from": prev}))
            steps.append(Step(f"hold {i + 1}: {F:.0f} N", "hold", p.t_hold, hold, {"F_level": F}))
            prev = F
        if prev != 0.0:
            def down(k: Tick, a=prev):
                _eps_spring_damper(k, p)
                k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, -smooth_ramp(k.t_step, p.t_rise, a, 0.0)
            steps.append(Step("release", "ramp", p.t_rise, down, {"F_level": 0.0, "F_from": prev}))
        steps.append(_quiet("post", p.t_post, p))
        return steps

    def check(self, p: StepParams, lim: Limits, mech: Mechanics) -> list[str]:
        Fm = max(abs(F) for F in p.levels)
        out = _spring_checks(p, Fm, lim, mech, "eps")
        if Fm > lim.F_lm_max:
            out.append(f"levels: {Fm:.0f} N exceeds the linear-motor force limit {lim.F_lm_max:.0f} N")
        jumps = [abs(b - a) for a, b in zip([0.0, *p.levels], [*p.levels, 0.0], strict=True)]
        rate = max(jumps) * math.pi / (2 * p.t_rise)  # peak slope of the raised cosine
        if rate > lim.dF_lm_max:
            out.append(f"t_rise: a {max(jumps):.0f} N step in {p.t_rise:.3f} s needs {rate:.0f} N/s, "
                       f"above the LM slew limit {lim.dF_lm_max:.0f} N/s")
        return out


# ---------------------------------------------------------------------------------------------------
class FreqResponseParams(SpringDamper):
    k_spring: Q("N/m", gt=0) = 100000.0  # N/m  stiffness of the LM spring (rack side)
    d_damper: Q("Ns/m", ge=0) = 12000.0  # Ns/m damping of the LM damper (rack side, zeta ~ 0.7)
    T_amp: Q("Nm", gt=0) = 4.0  # Nm  torque amplitude, motor side (paper Fig. 5: 0..4 Nm)
    amplitude: str = Field("ramp", pattern="^(ramp|constant)$")
    # "ramp": the amplitude grows linearly with the sweep from 0 to T_amp (the paper's "0..4 Nm from
    # 0 Hz - 8 Hz"), so the spring force at low frequency stays small; "constant": T_amp throughout
    f0: Q("Hz", ge=0) = 0.0  # Hz  start frequency
    f1: Q("Hz", gt=0) = 8.0  # Hz  end frequency
    T_sweep: Q("s", gt=0, le=3600) = 40.0  # s   sweep duration (linear chirp)
    t_fade: Q("s", ge=0, le=60) = 0.5  # s   fade-in/-out of the amplitude

    @model_validator(mode="after")
    def _check(self):
        return _check_sweep(self)

    def amp(self, t: float) -> float:
        env = fade(t, self.T_sweep, self.t_fade)
        if self.amplitude == "ramp":
            env *= min(max(t / self.T_sweep, 0.0), 1.0)
        return self.T_amp * env


def _lm_spring_damper(p: SpringDamper):
    def law(k: Tick):
        F = spring_damper_force(float(k.rd.x_r), rack_speed(k.rd, k.mech), p.k_spring, p.d_damper)
        k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, F
        k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_FREE, 0.0
        k.cmd.override_enable, k.cmd.T_override = True, 0.0
    return law


class FreqResponse(Procedure):
    name = "freq-response"
    title = "EPS-motor torque sine sweep, LM as spring-damper (frequency response T_em -> omega_rot)"
    paper = "Validation of Steering System Models, Fig. 5-6"
    Params = FreqResponseParams

    def plan(self, p: FreqResponseParams, mech: Mechanics) -> list[Step]:
        lm = _lm_spring_damper(p)

        def sweep(k: Tick):
            lm(k)
            t = k.t_step
            k.cmd.T_override = p.amp(t) * math.sin(chirp_phase(t, p.f0, p.f1, p.T_sweep))
        return [_quiet("pre", p.t_pre, p, lm),
                Step("sweep", "measure", p.T_sweep, sweep,
                     {"T_amp": p.T_amp, "f0": p.f0, "f1": p.f1, "T_sweep": p.T_sweep,
                      "amplitude": p.amplitude, "input": "T_override", "output": "omega_rot"}),
                _quiet("post", p.t_post, p, lm)]

    def check(self, p: FreqResponseParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = []
        if p.T_amp > lim.T_override_max:
            out.append(f"T_amp: {p.T_amp:.2f} Nm exceeds the override torque limit "
                       f"{lim.T_override_max:.2f} Nm")
        rate = _peak_slope(lambda t: p.amp(t) * math.sin(chirp_phase(t, p.f0, p.f1, p.T_sweep)), p.T_sweep)
        if rate > lim.dT_override_max:
            out.append(f"T_amp/f1: the sweep needs {rate:.1f} Nm/s, above the override slew limit "
                       f"{lim.dT_override_max:.1f} Nm/s")
        # quasi-static worst case: the spring takes the torque's rack force at the lowest frequency
        # where the amplitude is still large; bound with the amplitude at the rig's resonance
        m = mech.m_rack
        f_n = math.sqrt(p.k_spring / m) / (2 * math.pi)
        frac = 1.0 if p.amplitude == "constant" else min(1.0, max(f_n - p.f0, 0.0) / (p.f1 - p.f0))
        F_peak = p.T_amp * frac * mech.i_APA
        out += _spring_checks(p, F_peak, lim, mech, "lm")
        return out

