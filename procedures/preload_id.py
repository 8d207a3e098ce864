"""`preload-id`: static friction map at constant speed under rack preload (paper, "Measurement and
Identification of Friction Model", Fig. 4).

For every preload F_preload (N, rack force as the load cell sees it, eq. 1d sign: + = LM pushing the
rack towards -x_r) the linear motor holds the preload in force mode (F_lm = -F_preload), the EPS
override compensates it (T_override = F_preload / i_APA, so the rotor sees no net load), and the
steering robot holds a constant steering-wheel speed omega_sw = omega_rot * i_pi / i_APA, so the rotor
turns at the target omega_rot. In that state eq. (1d) with domega = 0 leaves the friction
T_f = T_1m - F_r / i_APA, which `identification` reads from the `measure` windows.

Zero check first (`t_zero` > 0): a `zero` step at rest with the steering wheel released, the
override off and no linear-motor force. The wheel is free, so the column carries only the wheel's own
inertia and bearing drag, both zero at rest (plant: J_sw domega_sw = T_robot - T_tb - b_sw omega_sw
with T_robot = 0), and the torsion bar is untwisted: the true T_sen is zero and what the sensor reads
is its offset (the `torque_offset` effect of `identification.effect_fit` is fitted on these samples).

Per preload: ramp (LM and override together, robot holding still), then for every speed and
repetition a `+` pass and a `-` pass (each: accelerate, settle, measure, brake; the two passes bring
the rack back to where it started), then a `return` to the rack centre. A settle step lasts at least
`t_settle` and ends once the rotor speed has stayed within `settle_tol` of the target for `t_settled`
(at most `t_settle_max`): after a reversal the torsion bar first winds up to the other side while
the rotor sticks, which at low speeds takes longer than at high ones.

Preloads may be negative (the linear motor pulls: the load acts the other way on the rack), which
separates kr+ / kr- from a motor torque-gain error (both scale with |F_r| when all preloads have one
sign). `order = "given"` runs the preloads and, per preload, the speeds as listed; `order = "random"`
runs a seeded permutation of both (`order_seed`, by default `seed`), so that a slow drift (e.g.
temperature) is not aligned with the preload or speed schedule.
"""

from __future__ import annotations

import math
import random
from typing import Literal

from pydantic import Field, model_validator

from epsrig.config import Q
from estimator.params import Mechanics
from rig.config import Limits

from .base import Procedure, ProcedureParams, Step, Tick, smooth_ramp
from .safety import LM_FORCE, LM_OFF, ROBOT_FREE, ROBOT_VELOCITY


class PreloadIdParams(ProcedureParams):
    # both load signs: the sweep and the road load the rack both ways, and only both signs tell a
    # load-direction friction and a motor torque-gain error from kr+ / kr- (4-quadrant map)
    preloads: list[float] = Field([-3000.0, -1500.0, 0.0, 1500.0, 3000.0], min_length=1,
                                  json_schema_extra={"unit": "N"})  # N, F_r
    omega_rot: list[float] = Field([2.0, 5.0, 10.0, 20.0, 40.0], min_length=1,
                                   json_schema_extra={"unit": "rad/s"})  # rad/s magnitudes
    reps: int = Field(2, ge=1, le=100)  # repetitions of each (preload, speed) pair
    t_zero: Q("s", ge=0, le=60) = 1.0  # initial sensor zero check at rest (wheel free, no force); 0 = none
    t_preload_ramp: Q("s", gt=0, le=60) = 1.0  # ramp of LM force and compensation to a new preload
    t_accel: Q("s", gt=0, le=10) = 0.2  # speed ramp up to omega_rot
    t_settle: Q("s", ge=0, le=10) = 0.3  # min. constant-speed time before the measuring window
    t_settle_max: Q("s", gt=0, le=60) = 2.0  # max. settle time (after a reversal the torsion bar winds up)
    settle_tol: Q("1", gt=0, le=1) = 0.1  # settled: |omega_rot - target| < tol * |target| (>= 0.2 rad/s)
    t_settled: Q("s", gt=0, le=10) = 0.05  # ... for this long
    t_measure: Q("s", gt=0, le=60) = 0.6  # measuring window at constant speed (a `measure` step)
    t_brake: Q("s", gt=0, le=10) = 0.2  # speed ramp down to 0
    t_return: Q("s", gt=0, le=30) = 1.5  # re-centring the rack after each preload
    return_tau: Q("s", gt=0, le=10) = 0.3  # time constant of the re-centring position loop
    return_speed_max: Q("rad/s", gt=0) = 20.0  # rotor speed limit while re-centring
    order: Literal["given", "random"] = "given"  # schedule of preloads and speeds
    order_seed: int | None = None  # seed of the "random" schedule (None: `seed`)

    @model_validator(mode="after")
    def _check(self):
        if any(w <= 0 for w in self.omega_rot):
            raise ValueError("omega_rot: speeds are magnitudes > 0 rad/s (both directions are run)")
        return self


def schedule(p) -> list[tuple[float, list[float]]]:
    """(preload, speeds) in run order: as listed, or a seeded permutation of the preloads and of
    the speeds per preload (`order = "random"`)."""
    if p.order == "given":
        return [(F, list(p.omega_rot)) for F in p.preloads]
    rng = random.Random(p.seed if p.order_seed is None else p.order_seed)
    Fs = list(p.preloads)
    rng.shuffle(Fs)
    out = []
    for F in Fs:
        ws = list(p.omega_rot)
        rng.shuffle(ws)
        out.append((F, ws))
    return out


def preload_checks(preloads: list[float], lim: Limits, mech: Mechanics, T_extra: float = 0.0) -> list[str]:
    """Preloads against the LM force, rack force and override torque limits (compensation
    |F| / i_APA plus `T_extra` Nm of a controller on top)."""
    out = []
    Fm = max(abs(F) for F in preloads)
    if Fm > lim.F_lm_max:
        out.append(f"preloads: {Fm:.0f} N exceeds the linear-motor force limit {lim.F_lm_max:.0f} N")
    if Fm > 0.9 * lim.F_r_max:
        out.append(f"preloads: {Fm:.0f} N leaves < 10 % margin to the rack force limit {lim.F_r_max:.0f} N")
    if Fm / mech.i_APA + T_extra > lim.T_override_max:
        out.append(f"preloads: compensation {Fm / mech.i_APA:.2f} Nm" + (
            f" + controller {T_extra:.2f} Nm" if T_extra else "") + " exceeds the override torque limit "
            f"{lim.T_override_max:.2f} Nm")
    return out


def settle_until(w: float, tol: float, t_settle: float, t_settled: float):
    """`until` of a settle step: at least t_settle, and |omega_rot - w| < tol for t_settled."""
    def settled(k: Tick) -> bool:
        ok = abs(float(k.rd.omega_rot) - w) < tol  # NaN: not settled
        k.state["n"] = n = k.state.get("n", 0) + 1 if ok else 0
        return k.t_step >= t_settle and n * k.dt >= t_settled
    return settled


def _hold_preload(F_preload: float):
    def law(k: Tick) -> None:
        c = k.cmd
        c.lm_mode, c.F_lm = LM_FORCE, -F_preload
        c.override_enable, c.T_override = True, F_preload / k.mech.i_APA
    return law


def _release(k: Tick) -> None:
    """Everything off: override released, no linear-motor force, steering wheel free."""
    c = k.cmd
    c.override_enable, c.T_override = False, 0.0
    c.lm_mode, c.F_lm = LM_OFF, 0.0
    c.robot_mode, c.omega_sw = ROBOT_FREE, 0.0


class PreloadId(Procedure):
    name = "preload-id"
    title = "constant-speed friction identification under rack preload (2Q static map)"
    paper = "Measurement and Identification of Friction Model; Fig. 4"
    Params = PreloadIdParams

    def plan(self, p: PreloadIdParams, mech: Mechanics) -> list[Step]:
        steps: list[Step] = []
        if p.t_zero > 0:
            steps.append(Step("zero check", "zero", p.t_zero, _release, {"F_preload": 0.0}))
        F_prev = 0.0
        for F, speeds in schedule(p):
            def ramp_law(k: Tick, F0=F_prev, F1=F, T=p.t_preload_ramp):
                Fp = smooth_ramp(k.t_step, T, F0, F1)
                _hold_preload(Fp)(k)
                k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, 0.0
            steps.append(Step(f"preload {F:.0f} N", "ramp", p.t_preload_ramp, ramp_law,
                              {"F_preload": F, "F_from": F_prev}))
            hold = _hold_preload(F)
            for w in speeds:
                for rep in range(1, p.reps + 1):
                    for sign in (1.0, -1.0):
                        steps += self._pass(p, mech, F, sign * w, rep, hold)
            steps.append(self._return(p, F, hold))
            F_prev = F
        if F_prev != 0.0:
            def down_law(k: Tick, F0=F_prev, T=p.t_preload_ramp):
                _hold_preload(smooth_ramp(k.t_step, T, F0, 0.0))(k)
                k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, 0.0
            steps.append(Step("unload", "ramp", p.t_preload_ramp, down_law,
                              {"F_preload": 0.0, "F_from": F_prev}))
        return steps

    @staticmethod
    def _pass(p: PreloadIdParams, mech: Mechanics, F: float, w: float, rep: int, hold) -> list[Step]:
        w_sw = mech.omega_sw_of(w)
        tag = f"{F:.0f} N {w:+.1f} rad/s #{rep}"
        ev = {"omega_rot_target": w, "omega_sw_target": w_sw, "F_preload": F, "rep": rep}

        def accel(k: Tick):
            hold(k)
            k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, smooth_ramp(k.t_step, p.t_accel, 0.0, w_sw)

        def const(k: Tick):
            hold(k)
            k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, w_sw

        def brake(k: Tick):
            hold(k)
            k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, smooth_ramp(k.t_step, p.t_brake, w_sw, 0.0)

        settled = settle_until(w, max(p.settle_tol * abs(w), 0.2), p.t_settle, p.t_settled)
        out = [Step(f"accel {tag}", "ramp", p.t_accel, accel, dict(ev)),
               Step(f"settle {tag}", "settle", max(p.t_settle_max, p.t_settle), const, dict(ev), until=settled,
                    expected=p.t_settle + 0.15)]
        out += [Step(f"measure {tag}", "measure", p.t_measure, const, dict(ev)),
                Step(f"brake {tag}", "ramp", p.t_brake, brake, dict(ev))]
        return out

    @staticmethod
    def _return(p: PreloadIdParams, F: float, hold) -> Step:
        def law(k: Tick):
            hold(k)
            x = float(k.rd.x_r)
            w = 0.0 if not math.isfinite(x) else -x * k.mech.i_APA / p.return_tau
            w = max(-p.return_speed_max, min(p.return_speed_max, w))
            k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, k.mech.omega_sw_of(w)
        return Step(f"return {F:.0f} N", "return", p.t_return, law, {"F_preload": F})

    def check(self, p: PreloadIdParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = preload_checks(p.preloads, lim, mech)
        wm = max(p.omega_rot)
        if mech.omega_sw_of(wm) > lim.omega_sw_max:
            out.append(f"omega_rot: {wm:.1f} rad/s needs omega_sw = {mech.omega_sw_of(wm):.2f} rad/s "
                       f"> limit {lim.omega_sw_max:.2f} rad/s")
        travel = wm * (p.t_accel / 2 + p.t_settle + p.t_measure + p.t_brake / 2) / mech.i_APA
        if travel > 0.8 * lim.x_r_soft:
            out.append(f"omega_rot: a {wm:.1f} rad/s pass moves the rack {travel * 1e3:.1f} mm, more than "
                       f"80 % of the soft limit {lim.x_r_soft * 1e3:.1f} mm")
        return out
