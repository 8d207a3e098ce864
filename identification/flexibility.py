"""The flexibility gate of `diagnose`: an effect is named for its physics, not for its flexibility.

An effect that removes residual significantly may do so because its regressors correlate with what
is missing, not because its physics is what is missing. Two physics-free competitors test that on
the same held-out rows (the kind where the effect has its evidence); the effect must beat both.

- The input basis (`input_basis`): as many free parameters as the effect (linear + searched), as
  quantile bins of the effect's own input signals (`Effect.uses`; omega_rot as |omega|), friction-like
  (u * bin) and additive (bin). It asks whether the effect's physics beats a generic function of the
  signals it reads. It cannot represent what the effect computes from them (harmonics of phi_rot, the
  derivative of omega_rot, a delayed torque, the gap of a backlash), so it rarely beats those effects.
- The regressor basis (`regressor_bases`): step functions of the effect's own regressor columns,
  evaluated at its fitted searched parameters (the same phi harmonics, derivatives, gap, Stribeck
  decay), with as many free parameters as the effect: one step (two quantile bins of the column's
  nonzero values) per column, the effect's searched parameters as more steps on one column, every
  placement tried and the best by held-out error taken; each step is zero where the column is zero
  (as the effect is), and on the bin that holds the column's zero. It asks whether the effect's shape
  in its own regressors beats a generic shape of the same size: where the effect is right, its line
  in its regressor beats a step; where the data follow the regressor in another shape (a harmonic
  the effect has not, a saturation, a decay of another form) the steps follow it, and the effect is
  not named for the shape it claims.

The same size is the point: steps with more bins than the effect has parameters become, on a run
of a few discrete levels (the preload-id's five loads), a free function of those levels, which
absorbs whatever else depends on them and beats even the true shape (measured: eight bins of
`load_quadratic`'s columns beat that very effect on a plant that has it, 1.01 against 1.09 mNm held
out; one step each does not, 3.77 mNm). Choosing the placement of the extra steps on the held-out
error they are then compared on favours the competitor (the best of up to three), so the gate errs
toward not naming; so does evaluating the regressors at the searched values fitted on all rows
(the effect's own are searched inside each fold).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from estimator.effects import Effect, Param

#: input signal of an effect -> the derived signal its input basis is binned in
BASIS_SIGNAL = {"omega_rot": "abs_omega"}


def free_params(eff: Effect) -> int:
    return sum(1 for p in eff.params if not p.fixed)


def input_basis(eff: Effect, logs, n_free: int) -> list[Effect]:
    """The input-basis competitors of `eff` (module docstring): n_free binned columns over its input
    signals, friction-like (u * bin) and additive (bin). Empty when no input signal is in the logs."""
    names = []
    for s in eff.uses:
        b = BASIS_SIGNAL.get(s, s)
        if b not in names and all(b in lg.sig for lg in logs):
            names.append(b)
    if not names or n_free < 1:
        return []
    share = [n_free // len(names) + (1 if i < n_free % len(names) else 0) for i in range(len(names))]
    spec = []
    for s, m in zip(names, share, strict=True):
        if m < 1:
            continue
        x = np.concatenate([np.asarray(lg.agg(lg.sig[s], smooth=False), float) for lg in logs])
        x = x[np.isfinite(x)]
        edges = np.unique(np.quantile(x, np.linspace(0, 1, m + 2)[1:-1])) if len(x) else np.zeros(0)
        spec.append((s, edges))
    out = []
    for friction in (True, False):
        cols = [(s, j) for s, edges in spec for j in range(len(edges))]
        if not cols:
            return []

        def columns(sig, nl, spec=spec, friction=friction):
            res = {}
            for s, edges in spec:
                x = np.nan_to_num(np.asarray(sig[s], float))
                for j, lo in enumerate(edges):
                    hi = edges[j + 1] if j + 1 < len(edges) else math.inf
                    c = ((x >= lo) & (x < hi)).astype(float)
                    res[f"b_{s}_{j}"] = sig["u"] * c if friction else c
            return res

        out.append(Effect(name=f"basis_{'u' if friction else 'add'}_{eff.name}", summary="physics-free basis",
                          doc="", equation="", uses=eff.uses, columns_fn=columns,
                          params=[Param(f"b_{s}_{j}", "Nm", 0.0) for s, j in cols]))
    return out


def regressor_basis(eff: Effect, per: list[dict], values: dict[str, float], extra: int = 0,
                    at: int | None = None) -> Effect | None:
    """The regressor-basis competitor of `eff` (module docstring): two quantile bins (one step) per
    varying regressor column, and `extra` more bins on its `at`-th linear parameter's column;
    `values`: the effect's parameters (its searched ones as fitted, the rest defaults) its columns
    are evaluated at, `per` those columns on each log. None when no column varies."""
    spec = []  # (column, interior edges, the bin that holds zero)
    for i, k in enumerate(p.name for p in eff.linear_params):
        x = np.concatenate([np.asarray(c[k], float) for c in per])
        x = x[np.isfinite(x) & (x != 0)]  # the steps cut where the effect acts
        if x.size == 0 or np.ptp(x) == 0:
            continue
        bins = 2 + (extra if at == i else 0)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)[1:-1]))
        spec.append((k, edges, int(np.searchsorted(edges, 0.0, side="right"))))
    names = [(k, j) for k, edges, ref in spec for j in range(len(edges) + 1) if j != ref]
    if not names:
        return None

    def columns(sig, nl, spec=spec):
        cols = eff.columns(sig, values)
        res = {}
        for k, edges, ref in spec:
            x = np.nan_to_num(np.asarray(cols[k], float))
            b = np.searchsorted(edges, x, side="right")
            acts = x != 0
            for j in range(len(edges) + 1):
                if j != ref:
                    res[f"g_{k}_{j}"] = ((b == j) & acts).astype(float)
        return res

    # the name carries the evaluation point and the bins: a later selection step refits the searched
    # parameters, and the problem caches columns by name
    point = ",".join(f"{values[p.name]:.6g}" for p in (*eff.nonlinear_params, *eff.fixed_params) if p.name in values)
    return Effect(name=f"steps_{eff.name}[{point}]+{extra}@{at}", summary="physics-free steps of its regressors",
                  doc="", equation="", uses=eff.uses, columns_fn=columns,
                  params=[Param(f"g_{k}_{j}", "Nm", 0.0) for k, j in names])


def regressor_bases(eff: Effect, logs, values: dict[str, float]) -> list[Effect]:
    """The allocations of the effect's free parameters to steps of its regressors: one step per
    column, and the parameters the effect searches (its nonlinear ones) as more steps on one column."""
    extra = free_params(eff) - len(eff.linear_params)
    allocs = [(0, None)]
    if extra > 0:
        allocs += [(extra, j) for j in range(len(eff.linear_params))]
    per = [eff.columns(lg.sig, values) for lg in logs]
    out = [regressor_basis(eff, per, values, e, j) for e, j in allocs]
    return [b for b in out if b is not None]


def flexibility(prob, keep: list[str], c: str, cv: Callable, sse1: np.ndarray, g: int, values: dict,
                shape: bool = True) -> dict:
    """The effect `c` (held-out SSE per fold and kind `sse1`, given the effects `keep`) against both
    competitors on kind `g` (`shape=False`: the input basis only); `cv(effects)` -> (residual, SSE per
    kind and fold, rows per kind and fold) of diagnose's folds; `values`: `c`'s fitted parameters.
    `prob.lib` gains the competitors."""
    eff = prob.lib[c]
    nfree = free_params(eff)
    full = prob.values_of(c, values)
    comps = [("input", 0, b) for b in input_basis(eff, prob.logs, nfree)]
    comps += [("regressors", len(b.params), b) for b in (regressor_bases(eff, prob.logs, full) if shape else [])]
    prob.lib.update({b.name: b for _, _, b in comps})
    own = float(sse1[g].sum())
    best = {"input": (math.inf, None), "regressors": (math.inf, None)}
    n = float("nan")
    for fam, m, b in comps:
        _, sseb, cntb = cv(keep + [b.name])
        if float(sseb[g].sum()) < best[fam][0]:
            best[fam] = (float(sseb[g].sum()), m)
        n = float(cntb[g].sum())
    sigs = sorted({p.name.split("_", 1)[1].rsplit("_", 1)[0] for fam, _, b in comps if fam == "input"
                   for p in b.params})

    def rms(sse: float) -> float:
        return math.sqrt(sse / n) if n > 0 and math.isfinite(sse) else math.nan

    return {"beats_basis": bool(own < best["input"][0]), "free_params": nfree, "signals": sigs,
            "rmse_basis": rms(best["input"][0]), "beats_steps": bool(own < best["regressors"][0]),
            "steps_params": best["regressors"][1], "rmse_steps": rms(best["regressors"][0]), "rmse_effect": rms(own)}
