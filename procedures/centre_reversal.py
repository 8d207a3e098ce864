"""`centre-reversal`: slow rack-force reversals at low force around the rack centre, to measure the
lash between rack and tie rods.

The linear motor applies a force profile in force mode (F_lm = -F, so the load cell reads F_r = F):
from 0 to +F_amp, then `n_cycles` times a slow raised-cosine reversal to -F_amp, a hold, a reversal
back to +F_amp and a hold, then back to 0. The EPS motor holds the rack near the centre as a soft
spring-damper through the override, T_override = -(k x_r + d v_r) / i_APA (as in `sine-sweep`); the
steering wheel is free.

Two positions straddle the tie-rod joint: `x_r`, the linear-motor encoder at the tie-rod end, and the
rack position from the rotor angle, phi_rot / i_APA (the rotor drives the rack through the belt and
the ball gear, phi_rot = i_APA x_r). In steady contact the joint transmits the load-cell force
(m_t dv_t = F_ti - F_r), so the gap between them is

    g = phi_rot / i_APA - x_r = g0 + C F_r + (lash / 2) sign(F_r)

with C = 1/c_ti + 1/c_sc the compliance of tie-rod joint and ball gear and g0 the (arbitrary) zero of
phi_rot. The tie rod crosses the dead band while F_r passes zero, so the fit uses only the samples with
|F_r| >= F_fit_min, where the joint is in contact on one side or the other, and with the rack at rest
(|omega_rot| <= omega_fit_max): phi_rot passes the ECU filter (~2 ms) and x_r does not, so while the
rack slides the gap is off by its speed times that delay (9 um at 10 rad/s). a least-squares fit of
(g0, C, lash) over the hold and reversal steps gives the lash as the jump of the gap between the two
contact lines, and C as their common slope. Without lash the jump is zero and the gap is the
compliance line alone. The result (`lash`, `compliance`, their standard errors, the rack position
range) is logged as a `result` event.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from epsrig.config import Q
from estimator.params import Mechanics
from rig.config import Limits

from .base import (
    Procedure,
    ProcedureParams,
    Step,
    Tick,
    rack_speed,
    smooth_ramp,
    spring_damper_force,
)
from .safety import LM_FORCE, ROBOT_FREE


class CentreReversalParams(ProcedureParams):
    F_amp: Q("N", gt=0) = 300.0  # N     force amplitude of the reversals (F_r = +-F_amp)
    n_cycles: int = Field(3, ge=1, le=50)  # reversal pairs (+ -> - -> +)
    t_reverse: Q("s", gt=0, le=60) = 2.0  # s     raised-cosine reversal from +F_amp to -F_amp
    t_hold: Q("s", ge=0, le=60) = 1.0  # s     hold at each force level
    F_fit_min: Q("1", gt=0, lt=1) = 0.3  # fraction of F_amp: samples with |F_r| below it are not fitted
    omega_fit_max: Q("rad/s", gt=0) = 0.5  # samples with the rotor faster than this are not fitted
    k_spring: Q("N/m", gt=0) = 80000.0  # N/m   EPS spring holding the rack at the centre (rack side)
    d_damper: Q("Ns/m", ge=0) = 8000.0  # Ns/m  EPS damper (rack side)
    t_pre: Q("s", ge=0, le=60) = 1.0  # s     quiet time before the first ramp
    t_post: Q("s", ge=0, le=60) = 0.5  # s     quiet time after the last ramp


def _law(p: CentreReversalParams, F_of, record: bool):
    """EPS spring-damper on x_r, LM force F_of(tick), wheel free; `record` keeps the samples with the
    rack at rest as (F_r, gap, x_r)."""
    def law(k: Tick) -> None:
        c, rd = k.cmd, k.rd
        F = spring_damper_force(float(rd.x_r), rack_speed(rd, k.mech), p.k_spring, p.d_damper)
        c.override_enable, c.T_override = True, F / k.mech.i_APA
        c.robot_mode, c.omega_sw = ROBOT_FREE, 0.0
        c.lm_mode, c.F_lm = LM_FORCE, -F_of(k)
        if record:
            F_r, x_r, phi = float(rd.F_r), float(rd.x_r), float(rd.phi_rot)
            at_rest = abs(float(rd.omega_rot)) <= p.omega_fit_max  # NaN: not recorded
            if at_rest and math.isfinite(F_r) and math.isfinite(x_r) and math.isfinite(phi):
                k.shared.setdefault("gap", []).append((F_r, phi / k.mech.i_APA - x_r, x_r))
    return law


def fit_lash(F: np.ndarray, gap: np.ndarray, F_min: float) -> dict:
    """Least squares gap = g0 + C F + (lash / 2) sign(F) over |F| >= F_min (see module docstring)."""
    m = np.abs(F) >= F_min
    n_pos, n_neg = int(np.sum(m & (F > 0))), int(np.sum(m & (F < 0)))
    if min(n_pos, n_neg) < 10:
        return {"lash": math.nan, "compliance": math.nan, "n_pos": n_pos, "n_neg": n_neg}
    A = np.column_stack([np.ones(m.sum()), F[m], 0.5 * np.sign(F[m])])
    coef, *_ = np.linalg.lstsq(A, gap[m], rcond=None)
    res = gap[m] - A @ coef
    dof = max(1, len(res) - 3)
    cov = np.linalg.inv(A.T @ A) * float(res @ res) / dof
    return {"lash": float(coef[2]), "lash_se": float(math.sqrt(cov[2, 2])), "compliance": float(coef[1]),
            "compliance_se": float(math.sqrt(cov[1, 1])), "gap_offset": float(coef[0]),
            "residual_std": float(np.std(res)), "n_pos": n_pos, "n_neg": n_neg}


class CentreReversal(Procedure):
    name = "centre-reversal"
    title = "slow rack-force reversals at the centre: lash between rack (phi_rot/i_APA) and tie rod (x_r)"
    paper = "1-mass model eq. (1); tie-rod joint of the 5-mass model (Fig. 2)"
    Params = CentreReversalParams

    def plan(self, p: CentreReversalParams, mech: Mechanics) -> list[Step]:
        A = p.F_amp

        def ramp(F0: float, F1: float, T: float):
            return lambda k: smooth_ramp(k.t_step, T, F0, F1)

        def level(F: float):
            return lambda _k: F

        steps = [Step("pre", "settle", p.t_pre, _law(p, level(0.0), False), {"F_level": 0.0}),
                 Step("load +", "ramp", p.t_reverse / 2, _law(p, ramp(0.0, A, p.t_reverse / 2), True),
                      {"F_level": A, "F_from": 0.0})]
        if p.t_hold > 0:
            steps.append(Step("hold + #0", "hold", p.t_hold, _law(p, level(A), True), {"F_level": A}))
        for i in range(1, p.n_cycles + 1):
            for F0, F1, tag in ((A, -A, "-"), (-A, A, "+")):
                steps.append(Step(f"reverse {tag} #{i}", "ramp", p.t_reverse,
                                  _law(p, ramp(F0, F1, p.t_reverse), True),
                                  {"F_level": F1, "F_from": F0, "cycle": i}))
                if p.t_hold > 0:
                    steps.append(Step(f"hold {tag} #{i}", "hold", p.t_hold, _law(p, level(F1), True),
                                      {"F_level": F1, "cycle": i}))
        steps.append(Step("unload", "ramp", p.t_reverse / 2, _law(p, ramp(A, 0.0, p.t_reverse / 2), False),
                          {"F_level": 0.0, "F_from": A}))
        steps.append(Step("post", "settle", p.t_post, _law(p, level(0.0), False), {"F_level": 0.0}))
        return steps

    def results(self, shared: dict) -> dict:
        rec = np.asarray(shared.get("gap", []), float).reshape(-1, 3)
        p = shared["params"]
        out = fit_lash(rec[:, 0], rec[:, 1], p.F_fit_min * p.F_amp)
        out["x_r_min"] = float(rec[:, 2].min()) if len(rec) else math.nan
        out["x_r_max"] = float(rec[:, 2].max()) if len(rec) else math.nan
        out["method"] = ("gap phi_rot/i_APA - x_r = g0 + C F_r + lash/2 sign(F_r), |F_r| >= F_fit_min F_amp, "
                         "|omega_rot| <= omega_fit_max")
        return out

    def check(self, p: CentreReversalParams, lim: Limits, mech: Mechanics) -> list[str]:
        out = []
        if p.F_amp > lim.F_lm_max:
            out.append(f"F_amp: {p.F_amp:.0f} N exceeds the linear-motor force limit {lim.F_lm_max:.0f} N")
        x = p.F_amp / p.k_spring
        if x > 0.8 * lim.x_r_soft:
            out.append(f"k_spring: {p.F_amp:.0f} N on {p.k_spring:.0f} N/m moves the rack {x * 1e3:.1f} mm, "
                       f"more than 80 % of the soft limit {lim.x_r_soft * 1e3:.1f} mm")
        if p.F_amp / mech.i_APA > lim.T_override_max:
            out.append(f"F_amp: holding {p.F_amp:.0f} N needs {p.F_amp / mech.i_APA:.2f} Nm, more than the "
                       f"override torque limit {lim.T_override_max:.2f} Nm")
        rate = math.pi * p.F_amp / p.t_reverse  # peak slope of the raised-cosine reversal
        if rate > lim.dF_lm_max:
            out.append(f"t_reverse: the reversal needs {rate:.0f} N/s, more than the linear-motor slew limit "
                       f"{lim.dF_lm_max:.0f} N/s")
        return out
