"""Joint fit of the baseline friction (paper eq. 3) and model effects.

Data. Every log gives the friction measured through the torque balance, paper eq. (1d) solved for T_f:

    T_f,meas = T_1m - F_r / i_APA - J_1m * domega_rot/dt,     T_1m = T_em + (i_pi/i_APA) T_sen (eq. 1a)

The model is `T_f,meas = u+ T_fs+ + u- T_fs- + sum(T_extra of the effects)` with T_fs± of eq. (3) and
u the friction direction (`estimator.effects.derive`). Only samples in gross sliding are used: the
rotor has turned at least TRAVEL_MIN and TRAVEL_ZSS presliding angles T_fs/sigma0 (eq. 2a) since
the last speed reversal, so the LuGre bristle state has settled (to exp(-5) < 1 %) and eq. (3) holds; samples near a rack
end stop or with a missing signal are dropped. Signals and regressors are averaged over blocks of
BLOCK samples (a zero-phase low-pass that commutes with the linear model) to cut sensor noise.

Zero check. A preload-id run starts with a `zero` step (procedures/preload_id.py): at rest with the
steering wheel released, the override off and no linear-motor force, the column carries no torque, so
the true T_sen is zero and the reading r T_sen (motor side, r = i_pi/i_APA) is the sensor's offset.
Those samples (after REST_LEAD, with the rotor and wheel at rest) give extra "rest" rows
y = r T_sen whose baseline prediction is zero; only effects with `rest_columns_of` (torque_offset)
predict anything there. They pin the offset, which in gross sliding is a mere shift of k0+ against k0-.

Fit. Parameters linear in the model (the six eq. 3 gains, most effect amplitudes) are solved by bounded
linear least squares (eq. 3 gains >= 0); non-linear ones (e.g. the Stribeck speed, the ripple order,
the lash width) by a grid search and a bounded 1-D refinement around the best grid point, each trial
solving the linear part again (variable projection). 95 % intervals of the linear parameters come from
the least-squares covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import lsq_linear, minimize_scalar

from epsrig.errors import EpsrigError
from estimator.effects import Effect, entries_of, library

from .effect_data import (
    NEEDED,
    TRAVEL_MIN,
    LogData,
    base_columns,
    prepare_log,
)
from .gram import AtomGrams
from .load_direction import LOAD_DIRECTION, both_load_signs, quadrant_map
from .load_direction import NAME as LOAD_DIR

RIDGE = 1e-4           # relative ridge on the effect parameters (see Problem.solve)
BASE_NAMES = ("k0_pos", "kw_pos", "kr_pos", "k0_neg", "kw_neg", "kr_neg")


@dataclass
class FitResult:
    effects: list[str]
    values: dict[str, float]                    # all parameters (base + "effect.param")
    ci95: dict[str, float]
    rmse: float
    n: int
    effect_params: dict[str, dict[str, float]] = field(default_factory=dict)


class Problem:
    """Stacked sliding blocks of several logs with cached regressor columns."""

    def __init__(self, logs: list[LogData], lib: dict[str, Effect]):
        self.logs = [lg for lg in logs if len(lg.y)]
        if not self.logs:
            raise EpsrigError(f"{', '.join(lg.name for lg in logs) or 'no logs'}: no usable sliding samples "
                              "(the rotor never turned "
                              f"{TRAVEL_MIN} rad in one direction with all of {', '.join(NEEDED)} valid)")
        self.lib = lib
        # rows: the sliding blocks of all logs (kind 0), then the zero-check blocks (kind 1)
        self.n_slide = int(sum(len(lg.y) for lg in self.logs))
        self.y = np.concatenate([lg.y for lg in self.logs] + [lg.y_rest for lg in self.logs])
        self.log_id = np.concatenate([np.full(len(lg.y), i) for i, lg in enumerate(self.logs)]
                                     + [np.full(len(lg.y_rest), i) for i, lg in enumerate(self.logs)])
        self.t = np.concatenate([lg.t_blk for lg in self.logs] + [lg.t_rest for lg in self.logs])
        self.kind = np.zeros(len(self.y), int)
        self.kind[self.n_slide:] = 1
        n_rest = len(self.y) - self.n_slide
        cols = [base_columns(lg.sig) for lg in self.logs]
        self.B = np.column_stack([np.concatenate([lg.agg(c[k]) for lg, c in zip(self.logs, cols, strict=True)]
                                                 + [np.zeros(n_rest)])
                                  for k in BASE_NAMES])
        self._cache: dict = {}
        self._grams = AtomGrams(len(self.y))
        self._active: dict[tuple[str, ...], np.ndarray] = {}   # last active set per parameter list
        self._fits: dict[tuple, FitResult] = {}                # grid-only fits by (effects, row set)
        self._y_col = self.y[:, None]
        self.fixed: dict[str, dict[str, float]] = {}
        for name, eff in lib.items():
            if eff.fixed_params:
                allsig = {k: np.concatenate([lg.sig[k] for lg in self.logs]) for k in ("t", "theta")}
                self.fixed[name] = eff.init_fixed(allsig)

    def values_of(self, name: str, p: dict[str, float]) -> dict[str, float]:
        """Every parameter of effect `name`: its defaults, its fixed values on these logs, then `p`."""
        return {**self.lib[name].defaults(), **self.fixed.get(name, {}), **p}

    def eff_cols(self, name: str, nl: dict[str, float]) -> tuple[list[str], np.ndarray]:
        key = (name, tuple(sorted(nl.items())))
        if key in self._cache:
            return self._cache[key]
        eff = self.lib[name]
        full = self.values_of(name, nl)
        lin = [p.name for p in eff.linear_params]
        if eff.has_columns and lin:
            per = [eff.columns(lg.sig, full) for lg in self.logs]
            M = np.column_stack([np.concatenate([lg.agg(c[k]) for lg, c in zip(self.logs, per, strict=True)])
                                 for k in lin])
            rest = [eff.rest_columns(lg.sig, full) if len(lg.y_rest) else {} for lg in self.logs]
            R = np.column_stack([np.concatenate([lg.agg_rest(c[k]) if k in c else np.zeros(len(lg.y_rest))
                                                 for lg, c in zip(self.logs, rest, strict=True)]
                                                + [np.zeros(0)])
                                 for k in lin])
            M = np.vstack([M, R])
        else:
            lin = []
            M = np.zeros((len(self.y), 0))
        out = (lin, M)
        if len(self._cache) > 4000:
            self._cache.clear()
        self._cache[key] = out
        return out

    def eff_offset(self, name: str, p: dict[str, float]) -> np.ndarray:
        """Term of an effect without linear columns (a user term_fn), block-averaged."""
        eff = self.lib[name]
        full = self.values_of(name, p)
        return np.concatenate([lg.agg(eff.term(lg.sig, full)) for lg in self.logs]
                              + [np.zeros(len(self.y) - self.n_slide)])

    # -- one linear solve ----------------------------------------------------------------------------
    def _layout(self, effects: list[str], nl: dict[str, dict[str, float]]):
        """Parameter names, the effects' column blocks (key, columns) and the parameter bounds."""
        names = list(BASE_NAMES)
        blocks = []
        lo = [0.0] * len(BASE_NAMES)
        hi = [np.inf] * len(BASE_NAMES)
        for e in effects:
            eff = self.lib[e]
            lin, M = self.eff_cols(e, nl.get(e, {}))
            names += [f"{e}.{k}" for k in lin]
            if lin:
                blocks.append(((e, tuple(sorted(nl.get(e, {}).items()))), M))
            for k in lin:
                b = next(p.bounds for p in eff.params if p.name == k)
                lo.append(b[0])
                hi.append(b[1])
        return names, blocks, np.array(lo), np.array(hi)

    def design(self, effects: list[str], nl: dict[str, dict[str, float]]):
        names, blocks, lo, hi = self._layout(effects, nl)
        offset = np.zeros(len(self.y))
        for e in effects:
            if not self.lib[e].has_columns:
                offset = offset + self.eff_offset(e, nl.get(e, {}))
        return names, np.column_stack([self.B] + [M for _, M in blocks]), offset, lo, hi

    def solve(self, effects, nl, rows=None):
        """Bounded linear least squares on scaled columns: an active-set solve on the normal
        equations (small p x p system), scipy's bounded-variable least squares if it does not settle."""
        names, A, off, lo, hi = self.design(effects, nl)
        rows = np.ones(len(self.y), bool) if rows is None else rows
        Ar, yr = A[rows], self.y[rows] - off[rows]
        # a small ridge on the effect parameters (columns scaled to unit RMS): directions the data
        # cannot determine (e.g. a torque offset against k0+/k0- in pure sliding) stay at zero
        # instead of taking arbitrary values; identifiable parameters shrink by ~RIDGE
        G, b, sc = self._scaled_normal(Ar.T @ Ar, Ar.T @ yr, len(yr))
        th = self._bounded(names, G, b, lo * sc, hi * sc)
        if th is None:
            th = lsq_linear(Ar / sc, yr, bounds=(lo * sc, hi * sc), method="bvls", lsmr_tol="auto").x
        return names, th / sc, A, off

    def _scaled_normal(self, Hx: np.ndarray, hy: np.ndarray, n: int):
        """The normal equations of `solve` on columns scaled to unit RMS, with its ridge."""
        sc = np.sqrt(np.diag(Hx) / max(n, 1))
        sc[~(sc > 0)] = 1.0
        G = Hx / np.outer(sc, sc)
        ie = np.arange(len(BASE_NAMES), G.shape[0])
        G[ie, ie] += RIDGE * n
        return G, hy / sc, sc

    def _bounded(self, names: list[str], G, b, lo, hi):
        """`_box_lsq` started from the active set of the last solve of the same parameters."""
        key = tuple(names)
        th = _box_lsq(G, b, lo, hi, self._active.get(key))
        if th is not None:
            self._active[key] = np.where(th <= lo, -1, np.where(th >= hi, 1, 0))
        return th

    def register_rows(self, sets: list[np.ndarray]) -> None:
        """The row sets fits and held-out scores will use (training and test sets of the folds), in
        one go: the atoms are cut once instead of once per new set."""
        self._grams.register(sets)

    def _gram_solve(self, effects, nl, idx: int | None):
        """(names, theta, blocks) of the bounded solve on registered row set `idx` from the per-atom
        cross-products (`gram.AtomGrams`): the normal equations of `solve` without forming the design
        matrix. None when that does not apply (a term without columns, an unregistered row set, an
        active set that did not settle)."""
        if idx is None or not all(self.lib[e].has_columns for e in effects):
            return None
        names, blocks, lo, hi = self._layout(effects, nl)
        blocks = [("base", self.B), *blocks, ("y", self._y_col)]
        H = self._grams.gram(idx, blocks)
        p = H.shape[0] - 1
        G, b, sc = self._scaled_normal(H[:p, :p], H[:p, p], self._grams.count(idx))
        th = self._bounded(names, G, b, lo * sc, hi * sc)
        return None if th is None else (names, th / sc, blocks)

    def _sse_on(self, idx: int, blocks, theta: np.ndarray) -> float:
        """SSE of the linear model `theta` over the registered row set `idx`, from its cross-products."""
        H = self._grams.gram(idx, blocks)
        p = H.shape[0] - 1
        return max(float(H[p, p] - 2 * theta @ H[:p, p] + theta @ H[:p, :p] @ theta), 0.0)

    def sse(self, effects, nl, rows=None):
        """(SSE, names, theta) of the linear solve on `rows` (all rows: None), measured on those same
        rows: a search inside a training set must not look at the rows it is tested on."""
        idx = self._grams.set_index(rows)
        got = self._gram_solve(effects, nl, idx)
        if got is not None:
            names, theta, blocks = got
            return self._sse_on(idx, blocks, theta), names, theta
        names, theta, A, off = self.solve(effects, nl, rows)
        rr = slice(None) if rows is None else rows
        r = self.y[rr] - off[rr] - A[rr] @ theta
        return float(r @ r), names, theta

    def heldout_sse(self, effects, nl, rows, test) -> float:
        """SSE over the rows `test` of the linear solve on the rows `rows`, the searched parameters
        given in `nl` (`identification.support`)."""
        it, ie = self._grams.set_index(rows), self._grams.set_index(test)
        got = self._gram_solve(effects, nl, it) if ie is not None else None
        if got is not None:
            return self._sse_on(ie, got[2], got[1])
        names, theta, A, off = self.solve(effects, nl, rows)
        r = self.y[test] - off[test] - A[test] @ theta
        return float(r @ r)

    # -- full fit with the non-linear search -------------------------------------------------------
    def fit_nl(self, effects: list[str], rows=None, refine: bool = True) -> dict[str, dict[str, float]]:
        nl: dict[str, dict[str, float]] = {}
        for e in effects:
            eff = self.lib[e]
            nl[e] = {p.name: float(p.init) for p in eff.nonlinear_params}
        searchable = [(e, p) for e in effects for p in self.lib[e].nonlinear_params]
        if not searchable:
            return nl
        for _sweep in range(2 if len(searchable) > 1 else 1):
            for e, p in searchable:
                def cost(v, e=e, p=p):
                    trial = {k: dict(d) for k, d in nl.items()}
                    trial[e][p.name] = float(round(v)) if p.integer else float(v)
                    return self.sse(effects, trial, rows)[0]
                grid = list(p.grid) or list(_default_grid(p))
                costs = [cost(v) for v in grid]
                i = int(np.argmin(costs))
                best, bestc = grid[i], costs[i]
                if refine and not p.integer and len(grid) > 1:
                    a = grid[max(i - 1, 0)]
                    b = grid[min(i + 1, len(grid) - 1)]
                    a, b = max(a, p.bounds[0]), min(b, p.bounds[1])
                    if b > a:
                        r = minimize_scalar(cost, bounds=(a, b), method="bounded",
                                            options={"xatol": 1e-3 * (b - a), "maxiter": 25})
                        if r.fun < bestc:
                            best = float(r.x)
                nl[e][p.name] = float(round(best)) if p.integer else float(best)
        return nl

    def fit(self, effects: list[str], rows=None, refine: bool = True) -> FitResult:
        """Joint fit; `refine=False` searches the non-linear parameters on their grids only (cheap:
        the grid columns are cached, used inside cross-validation, and the result is kept: the
        friction balance's and the rack force's cross-validation fit the same models on the same
        training sets). The result is shared: callers read it."""
        idx = self._grams.set_index(rows) if not refine else None
        key = (tuple(effects), idx)
        if idx is not None and key in self._fits:
            return self._fits[key]
        fr = self._fit(effects, rows, refine)
        if idx is not None:
            self._fits[key] = fr
        return fr

    def _fit(self, effects: list[str], rows, refine: bool) -> FitResult:
        nl = self.fit_nl(effects, rows, refine)
        names, theta, A, off = self.solve(effects, nl, rows)
        rr = np.ones(len(self.y), bool) if rows is None else rows
        r = self.y[rr] - off[rr] - A[rr] @ theta
        n, k = int(rr.sum()), len(theta)
        s2 = float(r @ r) / max(n - k, 1)
        Ar = A[rr]
        try:
            cov = s2 * np.linalg.pinv(Ar.T @ Ar)
            ci = 1.96 * np.sqrt(np.clip(np.diag(cov), 0, None))
        except np.linalg.LinAlgError:
            ci = np.full(k, np.nan)
        values = dict(zip(names, (float(v) for v in theta), strict=True))
        cis = dict(zip(names, (float(v) for v in ci), strict=True))
        ep: dict[str, dict[str, float]] = {}
        for e in effects:
            d = {**self.fixed.get(e, {}), **nl.get(e, {})}
            for nm, v in values.items():
                if nm.startswith(e + "."):
                    d[nm.split(".", 1)[1]] = v
            ep[e] = d
            for pn, pv in nl.get(e, {}).items():
                values[f"{e}.{pn}"] = pv
        return FitResult(list(effects), values, cis, float(np.sqrt(np.mean(r * r))) if n else math.nan, n, ep)

    def profile(self, fr: FitResult, effect: str, param: str) -> tuple[np.ndarray, np.ndarray]:
        """(grid, SSE): the fit `fr` (on all rows) with the searched `param` of `effect` set to each
        point of its search grid and the linear parameters solved again, the other searched
        parameters held at their fitted values: the profile of the least-squares criterion along
        `param` (`diagnose_stats.profile_gate`)."""
        q = next(x for x in self.lib[effect].nonlinear_params if x.name == param)
        grid = np.asarray(list(q.grid) or list(_default_grid(q)), float)
        nl = {e: {x.name: fr.effect_params[e][x.name] for x in self.lib[e].nonlinear_params} for e in fr.effects}
        out = np.empty(len(grid))
        for i, v in enumerate(grid):
            trial = {k: dict(d) for k, d in nl.items()}
            trial[effect][param] = float(round(v)) if q.integer else float(v)
            out[i] = self.sse(fr.effects, trial)[0]
        return grid, out

    def residual(self, fr: FitResult) -> np.ndarray:
        nl = {e: {p.name: fr.effect_params[e][p.name] for p in self.lib[e].nonlinear_params} for e in fr.effects}
        names, A, off, _, _ = self.design(fr.effects, nl)
        theta = np.array([fr.values[k] for k in names])
        return self.y - off - A @ theta


def _box_lsq(G: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, warm: np.ndarray | None = None,
             iters: int = 60):
    """min 0.5 x'Gx - b'x subject to lo <= x <= hi by an active-set method (Lawson-Hanson style:
    step back to the first bound that is hit, release bounds whose gradient points inwards).
    `warm` (-1 at the lower bound, +1 at the upper, 0 free per parameter) starts from the active
    set of a similar problem: a grid search solves the same parameters one grid point after the
    other, and their bounds that bind stay the same, so the method needs one or two steps instead of
    one per bound. The problem is strictly convex, so the start changes the path, not the solution."""
    p = len(b)
    ridge = 1e-12 * (np.trace(G) / max(p, 1) + 1e-300)
    x = np.clip(np.zeros(p), lo, hi)
    act = np.zeros(p, bool)
    if warm is not None and len(warm) == p:
        at_lo, at_hi = (warm < 0) & np.isfinite(lo), (warm > 0) & np.isfinite(hi)
        x[at_lo], x[at_hi] = lo[at_lo], hi[at_hi]
        act = at_lo | at_hi
    for _ in range(iters):
        F = ~act
        z = x.copy()
        if F.any():
            rhs = b[F] - G[np.ix_(F, act)] @ x[act]
            GF = G[np.ix_(F, F)] + ridge * np.eye(int(F.sum()))
            try:
                z[F] = np.linalg.solve(GF, rhs)
            except np.linalg.LinAlgError:
                z[F] = np.linalg.lstsq(GF, rhs, rcond=1e-10)[0]
        viol = F & ((z < lo - 1e-15) | (z > hi + 1e-15))
        if viol.any():
            d = z - x
            with np.errstate(divide="ignore", invalid="ignore"):
                tl = np.where(viol & (z < lo), (lo - x) / d, np.inf)
                th = np.where(viol & (z > hi), (hi - x) / d, np.inf)
            t = float(np.nanmin(np.minimum(tl, th)))
            t = min(max(t, 0.0), 1.0)
            x = x + t * d
            with np.errstate(invalid="ignore"):
                hit = F & ((x <= np.where(np.isfinite(lo), lo + 1e-14 * (1 + np.abs(lo)), -np.inf))
                           | (x >= np.where(np.isfinite(hi), hi - 1e-14 * (1 + np.abs(hi)), np.inf)))
            x = np.clip(x, lo, hi)
            act |= hit
            continue
        x = z
        g = G @ x - b
        rel = act & (((x <= lo) & (g < 0)) | ((x >= hi) & (g > 0)))
        if not rel.any():
            return x
        i = int(np.argmax(np.where(rel, np.abs(g), -1)))
        act[i] = False
    return None


def _default_grid(p) -> np.ndarray:
    lo, hi = p.bounds
    if p.integer:
        return np.arange(max(1, int(lo)), int(min(hi, 60)) + 1, dtype=float)
    if math.isfinite(lo) and math.isfinite(hi) and lo > 0:
        return np.geomspace(lo, hi, 12)
    c = abs(p.init) or 1.0
    return np.linspace(-4 * c, 4 * c, 13)


# ---------------------------------------------------------------------------------------------------
def resolve_effects(names: list[str], effect_files=()) -> dict[str, Effect]:
    lib = library(list(effect_files))
    for n in names:
        if n not in lib:
            raise EpsrigError(f"unknown effect {n!r} (known: {', '.join(sorted(lib))}; see `epsrig effects`)")
    return lib


def params_with_fit(params, fr: FitResult, lib: dict[str, Effect], sources: list[str] | None = None,
                    span: tuple[float, float] | None = None):
    """EpsParams with the jointly fitted eq. (3) gains and `[[effects]]` entries.

    With the load-direction term in the fit, eq. (3) is written per quadrant as a 4Q `[friction_map]`
    (`load_direction.quadrant_map` over `span` = (max |omega_rot|, max |F_r|) of the data, required
    then) that the estimator looks up (friction_source "auto"); without it `[friction]` alone
    ("linear"). A measured map of `params` is replaced (4Q) or left in the file unused ("linear"): it
    was fitted without the effects and does not match the new gains."""
    from estimator.params import EffectEntry, FrictionMap

    fric = params.friction.model_copy(update={k: max(0.0, fr.values[k]) for k in BASE_NAMES})
    ents = []
    for e in fr.effects:
        if e != LOAD_DIR:
            src = lib[e].source
            ents.append(EffectEntry(name=e, params={k: float(v) for k, v in fr.effect_params[e].items()},
                                    file=None if src == "built-in" else src))
    quad = LOAD_DIR in fr.effects
    est = params.estimator.model_copy(update={"friction_source": "auto" if quad else "linear"})
    fit = dict(params.fit or {})
    fit.update({"effect_fit": {"effects": fr.effects, "rmse": fr.rmse, "n_blocks": fr.n,
                               "ci95": fr.ci95, "logs": list(sources or [])}})
    return params.model_copy(update={"friction": fric, "effects": ents, "estimator": est, "fit": fit,
                                     "friction_map": FrictionMap(**quadrant_map(fr.values, *span)) if quad
                                     else params.friction_map})


def with_load_direction(lib: dict[str, Effect]) -> dict[str, Effect]:
    """The library plus the baseline's load-direction term (identification/load_direction.py)."""
    return {**lib, LOAD_DIR: LOAD_DIRECTION}


def fit_effects(logs: list[LogData], params, effects: list[str], effect_files=(),
                load_direction: bool | None = None):
    """Fit eq. (3) + `effects` jointly on the prepared logs; returns (new EpsParams, FitResult).

    Effects already recorded in `params.effects` are kept and refitted too. `load_direction`: fit
    the load-direction term with eq. (3) (the diagnosis' baseline term, written as a 4Q map). None:
    when `params` has a 4Q map (its static fit saw preloads of both signs) and the logs slide at both
    load signs, so that the refit keeps the structure of the params it starts from. Not from the
    sweep alone: measured on the mismatch world, a term fitted on dynamic rows only took up what a
    motor torque-gain error leaves there and raised the rack-force error (50 -> 65 N)."""
    keep = [e.name for e, _ in entries_of(params)]
    files = list(effect_files) + [ent.file for ent in params.effects if ent.file]
    allnames = keep + [e for e in effects if e not in keep]
    lib = with_load_direction(resolve_effects(allnames, files))
    prob = Problem(logs, lib)
    if load_direction is None:
        load_direction = bool(params.friction_map is not None and params.friction_map.signed
                              and both_load_signs(prob.logs))
    fr = prob.fit(allnames + ([LOAD_DIR] if load_direction else []))
    span = ((max(float(np.nanmax(np.abs(lg.sig["omega_rot"]))) for lg in prob.logs),
             max(float(np.nanmax(np.abs(lg.sig["F_r"]))) for lg in prob.logs)) if load_direction else None)
    return params_with_fit(params, fr, lib, [lg.name for lg in logs], span), fr


def searched_ranges(fr: FitResult, lib: dict[str, Effect]) -> dict[str, dict]:
    """Per searched (non-linear) and fixed parameter "<effect>.<param>": how it was found - the grid
    and bounds of the search, or that it was set from the data. These have no least-squares CI."""
    out: dict[str, dict] = {}
    for e in fr.effects:
        for p in lib[e].nonlinear_params:
            grid = [float(v) for v in (p.grid or _default_grid(p))]
            out[f"{e}.{p.name}"] = {"grid": grid, "bounds": [float(p.bounds[0]), float(p.bounds[1])],
                                    "integer": bool(p.integer)}
        for p in lib[e].fixed_params:
            out[f"{e}.{p.name}"] = {"fixed": True, "value": fr.effect_params[e].get(p.name, float(p.init))}
    return out


def fit_with_effects(params_doc: dict, log_paths: list[str], effects: list[str], effect_files=(),
                     ecu_delay: float | None = None) -> tuple:
    """`epsrig fit friction ... --with EFFECT`: eq. (3) refitted jointly with the effects over the
    gross-sliding samples of all logs (static and dynamic), starting from the params-file dict
    `params_doc` (not modified). Returns (EpsParams with the effects, FitResult, doc, the prepared
    logs) where doc
    holds "params" (base names and "<effect>.<param>"), "ci95" ([lo, hi], linear params only),
    "searched" (grid and bounds of the searched parameters, see `searched_ranges`), "rmse",
    "effects" and a "note"."""
    from epsrig.config import validate
    from estimator.params import EpsParams

    start = validate(params_doc, EpsParams, "fit friction")
    logs = [prepare_log(p, start, ecu_delay=ecu_delay) for p in log_paths]
    newp, fr = fit_effects(logs, start, effects, effect_files)
    lib = with_load_direction(resolve_effects([e for e in fr.effects if e != LOAD_DIR],
                                              list(effect_files) + [ent.file for ent in start.effects if ent.file]))
    doc = {"params": {k: (max(0.0, v) if k in BASE_NAMES else v) for k, v in fr.values.items()},
           "ci95": {k: [fr.values[k] - h, fr.values[k] + h] for k, h in fr.ci95.items()},
           "searched": searched_ranges(fr, lib), "rmse": fr.rmse,
           "effects": [{"name": e, "params": fr.effect_params[e]} for e in fr.effects],
           "note": f"effects {', '.join(fr.effects)}: eq. (3) refitted jointly with them on {fr.n} "
                   f"gross-sliding blocks of all {len(logs)} log(s) (static and dynamic)"
                   + (f"; {LOAD_DIR}: the logs slide at both load signs, so eq. (3) is fitted per quadrant "
                      "(written as a 4Q [friction_map]), as in the diagnosis' baseline"
                      if LOAD_DIR in fr.effects else "")}
    return newp, fr, doc, logs
