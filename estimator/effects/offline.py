"""The params' effects over a whole log: their torque `T_extra`, their parameter changes and signal
corrections, and the offline rack-force estimate with them (the same terms the online path,
`online.py`, evaluates one tick at a time).
"""

from __future__ import annotations

import numpy as np

from .derived import derive
from .loader import entries_of


def apply_effect_params(params):
    """EpsParams with the parameter changes of its effects applied (e.g. inertia_error -> J_1m)."""
    for eff, vals in entries_of(params):
        params = eff.update_params(params, vals)
    return params


def effect_terms(params, signals: dict, F_r=None, estimator: bool = True, causal: bool = True) -> np.ndarray:
    """Sum of the effects' T_extra (Nm, motor side) per sample for the signals of one log.

    `F_r`: the rack force the load-dependent terms use (the estimator passes its own estimate; the
    model-vs-measurement comparison the measured F_r). `estimator=True` gives the terms the
    estimator adds (inertia_error then acts through J_1m instead). `causal=False`: zero-phase
    derivatives (offline model-vs-measurement comparison)."""
    ents = entries_of(params)
    n = len(signals["t"])
    if not ents:
        return np.zeros(n)
    s = dict(signals)
    if F_r is not None:
        s["F_r"] = np.asarray(F_r, float)
    sig = derive(s, params.mechanics, causal=causal, params=params)
    total = np.zeros(n)
    for eff, vals in ents:
        total += np.nan_to_num(np.asarray(eff.estimator_term(sig, vals) if estimator else eff.term(sig, vals), float))
    return total


def model_terms(params, signals: dict) -> np.ndarray:
    """The effects' T_extra (Nm, motor side) as the model-vs-measurement comparisons see it: the
    fitted term form at the signals' own F_r, zero-phase derivatives. Effects that change parameters
    (inertia_error -> J_1m) are left out: they enter through `apply_effect_params(params).mechanics`
    in the measured friction (eq. 1d) instead."""
    kept = [e for e, (eff, _) in zip(params.effects, entries_of(params), strict=True) if not eff.changes_params]
    if not kept:
        return np.zeros(len(signals["t"]))
    by_term = params.model_copy(update={"effects": kept})
    return effect_terms(by_term, signals, F_r=np.nan_to_num(np.asarray(signals["F_r"], float)), estimator=False,
                        causal=False)


def corrected_signals(params, signals: dict) -> dict:
    """The estimator's input signals with the effects' corrections (e.g. a late omega_rot predicted
    forward by its delay with the causal filtered derivative)."""
    ents = [(e, v) for e, v in entries_of(params) if e.corrects_signals]
    if not ents:
        return signals
    sig = derive(signals, params.mechanics, params=params)
    out = dict(signals)
    for eff, vals in ents:
        out.update(eff.correct_signals(sig, vals))
    return out


#: the passes of the offline fixed point stop once F_r_hat moves less than this between two (RMS, N):
#: far below a load cell's noise (2 N in the simulated rig)
PASS_TOL = 0.1
MAX_PASSES = 10


def estimate_with_effects(params, signals: dict, fc: bool = True, passes: int | None = None, **kw) -> dict:
    """Offline rack-force estimate with the params' effects (E's `estimate_log_arrays` + T_extra).

    Load-dependent terms use the estimator's own F_r_hat (as online, where the previous sample's
    estimate is used): pass 1 runs with the terms evaluated at F_r = 0, each next pass at the
    previous pass's F_r_hat, until it moves less than PASS_TOL (at most MAX_PASSES; `passes`: exactly
    that many). Two passes were not enough for a strong load term: 0.15 Nm at 3000 N left the
    estimate 52 N RMS from the online one on a preload-id run, three passes 13 N, four 4 N.
    With no effects this is exactly `estimate_log_arrays(params, signals, fc)`."""
    from estimator import estimate_log_arrays

    p2 = apply_effect_params(params)
    if not params.effects:
        return estimate_log_arrays(params, signals, fc, **kw)
    n = len(signals["t"])
    signals = corrected_signals(params, signals)
    F_hat = np.zeros(n)
    out = None
    T_prev = None
    for k in range(passes or MAX_PASSES):
        T_extra = effect_terms(params, signals, F_r=F_hat)
        if T_prev is not None and np.array_equal(T_extra, T_prev):
            break  # no term depends on the estimate: every further pass would repeat the last one
        T_prev = T_extra
        out = estimate_log_arrays(p2, signals, fc, T_extra=T_extra, **kw)
        F_new = np.nan_to_num(np.asarray(out["F_r_hat"], float))
        moved = float(np.sqrt(np.mean((F_new - F_hat) ** 2))) if n else 0.0
        F_hat = F_new
        if passes is None and k >= 1 and moved < PASS_TOL:
            break
    out["T_extra"] = T_extra
    return out
