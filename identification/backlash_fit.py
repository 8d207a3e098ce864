"""The tie-rod mass of the `backlash` effect, fitted where its term acts: on the rack-force estimate.

The term (estimator.effects.builtin.Backlash) is m_t (a_t - a_r) / i_APA with a_t - a_r = -d2g/dt2,
g = phi_rot/i_APA - x_r. It acts during the gap crossings, ~8 ms each; the effect fit's rows are
block means of a low-passed balance (effect_data.BLOCK, LOWPASS) and the measured friction carries
the rotor acceleration through a 9-sample zero-phase derivative, so the sweep's blocks do not see it
(measured: m_t comes out at the bound 0, or -28 kg unconstrained, on a sweep of a plant with 0.3 mm
lash and 5.76 kg tie rods). The estimator sees it sample by sample: its rack-force error on the
dynamic logs of the fit (not the validation sweep) is the data.

F_r_hat is linear in T_extra up to the load-dependent friction, which uses F_r_hat itself, so the
error is e(m) ~ e0 - m d with d = (F_hat(M_PROBE) - F_hat(0)) / M_PROBE, and m = <e0, d>/<d, d> in
closed form, clipped to the effect's bounds. `check` reports the error at that m from a third run
(the linearisation is then verified, not assumed).
"""

from __future__ import annotations

import numpy as np

from estimator.effects import estimate_with_effects
from estimator.params import EffectEntry

from .effect_data import LogData
from .segments import DYNAMIC_PROCEDURES

#: logs whose gap crossings the estimate is fitted on: the dynamic ones, where the rack slides through
#: the gap. Not the preload-id (the force keeps one sign in a window) nor the centre-reversal: its
#: crossings are slow, at rest, and its estimate error is the standstill's (measured: 53 N RMS with
#: the sweep, against 21 N on the sweep alone), which pulls m_t to 0.4 kg
CROSSING_PROCEDURES = DYNAMIC_PROCEDURES

M_PROBE = 5.0          # kg   the probe mass of the linearisation (the order of a tie rod + clevis)
M_MAX = 200.0          # kg   the effect's bound


def with_tie_rod_mass(params, m_t: float):
    ents = [e for e in params.effects if e.name != "backlash"]
    ents.append(EffectEntry(name="backlash", params={"m_t": float(m_t)}))
    return params.model_copy(update={"effects": ents})


def _errors(logs: list[LogData], params) -> np.ndarray:
    out = []
    for lg in logs:
        F_hat = np.asarray(estimate_with_effects(params, lg.raw)["F_r_hat"], float)
        out.append(np.asarray(lg.raw["F_r"], float) - F_hat)
    return np.concatenate(out) if out else np.zeros(0)


def fit_tie_rod_mass(logs: list[LogData], params) -> dict | None:
    """m_t from the rack-force error of the offline estimator on the logs of CROSSING_PROCEDURES with
    x_r (module docstring); None without such a log. `params` holds the other effects and eq. (3)."""
    logs = [lg for lg in logs if lg.procedure in CROSSING_PROCEDURES and "x_r" in lg.raw and "phi_rot" in lg.raw]
    if not logs:
        return None
    e0 = _errors(logs, with_tie_rod_mass(params, 0.0))
    d = (e0 - _errors(logs, with_tie_rod_mass(params, M_PROBE))) / M_PROBE
    ok = np.isfinite(e0) & np.isfinite(d)
    dd = float(d[ok] @ d[ok])
    m = float(np.clip(e0[ok] @ d[ok] / dd, 0.0, M_MAX)) if dd > 0 else 0.0
    e1 = _errors(logs, with_tie_rod_mass(params, m))
    ok &= np.isfinite(e1)

    def rms(e: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e[ok] ** 2)))

    return {"m_t": m, "rack_force_rmse_without": rms(e0), "rack_force_rmse_with": rms(e1),
            "logs": [lg.name for lg in logs], "samples": int(ok.sum()),
            "method": f"least squares of the offline estimator's rack-force error in m_t (linearised "
                      f"with a {M_PROBE:g} kg probe, checked by a run at the fitted value)"}
