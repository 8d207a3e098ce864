"""The backlash effect: lash (and compliance) between rack and tie rods, with what tells it apart.

The friction balance barely sees it: the term acts during the gap crossings, ~8 ms each, so the
logs must hold the rack at rest near the centre under a low force of both signs (the excitation
check, and the lash test of identification.experiment_design on the same samples:
`rest_near_centre`), which the centre-reversal produces. Its tie-rod mass is fitted where the term
acts, on the rack-force estimate (`fit_tie_rod_mass`, the effect's refit step): the effect fit's
rows are block means of a low-passed balance and the measured friction carries the rotor
acceleration through a 9-sample zero-phase derivative, so a sweep's blocks do not see it (measured:
m_t comes out at the bound 0, or -28 kg unconstrained, on a sweep of a plant with 0.3 mm lash and
5.76 kg tie rods). The estimator sees it sample by sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from estimator.params import EffectEntry

from .core import Effect, Experiment, Param, RecordedLog, RefitStep, excitation_record

#: the rack at rest (|omega_rot| < REST_OMEGA) near the centre (|x_r| < CENTRE_X) under a low force of
#: either sign (LASH_F_MIN <= |F_r| <= LASH_F_MAX), at least MIN_REST_S on each side
REST_OMEGA = 0.5              # rad/s
CENTRE_X = 0.01               # m
LASH_F_MIN, LASH_F_MAX = 50.0, 1000.0   # N
MIN_REST_S = 0.5              # s
M_PROBE = 5.0          # kg   the probe mass of the linearisation (the order of a tie rod + clevis)
M_MAX = 200.0          # kg   the bound of m_t


def rest_near_centre(sig: dict, valid: np.ndarray) -> np.ndarray:
    """Samples with the rack at rest near the centre under a low force (module constants): where the
    gap g = phi_rot/i_APA - x_r sits on one contact line or the other."""
    aF = np.abs(sig["F_r"])
    return (valid & (np.abs(sig["omega_rot"]) < REST_OMEGA) & (np.abs(sig["x_r"]) < CENTRE_X)
            & (aF >= LASH_F_MIN) & (aF <= LASH_F_MAX))


class Backlash(Effect):
    name = "backlash"
    summary = "lash (and compliance) between rack and tie rods: the tie rods move against the rack"
    doc = ("Around the centre position there is a small lash between the rack and the tie rods (the "
           "paper's torque-injection section relies on it: the rack moves before the tyre force acts). "
           "Whenever the tie-rod force reverses the joint crosses the gap: for that moment the rack "
           "carries no tie-rod force and the tie rods (mass m_t, between the joint and the load cell) "
           "move on their own, pushed by the load cell's force alone, then hit the other flank. Eq. (1d) "
           "with the full J_1m assumes they move with the rotor. The term replaces their share "
           "of the inertia, m_t a_r with a_r = domega/i_APA, by m_t a_t with their own acceleration a_t, "
           "measured as the second derivative of the rack position x_r (the linear-motor encoder at the "
           "tie-rod end): a_t - a_r = -d2g/dt2 with the gap g = phi_rot/i_APA - x_r that the "
           "centre-reversal's lash test reads. No gate, no lash width: the measured gap says when and "
           "how far the joint moves, and outside the gap (and without lash) the term is zero up to the "
           "joint's compliance. The derivative is fast (TAU_GAP = 0.5 ms): the gap is crossed in "
           "~sqrt(2 lash m_t / F_r) ~ 8 ms, which a 4 ms filter would smear out.")
    equation = "T_extra = -(m_t / i_APA) d2g/dt2,  g = phi_rot / i_APA - x_r   [= m_t (a_t - a_r) / i_APA]"
    params = [
        Param("m_t", "kg", 0.0, "2..20", bounds=(0.0, M_MAX),
              doc="mass between the tie-rod joint and the load cell (tie rods, clevis)"),
    ]
    uses = ("x_r", "phi_rot")
    hint = ("the residual appears where the rack force reverses near the centre: the tie rods move "
            "against the rack (lash between rack and tie rods)")
    experiment = Experiment("centre-reversal", {}, {"n_cycles": "2", "t_hold": "0.8"})
    breaks_confound = True

    def columns_of(self, sig, nl):
        # the tie rods m_t move with x_r (a_t), not with the rotor (a_r): eq. (1d) with the full
        # J_1m is then short by m_t (a_t - a_r) / i_APA, and a_t - a_r = -d2g/dt2
        return {"m_t": -sig["ddgap"] / sig["i_APA"]}

    def excitation_of(self, data):
        """Seconds at rest near the centre under a low force of each sign, in every log (also one
        without sliding: a centre-reversal)."""
        pos = neg = 0.0
        for sig, valid in data.full_rate():
            if "x_r" not in sig:
                continue
            m = rest_near_centre(sig, valid)
            pos += float((m & (sig["F_r"] > 0)).sum()) * sig["dt"]
            neg += float((m & (sig["F_r"] < 0)).sum()) * sig["dt"]
        return excitation_record(min(pos, neg), MIN_REST_S,
                                 f"rack at rest near the centre (|x_r| < {CENTRE_X * 1e3:.0f} mm) under a low "
                                 f"force: {pos:.2f} s with F_r > 0, {neg:.2f} s with F_r < 0 (needs {MIN_REST_S} s "
                                 "each side)")

    def refit_step_of(self, params, logs):
        """The tie-rod mass from the rack-force estimate of the dynamic logs (`fit_tie_rod_mass`; JSON
        `backlash_mass`, [fit.backlash_mass]); unchanged when no log crosses the gap dynamically."""
        tm = fit_tie_rod_mass(logs, params)
        if tm is None:
            return RefitStep(params, notes=["backlash: no dynamic log with x_r among these, so its tie-rod mass m_t "
                                            "stays at its start value (a sine sweep crosses the gap)"])
        note = (f"backlash: m_t = {tm['m_t']:.2f} kg from the rack-force estimate on "
                f"{', '.join(Path(n).name for n in tm['logs'])} (RMS {tm['rack_force_rmse_without']:.1f} -> "
                f"{tm['rack_force_rmse_with']:.1f} N there)")
        fit = {**(params.fit or {}), "backlash_mass": dict(tm)}
        return RefitStep(with_tie_rod_mass(params, tm["m_t"]).model_copy(update={"fit": fit}),
                         {"backlash_mass": tm}, [note])


BACKLASH = Backlash()


def with_tie_rod_mass(params, m_t: float):
    """EpsParams with the backlash entry at tie-rod mass `m_t` (kg), replacing any other."""
    ents = [e for e in params.effects if e.name != BACKLASH.name]
    ents.append(EffectEntry(name=BACKLASH.name, params={"m_t": float(m_t)}))
    return params.model_copy(update={"effects": ents})


def _errors(logs: Sequence[RecordedLog], params) -> np.ndarray:
    out = [np.asarray(lg.rack_force_error(params), float) for lg in logs]
    return np.concatenate(out) if out else np.zeros(0)


def fit_tie_rod_mass(logs: Sequence[RecordedLog], params) -> dict | None:
    """m_t from the rack-force error of the offline estimator on the dynamic `logs` with x_r (the
    sine sweep, a step: the rack slides through the gap; not a preload-id, whose force keeps one
    sign in a window, nor the centre-reversal, whose crossings are slow, at rest, and whose estimate
    error is the standstill's: measured 53 N RMS with the sweep against 21 N on the sweep alone,
    which pulls m_t to 0.4 kg); None without such a log. `params` holds the other effects and eq. (3).

    F_r_hat is linear in T_extra up to the load-dependent friction, which uses F_r_hat itself, so the
    error is e(m) ~ e0 - m d with d = (F_hat(M_PROBE) - F_hat(0)) / M_PROBE, and m = <e0, d>/<d, d> in
    closed form, clipped to the effect's bounds; the error at that m comes from a third run (the
    linearisation is verified, not assumed)."""
    logs = [lg for lg in logs if "x_r" in lg.raw and "phi_rot" in lg.raw]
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
