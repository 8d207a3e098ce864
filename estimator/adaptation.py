"""Friction-level adaptation (paper "Friction Adaptation"): error injection (Fig. 13) and the update
logic of the torque-injection procedure (Fig. 14).

Error injection (EI), Fig. 13 — runs inside the estimator kernel (`estimator.core._step`, step 9) so
that the adapted offsets feed the friction compensation at once. Conditions (all must hold), from the
`[estimator.adaptation]` settings:
    omega_min <= |omega_rot| <= omega_max    small, non-zero speed (the rack slides slowly)
    |T_sen| <= T_sen_max                     low column torque (paper: T_sen < 1 Nm)
    |phi_rot / i_APA| <= x_r_max             centre position: rack force ~ 0
    sign(omega_rot) == sign(z)               gross sliding, not on a hysteresis branch of z
Then the friction model output T_f_model (LuGre, eq. 2, with the current k0±) is compared to the torque
input of the steering system with F_r = 0, T_in = T_1m - T_extra - J_1m * domega_rot, and the error goes
through the gain g_k = 1/tau into the integrator of the direction of motion:
    omega_rot > 0:  dk0_pos/dt = +(T_in - T_f_model) / tau
    omega_rot < 0:  dk0_neg/dt = -(T_in - T_f_model) / tau     (T_f < 0 there)
clamped to [k0_min, k0_max]. A fixed point is reached when the model friction equals the input torque.

API:
    est = Estimator(params, adapt=True)             # online, k0 in est.k0 after each step
    res = error_injection_run(params, signals)      # offline: traces and final k0_pos / k0_neg
    k0 = torque_injection_update(T_1m_values, direction, p)   # from the torque-injection procedure

Torque injection (TI): the procedure ramps an injected EPS torque at F_r ~ 0 until the rotor moves
(or the column torque changes) and records the joint input T_1m (eq. 1a) at that moment, once per
repetition and direction. `torque_injection_update` turns those breakaway torques into the new offset of
that direction by eq. (3) solved for k0: k0 = |T_1m| - kw |omega_rot| - kr |F_r|, robustly combined over
repetitions with the median.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence

import numpy as np

from estimator.offline import estimate_log_arrays


def error_injection_run(params, signals: dict, *, T_extra=None, settings=None, fc: bool = True) -> dict:
    """Offline error-injection adaptation over a log (same kernel as the online estimator).

    Returns {"k0_pos": final, "k0_neg": final, "k0_pos_trace": array, "k0_neg_trace": array,
    "adapt": array (+1 / -1 / 0: which integrator ran), "active_fraction": float, "out": full output}.
    """
    out = estimate_log_arrays(params, signals, fc=fc, adapt=True, T_extra=T_extra, settings=settings)
    kp, kn = out["k0_pos"], out["k0_neg"]
    good = np.isfinite(kp)
    last = int(np.flatnonzero(good)[-1]) if good.any() else -1
    return {
        "k0_pos": float(kp[last]) if last >= 0 else float(params.friction.k0_pos),
        "k0_neg": float(kn[last]) if last >= 0 else float(params.friction.k0_neg),
        "k0_pos_trace": kp, "k0_neg_trace": kn, "adapt": out["adapt"],
        "active_fraction": float(np.mean(np.abs(np.nan_to_num(out["adapt"])) > 0)),
        "out": out,
    }


def torque_injection_update(T_1m: Sequence[float], direction: int, p=None, *,
                            omega_rot: Sequence[float] | None = None, F_r: Sequence[float] | None = None,
                            kw: float | None = None, kr: float | None = None) -> float:
    """New friction offset k0 of one direction from the breakaway torques of torque injection (Fig. 14).

    T_1m: joint input torque (Nm, eq. 1a) at each detected breakaway of that direction;
    direction: +1 (k0_pos) or -1 (k0_neg); p: any object with kw_pos/kw_neg/kr_pos/kr_neg (the prior
    eq. 3 parameters, e.g. the procedure's params or EpsParams.friction), or pass kw/kr directly;
    omega_rot / F_r: speed and load at each breakaway (same length), to remove the speed and load terms
    of eq. (3); when not given they count as zero (F_r ~ 0 is a precondition of torque injection).
    Returns max(0, median_i(|T_1m_i| - kw |omega_i| - kr |F_r_i|)) (median: robust to one bad ramp).
    """
    if direction not in (1, -1):
        raise ValueError("direction must be +1 or -1")
    T = [abs(float(v)) for v in T_1m if np.isfinite(v)]
    if not T:
        raise ValueError("torque_injection_update: no finite breakaway torque")
    if kw is None:
        kw = 0.0 if p is None else float(getattr(p, "kw_pos" if direction > 0 else "kw_neg", 0.0))
    if kr is None:
        kr = 0.0 if p is None else float(getattr(p, "kr_pos" if direction > 0 else "kr_neg", 0.0))
    w = [abs(float(v)) for v in omega_rot] if omega_rot is not None else [0.0] * len(T)
    F = [abs(float(v)) for v in F_r] if F_r is not None else [0.0] * len(T)
    if len(w) != len(T) or len(F) != len(T):
        raise ValueError("torque_injection_update: omega_rot / F_r must have one value per T_1m")
    k0 = [Ti - kw * wi - kr * Fi for Ti, wi, Fi in zip(T, w, F, strict=True)]
    return max(0.0, float(statistics.median(k0)))
