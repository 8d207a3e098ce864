"""`torque-injection`: friction-offset adaptation by injected EPS torque (paper, "Friction
Adaptation / Torque Injection", Fig. 14).

Preconditions of the paper (rack force ~ 0, low column torque, rack near the centre) are made on the
rig: the linear motor holds zero force, the steering wheel is free, and every injection starts after
a re-centring step. The override torque is then ramped (rate `T_rate`) in one direction until the
rotor moves (|omega_rot| > `omega_detect` for `n_detect` ticks) or the column torque exceeds
`T_sen_max` (the paper's "change in driver torque"); the torque is set to zero and the joint input at
that moment, T_1m = T_em + (i_pi / i_APA) T_sen (eq. 1a), is the breakaway value. With F_r ~ 0 and
the speed still small, eq. (3) reduces to T_fs = k0+- (+ the small kw, kr terms, which are removed
with the current parameters), so the mean breakaway torque per direction is the new offset k0+ / k0-.

The prior parameters (to remove the speed and load terms and to report the change) are the run's
`--params` file. The update is `estimator.adaptation.torque_injection_update` (the median of the
breakaway samples, robust to one late detection). The new values go into a `result` event (`k0_pos`, `k0_neg`, their spread,
the previous values) and into the engine's return value.
"""

from __future__ import annotations

import math
import statistics

from pydantic import Field

from epsrig.config import Q
from estimator.adaptation import torque_injection_update
from estimator.params import Mechanics, StaticFriction
from rig.config import Limits

from .base import Procedure, ProcedureParams, Step, Tick, finite, rack_speed, spring_damper_force
from .safety import LM_FORCE, ROBOT_FREE


class TorqueInjectionParams(ProcedureParams):
    T_rate: Q("Nm/s", gt=0) = 0.2  # Nm/s  ramp rate of the injected torque
    T_max: Q("Nm", gt=0) = 1.0  # Nm    give up a ramp at this torque (no breakaway: a fault in the log)
    omega_detect: Q("rad/s", gt=0) = 1.0  # rad/s rotor speed that counts as motion
    n_detect: int = Field(3, ge=1, le=100)  # consecutive ticks above omega_detect
    T_sen_max: Q("Nm", gt=0) = 1.0  # Nm    column torque that ends a ramp (paper: T_sen < 1 Nm)
    reps: int = Field(3, ge=1, le=100)  # injections per direction
    t_rest: Q("s", ge=0, le=30) = 0.3  # s     zero torque after each injection
    t_center: Q("s", gt=0, le=30) = 1.0  # s     re-centring (EPS as a soft spring-damper) before each
    k_center: Q("N/m", gt=0) = 20000.0  # N/m   stiffness of the re-centring spring (rack side)
    d_center: Q("Ns/m", ge=0) = 6000.0  # Ns/m  damping of the re-centring (rack side)


def _lm_zero(k: Tick) -> None:
    k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, 0.0
    k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_FREE, 0.0


def prior_friction(shared: dict) -> StaticFriction:
    """The prior eq. (3) parameters: the run's `--params` file (default config/eps.toml)."""
    eps = shared.get("eps")
    return eps.friction if eps is not None else StaticFriction()


def breakaway_k0(T_1m: float, omega_rot: float, F_r: float, direction: int, fr: StaticFriction) -> float:
    """k0 of one direction from a breakaway sample: eq. (3) solved for the offset,
    k0 = |T_1m| - kw |omega_rot| - kr |F_r| (speed and load terms from the prior parameters)."""
    kw, kr = (fr.kw_pos, fr.kr_pos) if direction > 0 else (fr.kw_neg, fr.kr_neg)
    return max(0.0, abs(T_1m) - kw * abs(finite(omega_rot)) - kr * abs(finite(F_r)))


class TorqueInjection(Procedure):
    name = "torque-injection"
    title = "friction-offset adaptation: ramped injected torque until motion, updates k0+ / k0-"
    paper = "Friction Adaptation, Torque Injection; Fig. 14"
    Params = TorqueInjectionParams

    def plan(self, p: TorqueInjectionParams, mech: Mechanics) -> list[Step]:
        steps: list[Step] = []
        t_ramp = p.T_max / p.T_rate

        def center(k: Tick):
            _lm_zero(k)
            F = spring_damper_force(float(k.rd.x_r), rack_speed(k.rd, k.mech), p.k_center, p.d_center)
            k.cmd.override_enable, k.cmd.T_override = True, F / k.mech.i_APA

        def rest(k: Tick):
            _lm_zero(k)
            k.cmd.override_enable, k.cmd.T_override = True, 0.0

        for rep in range(1, p.reps + 1):
            for d in (1, -1):
                sign = "+" if d > 0 else "-"
                steps.append(Step(f"center {sign}#{rep}", "return", p.t_center, center,
                                  {"direction": d, "rep": rep}))

                def inject(k: Tick, d=d):
                    _lm_zero(k)
                    k.cmd.override_enable, k.cmd.T_override = True, d * p.T_rate * k.t_step

                def moved(k: Tick, d=d):
                    rd = k.rd
                    w = finite(rd.omega_rot)
                    n = k.state.get("n", 0) + 1 if d * w > p.omega_detect else 0
                    k.state["n"] = n
                    T_1m = finite(rd.T_em) + k.mech.i_pi / k.mech.i_APA * finite(rd.T_sen)
                    k.state["sample"] = (k.t, T_1m, w, finite(rd.F_r), finite(rd.T_sen), k.cmd.T_override)
                    if n >= p.n_detect:
                        k.state["why"] = "motion"
                        return True
                    if abs(finite(rd.T_sen)) > p.T_sen_max:
                        k.state["why"] = "T_sen"
                        return True
                    return False

                def done(k: Tick, d=d, rep=rep):
                    s = k.state.get("sample")
                    why = k.state.get("why", "timeout")
                    if s is None:
                        return {"direction": d, "rep": rep, "detected": False, "why": why}
                    t, T_1m, w, F_r, T_sen, T_inj = s
                    rec = {"direction": d, "rep": rep, "detected": why != "timeout", "why": why,
                           "t_break": t, "T_1m": T_1m, "T_injected": T_inj, "omega_rot": w, "F_r": F_r,
                           "T_sen": T_sen, "k0": breakaway_k0(T_1m, w, F_r, d, prior_friction(k.shared))}
                    if rec["detected"]:
                        k.shared.setdefault("breakaway", []).append(rec)
                    return rec

                steps.append(Step(f"inject {sign}#{rep}", "measure", t_ramp, inject,
                                  {"direction": d, "rep": rep, "T_rate": p.T_rate},
                                  until=moved, on_end=done, expected=min(t_ramp, 0.15 / p.T_rate)))
                steps.append(Step(f"rest {sign}#{rep}", "settle", p.t_rest, rest, {"direction": d, "rep": rep}))
        steps.append(Step("center end", "return", p.t_center, center, {}))
        return steps

    def results(self, shared: dict) -> dict:
        recs = shared.get("breakaway", [])
        fr = prior_friction(shared)
        out = {"k0_pos_prior": fr.k0_pos, "k0_neg_prior": fr.k0_neg}
        for d, key in ((1, "k0_pos"), (-1, "k0_neg")):
            vals = [r["k0"] for r in recs if r["direction"] == d]
            out[f"n_{key}"] = len(vals)
            if not vals:
                out[key] = out[f"{key}_prior"]
                out[f"{key}_std"] = math.nan
                continue
            rs = [r for r in recs if r["direction"] == d]
            out[key] = float(torque_injection_update([r["T_1m"] for r in rs], d, fr,
                                                     omega_rot=[r["omega_rot"] for r in rs],
                                                     F_r=[r["F_r"] for r in rs]))
            out[f"{key}_std"] = statistics.stdev(vals) if len(vals) > 1 else 0.0
        out["method"] = "estimator.adaptation.torque_injection_update (median, eq. 3)"
        return out

    def check(self, p: TorqueInjectionParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = []
        if p.T_max > lim.T_override_max:
            out.append(f"T_max: {p.T_max:.2f} Nm exceeds the override torque limit {lim.T_override_max:.2f} Nm")
        if p.T_rate > lim.dT_override_max:
            out.append(f"T_rate: {p.T_rate:.2f} Nm/s exceeds the override slew limit "
                       f"{lim.dT_override_max:.2f} Nm/s")
        return out

