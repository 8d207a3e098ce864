"""Which physical effects are missing? (`epsrig diagnose`)

For every candidate effect of the library (and user effect files) the model "baseline + effect" is
refitted (`identification.effect_fit`, eq. 3 gains and effect parameters jointly; non-linear
parameters searched on their grids within each training set) on training data and its residual is
measured on held-out data, by blocked cross-validation in time with a gap (`diagnose_stats.folds`).
The baseline (eq. 3 plus the effects already in the params file, plus the load-direction term of
`identification.load_direction` when both load signs were seen) is refitted the same way.

A candidate is named when (details and why the test is valid for these dependent folds in
`identification.diagnose_stats` and docs/explanation/diagnosis.md):
- the batch-means test on the held-out rows rejects H0 "the held-out RMS it removes is no more than
  MARGIN" (half the reported torque's resolution) at ALPHA / M (Bonferroni),
- it is identifiable (searched parameters inside their range, linear ones' CI clear of zero),
- it beats two physics-free competitors (identification/flexibility.py): a basis with as many free
  parameters on its own input signals, and step functions of its own regressors.
Each row of `effects` says in `why_not` which of these failed.

Forward selection: the best named candidate joins the baseline, the rest are tested again against
it, until none passes (at most `max_effects`). `effects_named` lists them in order; `verdict` is the
first or "none". With "none", `pointer` (identification.pointer) ranks signals for the structure left.

Observations: the rows come in two kinds (`Problem.kind`): the friction balance in gross sliding and
the zero check of preload-id (r T_sen at rest with the wheel free, true value zero). Both sides are
scored on each kind separately; a candidate is tested on every kind where it predicts something
(sliding: all; zero check: effects with `rest_columns_of`), M counts these (candidate, kind) tests,
and its reported figures are those of the kind where it reduces the held-out error most (`evidence`).

Signals: the held-out baseline residual is regressed on each logged or derived signal by a binned mean
per speed direction (rotor angle: the best harmonic order), again cross-validated; `explained` is the
held-out fraction of residual variance removed, so a signal no effect uses still shows up.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from estimator.effects import entries_of, library

from . import diagnose_stats as st
from .compare import best_angle_order, regimes, slice_table
from .diagnose_stats import ALPHA, K_FOLDS, MARGIN
from .diagnosis import Diagnosis, Residual
from .effect_data import LogData
from .effect_fit import Problem
from .flexibility import flexibility
from .load_direction import LOAD_DIRECTION, both_load_signs
from .load_direction import NAME as LOAD_DIR
from .pointer import cell_cv, pointer
from .rack_gain import RackForceCV, rack_figures
from .report import Report, pyplot
from .support import candidate_pool, support

KINDS = ("sliding", "zero check")
PAIR_TOP = 3  # candidates tried in pairs by the pair stage (3 pairs)
SIGNALS = ("omega_rot", "abs_omega", "F_r", "abs_F", "x_r", "phi_rot", "T_sen", "T_em", "dT_em", "dT_sen",
           "domega", "temp", "t", "delta_sw", "omega_sw")


def cv_model(prob: Problem, effects: list[str], folds: np.ndarray, train: list[np.ndarray], k: int):
    """Held-out residual (per row) and per-kind, per-fold SSE/count (arrays (len(KINDS), k)); fold j
    tests on `folds == j` and trains on `train[j]` (diagnose_stats.folds: the gap removed)."""
    res = np.full(len(prob.y), np.nan)
    sse = np.zeros((len(KINDS), k))
    cnt = np.zeros((len(KINDS), k))
    for j in range(k):
        test = folds == j
        if not test.any():
            continue
        fr = prob.fit(effects, rows=train[j], refine=False)
        r = prob.residual(fr)
        res[test] = r[test]
        for g in range(len(KINDS)):
            tg = test & (prob.kind == g)
            sse[g, j] = float(r[tg] @ r[tg])
            cnt[g, j] = tg.sum()
    return res, sse, cnt


class CrossVal:
    """`cv_model` on one set of folds, each list of effects computed once per `diagnose`: the
    baseline of a selection step is a candidate of the step before (and the load-direction test's
    candidate is the baseline of the first step)."""

    def __init__(self, prob: Problem, folds: np.ndarray, train: list[np.ndarray], k: int):
        self.prob, self.folds, self.train, self.k = prob, folds, train, k
        self.n_train = float(np.mean([m.sum() for m in train]))
        #: the sliding rows each fold tests on (the held-out scores of `identification.support`)
        self.tests = [(folds == j) & (prob.kind == 0) for j in range(k)]
        prob.register_rows([*train, *self.tests])
        self._memo: dict[tuple[str, ...], tuple] = {}

    def __call__(self, effects: list[str]):
        key = tuple(effects)
        if key not in self._memo:
            self._memo[key] = cv_model(self.prob, effects, self.folds, self.train, self.k)
        return self._memo[key]


def _binned_cv(x: np.ndarray, sgn: np.ndarray, e: np.ndarray, folds: np.ndarray, k: int, nb: int = 12) -> float:
    ok = np.isfinite(x)
    if ok.mean() < 0.9 or np.ptp(x[ok]) == 0:
        return 0.0
    x = np.where(ok, x, np.nanmedian(x))
    edges = np.unique(np.quantile(x, np.linspace(0, 1, nb + 1)))
    if len(edges) < 3:
        return 0.0
    cell = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2) * 2 + (sgn > 0)
    pred = cell_cv(cell, 2 * (len(edges) - 1), e, folds)
    tot = float(e @ e)
    r = e - pred
    return max(0.0, 1.0 - float(r @ r) / tot) if tot > 0 else 0.0


def _angle_cv(phi: np.ndarray, e: np.ndarray, folds: np.ndarray, k: int) -> tuple[float, int]:
    n, _ = best_angle_order(phi, e)
    A = np.column_stack([np.cos(n * phi), np.sin(n * phi)])
    pred = np.zeros(len(e))
    for j in range(k):
        te = folds == j
        th, *_ = np.linalg.lstsq(A[~te], e[~te], rcond=None)
        pred[te] = A[te] @ th
    tot = float(e @ e)
    r = e - pred
    return (max(0.0, 1.0 - float(r @ r) / tot) if tot > 0 else 0.0), n


def rank_signals(prob: Problem, e: np.ndarray, folds: np.ndarray, k: int) -> list[dict]:
    out = []
    sgn = np.concatenate([lg.agg(lg.sig["u"]) for lg in prob.logs])
    ok = np.isfinite(e)
    for name in SIGNALS:
        if not all(name in lg.sig for lg in prob.logs):
            continue
        x = np.concatenate([lg.agg(lg.sig[name]) for lg in prob.logs])
        if name == "phi_rot":
            ex, n = _angle_cv(x[ok], e[ok], folds[ok], k)
            out.append({"name": name, "explained": ex, "how": f"periodic, order {n} per rotor revolution"})
        else:
            out.append({"name": name, "explained": _binned_cv(x[ok], sgn[ok], e[ok], folds[ok], k),
                        "how": "binned mean per speed direction"})
    out.sort(key=lambda d: -d["explained"])
    return out


def _where(prob: Problem, e: np.ndarray) -> list[dict]:
    b = {}
    for name in ("t", "omega_rot", "F_r", "domega", "phi_rot", "x_r", "temp"):
        if all(name in lg.sig for lg in prob.logs):
            b[name] = np.concatenate([lg.agg(lg.sig[name]) for lg in prob.logs])
    b["x_r_max"] = prob.logs[0].sig["x_r_max"]
    ok = np.isfinite(e)
    b = {k: (v[ok] if isinstance(v, np.ndarray) else v) for k, v in b.items()}
    rows = slice_table(e[ok], regimes(b))
    # concentration: share of error per share of time
    for r in rows:
        r["concentration"] = r["share"] / max(r["fraction_of_time"], 1e-9)
    return rows


def explain(verdict: str, best: dict | None, sig_rank: list[dict], where: list[dict], lib,
            rest: dict | None = None) -> str:
    cand = [r for r in where if r["fraction_of_time"] >= 0.03 and r["regime"] not in ("time",)]
    hot = max(cand, key=lambda r: r["concentration"]) if cand else None
    hot_txt = (f"The residual is largest in the slice '{hot['regime']}: {hot['slice']}' "
               f"({100 * hot['share']:.0f} % of the squared error in {100 * hot['fraction_of_time']:.0f} % of the time)"
               if hot else "The residual shows no regime concentration")
    top = sig_rank[0] if sig_rank else None
    sig_txt = (f"; the signal that explains most of it is {top['name']} ({100 * top['explained']:.0f} %)"
               if top and top["explained"] > 0.02 else "")
    if verdict == "none":
        b = (f" The best candidate, `{best['name']}`, removes {100 * best['error_reduction']:.0f} % on "
             f"held-out data but is not named: {'; '.join(best['why_not'])}."
             if best and best.get("why_not") else "")
        return f"{hot_txt}{sig_txt}. No library effect is named.{b}"
    eff = lib[verdict]
    if best and best.get("evidence") == KINDS[1] and rest:
        return (f"In the zero check (at rest, steering wheel released, no force) the torque sensor reads "
                f"{rest['T_sen_mean']:+.3f} Nm where the column carries no torque: {eff.hint}. Adding "
                f"`{verdict}` removes {100 * best['error_reduction']:.0f} % of the held-out zero-check "
                f"residual.")
    return (f"{hot_txt}{sig_txt}: {eff.hint}. Adding `{verdict}` removes "
            f"{100 * best['error_reduction']:.0f} % of it on held-out data.")


def _load_dir_text(ld: dict | None) -> str:
    if not ld or not ld["significant"]:
        return ""
    return (f" The friction's load term differs between pushing and pulling rack forces (removes "
            f"{1e3 * ld['rms_removed']:.2f} mNm held out, p = {ld['p_value']:.2g}; a motor torque-gain error "
            "looks the same): the diagnosis fits it with the baseline; for the estimator, run preload-id with "
            "both preload signs and `fit friction` (4-quadrant map, torque gain).")


def _test_candidates(prob: Problem, keep: list[str], cands: list[str], cv: CrossVal, alpha: float,
                     margin: float, tau: float, lib, m_tests: int | None = None,
                     progress=None, shape: bool = True) -> tuple[list[dict], np.ndarray, int]:
    """One forward-selection step: every candidate against the baseline `keep` (the batch test and
    the gates of `diagnose_stats`) at alpha / M, M the (candidate, kind) tests of the step or
    `m_tests`. `shape=False`: a test of whether a dependence is there, not of the term's shape (the
    load direction), without the flexibility gate's steps. Returns (rows, baseline held-out
    residual, M)."""
    e0, sse0, cnt = cv(keep)
    n_train = cv.n_train
    has = cnt.sum(axis=1) > 0

    def kinds_of(c: str) -> list[int]:
        # sliding: every effect; zero check: only effects that predict the reading at rest
        return [g for g in range(len(KINDS)) if has[g] and (g == 0 or lib[c].shows_at_rest)]

    M = m_tests or max(sum(len(kinds_of(c)) for c in cands), 1)
    rows = []
    group = prob.log_id * len(KINDS) + prob.kind
    for c in cands:
        if progress is not None:
            progress(" + ".join([*keep, c]))
        e1, sse1, _ = cv(keep + [c])
        by = {KINDS[g]: st.score(sse0[g], sse1[g], cnt[g], n_train, margin, e0[prob.kind == g],
                                 e1[prob.kind == g], group[prob.kind == g]) for g in kinds_of(c)}
        for sc in by.values():
            sc["passes_test"] = bool(sc["p_value"] < alpha / M)
        ev = max(by, key=lambda g: (by[g]["passes_test"], by[g]["error_reduction"])) if by else KINDS[0]
        best = by.get(ev) or st.score(sse0[0], sse0[0], cnt[0], n_train, margin)
        full = prob.fit(keep + [c])
        profiles = profile_sets(prob, full, c, tau)
        why_not = [] if best.get("passes_test") else [
            f"held-out RMS removed {1e3 * best['rms_removed']:.2f} mNm is not significantly above the "
            f"margin {1e3 * margin:.2f} mNm (p = {best['p_value']:.2g} >= {alpha / M:.2g})"]
        why_not += st.identifiability(full, lib[c], tau, profiles)
        flex = flexibility(prob, keep, c, cv, sse1, KINDS.index(ev), full.effect_params.get(c, {}), shape) \
            if not why_not else None
        if flex and not flex["beats_basis"]:
            why_not.append(f"a physics-free basis with the same {flex['free_params']} free parameters on "
                           f"{', '.join(flex['signals'])} does as well on held-out data "
                           f"({1e3 * flex['rmse_basis']:.3f} vs {1e3 * best['rmse_heldout']:.3f} mNm)")
        if flex and not flex["beats_steps"]:
            why_not.append(f"steps of its own regressors with the same {flex['steps_params']} free parameters do as "
                           f"well on held-out data ({1e3 * flex['rmse_steps']:.3f} vs {1e3 * flex['rmse_effect']:.3f} "
                           "mNm): the data do not follow its shape")
        rows.append({"name": c, "error_reduction": best["error_reduction"], "p_value": best["p_value"],
                     "t": best["t"], "folds_improved": best["folds_improved"], "folds": best["folds"],
                     "rms_removed": best["rms_removed"], "significant": not why_not, "why_not": why_not,
                     "flexibility": flex, "params": full.effect_params.get(c, {}),
                     "rmse_heldout": best["rmse_heldout"], "evidence": ev, "by_kind": by,
                     "profile": profiles, "summary": lib[c].summary})
    rows.sort(key=lambda r: (-int(r["significant"]), -r["error_reduction"]))
    return rows, e0, M


def profile_sets(prob: Problem, full, c: str, tau: float) -> dict:
    """The profile-likelihood set (`diagnose_stats.profile_gate`) of each searched parameter of `c`
    in the fit `full` on all rows."""
    out = {}
    sse_fit = full.rmse ** 2 * full.n
    for p in prob.lib[c].nonlinear_params:
        grid, sse = prob.profile(full, c, p.name)
        out[p.name] = st.profile_gate(grid, sse, min(sse_fit, float(sse.min())), full.n, len(full.values), tau)
    return out


def _pair_stage(prob: Problem, base: list[str], rows: list[dict], cv: CrossVal, alpha: float,
                alpha_next: float, margin: float, tau: float, lib) -> dict:
    """Two effects that hide each other: when no candidate passes alone, the PAIR_TOP candidates that
    remove most on held-out data (with no searched parameter at the edge of its range) are tried in
    pairs. A pair is named when the two together pass the batch test against the baseline at
    alpha / P, P the number of pairs of all candidates (the pairs not computed can only lower the
    chance of naming one, so under "no effect" the stage names something with probability <= alpha),
    and each passes every test and gate against the baseline plus the other (so both are needed), at
    the level of a second forward step, alpha_next / (M - 1)."""
    n = len(rows)
    P = max(n * (n - 1) // 2, 1)
    # a searched parameter at the edge of its range stays there with a partner; a linear CI may not
    top = [r["name"] for r in rows if r["error_reduction"] > 0
           and not st.at_search_edge(lib[r["name"]], r["params"])][:PAIR_TOP]
    e0, sse0, cnt = cv(base)
    group = prob.log_id * len(KINDS) + prob.kind
    sl = prob.kind == 0
    tried = []
    for i, a in enumerate(top):
        for b in top[i + 1:]:
            e1, sse1, _ = cv(base + [a, b])
            sc = st.score(sse0[0], sse1[0], cnt[0], cv.n_train, margin, e0[sl], e1[sl], group[sl])
            entry = {"pair": [a, b], "p_value": sc["p_value"], "rms_removed": sc["rms_removed"],
                     "error_reduction": sc["error_reduction"], "named": False, "given_other": {}}
            if sc["p_value"] < alpha / P:
                for x, y in ((a, b), (b, a)):
                    r, _, _ = _test_candidates(prob, base + [y], [x], cv, alpha_next, margin, tau, lib,
                                               m_tests=n - 1)
                    entry["given_other"][x] = {"p_value": r[0]["p_value"], "rms_removed": r[0]["rms_removed"],
                                               "why_not": r[0]["why_not"]}
                entry["named"] = all(not g["why_not"] for g in entry["given_other"].values())
            tried.append(entry)
    best = [t for t in tried if t["named"]]
    return {"alpha": alpha, "pairs_of_all": P, "level": alpha / P, "tried": tried,
            "named": max(best, key=lambda t: t["error_reduction"])["pair"] if best else []}


def _pointer(prob: Problem, cv: CrossVal, base: list[str], e_params: np.ndarray, load_dir: dict | None) -> dict:
    """The pointer on the residual of the params' own model structure; when the load-direction test
    is significant, that finding first and the residual with its term for the ranking (a load
    direction the params lack would otherwise be all the ranking shows)."""
    ns = prob.n_slide
    if load_dir and load_dir["significant"]:
        return pointer(prob, cv(base)[0][:ns], load_direction=load_dir)
    return pointer(prob, e_params[:ns])


def _cautions(params, rows: list[dict], named: list[str], lib) -> list[str]:
    """What the user should know about the params the diagnosis rests on and, from each candidate's
    effect (`Effect.cautions`), what a named effect will do for the estimate."""
    out = []
    if "lugre" not in (params.fit or {}):
        out.append(f"sigma0 = {params.lugre.sigma0:.3g} Nm/rad is not fitted on a log (no [fit.lugre]): the rows "
                   "counted as gross sliding (five presliding angles T_fs/sigma0 after a reversal) rest on it, and "
                   "softer bristles leave presliding rows in the fit; run `epsrig fit lugre` on a sweep first")
    for r in rows:
        out += lib[r["name"]].cautions(params, r, named)
    return out


def _select(prob: Problem, base: list[str], cands: list[str], cv: CrossVal, alpha: float, margin: float,
            tau: float, lib, max_effects: int, progress=None) -> dict:
    """Forward selection from `base`, then the pair stage when nothing passed alone. Returns the named
    effects in order, the steps, the last step's M, the pair stage (or None), the first step's rows
    (each with `named` and a `why_not` that says why a candidate that passed was not named) and the
    first step's baseline residual `e0`."""
    named: list[str] = []
    steps: list[dict] = []
    rows, e0, M = _test_candidates(prob, base, cands, cv, alpha, margin, tau, lib, progress=progress)
    first_rows = rows
    while rows and rows[0]["significant"] and len(named) < max_effects:
        named.append(rows[0]["name"])
        steps.append({"named": rows[0]["name"], "bonferroni_m": M})
        rest = [c for c in cands if c not in named]
        if not rest or len(named) >= max_effects:
            break
        rows, _, M = _test_candidates(prob, base + named, rest, cv, alpha, margin, tau, lib, progress=progress)
        steps[-1]["next"] = [{"name": r["name"], "significant": r["significant"], "why_not": r["why_not"]}
                             for r in rows[:3]]
    pairs = None
    if not named and len(first_rows) >= 2:
        pairs = _pair_stage(prob, base, first_rows, cv, alpha * st.PAIR_SHARE, alpha, margin, tau, lib)
        named = list(pairs["named"])
        if named:
            steps.append({"named": named[0], "pair": named, "bonferroni_m": pairs["pairs_of_all"]})
    # the rows are the first step's; one that passed there but was not named failed a later step
    # (the named effects explain what it did) or was not tested because max_effects were named
    last = {r["name"]: r["why_not"] for r in rows} if rows is not first_rows else {}
    for r in first_rows:
        r["named"] = r["name"] in named
        if pairs and r["named"]:  # named by the pair stage: it failed the single test, passed with its partner
            other = [n for n in named if n != r["name"]][0]
            g = next(t for t in pairs["tried"] if t["pair"] == named)["given_other"][r["name"]]
            r.update(significant=True, why_not=[], named_with=other,
                     p_given_other=g["p_value"], rms_removed_given_other=g["rms_removed"])
        elif r["significant"] and not r["named"]:
            r["why_not"] = ([f"not significant once {', '.join(named)} joined the baseline: "
                             + "; ".join(last[r["name"]])] if r["name"] in last else
                            [f"not tested after {', '.join(named)}: at most {max_effects} effects are named"])
    first_rows.sort(key=lambda r: (-int(r["named"]), -int(r["significant"]), -r["error_reduction"]))
    return {"named": named, "steps": steps, "M": M, "pairs": pairs, "rows": first_rows, "e0": e0}


class HeldOut(NamedTuple):
    """What every test of a diagnosis shares (`held_out_setup`)."""

    keep: list[str]     # the params' own effects
    lib: dict           # the effect library (built-in and the effect files)
    prob: Problem
    base: list[str]     # the baseline: keep, and the load-direction term when both load signs were seen
    base_fit: object    # its in-sample fit
    cv: CrossVal        # folds with a gap of the baseline residual's correlation length
    gap: float          # s
    tau: float          # the baseline residual's integrated correlation time (rows)


def held_out_setup(logs: list[LogData], params, effect_files=(), k: int = K_FOLDS) -> HeldOut:
    """The problem, baseline and cross-validation of a diagnosis of `logs` with `params`."""
    keep = [e.name for e, _ in entries_of(params)]
    lib = library(list(effect_files) + [ent.file for ent in params.effects if ent.file])
    prob = Problem(logs, {**lib, LOAD_DIR: LOAD_DIRECTION})  # its own dict: the competitors join it
    ns = prob.n_slide
    base = keep + ([LOAD_DIR] if both_load_signs(prob.logs) else [])  # load_direction.py
    base_fit = prob.fit(base)
    r_in = prob.residual(base_fit)
    gap, tau = st.correlation_length(r_in[:ns], prob.t[:ns], prob.log_id[:ns])
    cv = CrossVal(prob, *st.folds(prob.t, prob.log_id, prob.kind, k, gap), k)
    return HeldOut(keep, lib, prob, base, base_fit, cv, gap, tau)


def diagnose(logs: list[LogData], params, effect_files=(), candidates: list[str] | None = None,
             k: int = K_FOLDS, alpha: float = ALPHA, margin: float = MARGIN, max_effects: int = 3,
             progress=None, rack_force: bool = True) -> Diagnosis:
    """Forward selection (module docstring): name the best candidate that passes, refit with it, test
    the rest; `verdict` is the first named effect or "none", `effects_named` all in order.
    `progress(what)`: called before each candidate model is cross-validated; `rack_force`: score the
    named effects and the best candidates on the held-out rack-force estimate too (`rack_gain`)."""
    keep, lib, prob, base, base_fit, cv, gap, tau = held_out_setup(logs, params, effect_files, k)
    cands = [c for c in (candidates or list(lib)) if c not in keep]
    ns = prob.n_slide
    load_dir = None
    if base != keep:
        # its claim is the direction (the pointer's sign(F_r)), not the shape of a named effect
        ld_rows, _, _ = _test_candidates(prob, keep, [LOAD_DIR], cv, alpha, margin, tau, prob.lib, shape=False)
        load_dir = {kk: ld_rows[0][kk] for kk in ("significant", "p_value", "rms_removed", "error_reduction",
                                                 "params", "why_not")}
    e_params = cv(keep)[0]
    sel = _select(prob, base, cands, cv, alpha, margin, tau, lib, max_effects, progress)
    named, steps, M, pairs, rows, e0 = sel["named"], sel["steps"], sel["M"], sel["pairs"], sel["rows"], sel["e0"]
    sup = support(prob, cv.train, cv.tests, base, candidate_pool(rows), tau, margin)
    if rack_force:  # what the named effects and the best candidates do for the estimate (reported, not a test of names)
        rack_figures(RackForceCV(prob, cv.folds, cv.train, k, params), rows, base, named, alpha)
    verdict = named[0] if named else "none"
    f = cv.folds
    y = prob.y[:ns]
    rmse0 = float(np.sqrt(np.nansum(e0[:ns] ** 2) / max(np.isfinite(e0[:ns]).sum(), 1)))
    # signals and the pointer see the residual of the params' own model structure (without the
    # load-direction term), so a load-direction dependence is still pointed at
    srank = rank_signals(prob, np.nan_to_num(e_params[:ns]), f[:ns], k)
    where = _where(prob, e0[:ns])
    sd = float(np.std(y))
    rest = None
    if ns < len(prob.y):
        yr = prob.y[ns:]
        rest = {"blocks": int(len(yr)), "reading_mean": float(np.mean(yr)),
                "T_sen_mean": float(np.mean(yr) / prob.logs[0].sig["r"]),
                "rmse": float(np.sqrt(np.nansum(e0[ns:] ** 2) / max(np.isfinite(e0[ns:]).sum(), 1)))}
    return Diagnosis(
        baseline={"rmse": rmse0, "rmse_rel_std": rmse0 / sd if sd > 0 else math.nan,
                  "rmse_in_sample": base_fit.rmse, "effects": base,
                  "params": {kk: base_fit.values[kk] for kk in base_fit.values},
                  "zero_check": rest},
        effects=rows,
        signals=srank,
        verdict=verdict,
        effects_named=named,
        load_direction=load_dir,
        selection=steps,
        explanation=explain(verdict, rows[0] if rows else None, srank, where, lib, rest) + _load_dir_text(load_dir),
        test={"method": "blocked CV in time with a gap of the residual's correlation length, one-sided "
                        "batch-means test on the held-out rows of H0: RMS removed <= margin, "
                        "Bonferroni, forward selection with a pair stage; identifiability and "
                        "flexibility gates",
              "folds": k, "alpha": alpha, "alpha_pairs": alpha * st.PAIR_SHARE, "bonferroni_m": M, "margin": margin,
              "gap_s": gap, "tau_rows": tau},
        pair_stage=pairs,
        cautions=_cautions(params, rows, named, lib),
        where=sorted(where, key=lambda r: -r["concentration"])[:12],
        data={"logs": [lg.name for lg in prob.logs], "blocks": int(ns),
              "zero_check_blocks": int(len(prob.y) - ns)},
        residual=Residual(prob.t[:ns], prob.log_id[:ns], e0[:ns], y),
        pointer=_pointer(prob, cv, base, e_params, load_dir) if verdict == "none" else None,
        support=sup,
    )


def write_report(d: Diagnosis, logs: list[LogData], out_dir):
    """PNG plots (held-out error reduction per effect, signals ranking, residual against the top
    signals) and one self-contained HTML page with the verdict and the tables."""
    plt = pyplot()
    rep = Report(out_dir, "Diagnose: which effects are missing", f"verdict: {d.verdict}. {d.explanation}")
    parts = rep.parts
    parts += [f"<p>Baseline held-out residual RMS {d.baseline['rmse']:.4g} Nm. Test: "
             f"{html.escape(d.test['method'])}, folds {d.test['folds']}, alpha {d.test['alpha']} / "
             f"{d.test['bonferroni_m']}, margin {d.test['margin']} Nm, gap {d.test['gap_s']:.3g} s. "
             f"Named: {html.escape(', '.join(d.effects_named) or 'none')}.</p>",
             "<div class='scroll'><table><tr><th>effect</th><th>error reduction</th><th>p</th><th>folds improved</th>"
             "<th>named</th><th>why not</th><th>params</th></tr>"]
    for r in d.effects:
        ps = ", ".join(f"{k}={v:.4g}" for k, v in r["params"].items())
        parts.append(f"<tr><td>{html.escape(r['name'])}</td><td>{100 * r['error_reduction']:.1f} %</td>"
                     f"<td>{r['p_value']:.2g}</td><td>{r['folds_improved']}/{r['folds']}</td>"
                     f"<td>{'yes' if r['named'] else 'no'}</td><td>{html.escape('; '.join(r['why_not']))}</td>"
                     f"<td>{html.escape(ps)}</td></tr>")
    parts.append("</table></div>")
    img = rep.figure

    fig, ax = plt.subplots(1, 2, figsize=(12, 3.5))
    ax[0].barh([r["name"] for r in d.effects][::-1], [r["error_reduction"] for r in d.effects][::-1],
               color=["tab:green" if r["significant"] else "tab:gray" for r in d.effects][::-1])
    ax[0].set_xlabel("held-out error reduction")
    sg = d.signals[:10]
    ax[1].barh([s["name"] for s in sg][::-1], [s["explained"] for s in sg][::-1])
    ax[1].set_xlabel("share of the residual explained (held out)")
    img(fig, "effects_signals.png")
    res = d.residual
    if res is not None and logs:
        e = res.e
        top = [s["name"] for s in d.signals[:4]]
        fig, axs = plt.subplots(1, len(top), figsize=(3.2 * len(top), 2.8), sharey=True)
        for a, name in zip(np.atleast_1d(axs), top, strict=False):
            x = np.concatenate([lg.agg(lg.sig[name]) for lg in logs if len(lg.y)])
            if len(x) == len(e):
                a.plot(x, e, ".", ms=1)
            a.set_xlabel(name)
        np.atleast_1d(axs)[0].set_ylabel("held-out residual (Nm)")
        img(fig, "residual_vs_signals.png")
        fig, ax = plt.subplots(figsize=(12, 3))
        for i in np.unique(res.log_id):
            m = res.log_id == i
            ax.plot(res.t[m], e[m], lw=0.6, label=Path(logs[int(i)].name).name)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("residual (Nm)")
        ax.legend(fontsize=7)
        img(fig, "residual_time.png")
    parts.append("<h2>Where</h2><div class='scroll'><table><tr><th>regime</th><th>slice</th><th>time %</th><th>share of error %</th></tr>")
    for r in d.where:
        parts.append(f"<tr><td>{html.escape(r['regime'])}</td><td>{html.escape(r['slice'])}</td>"
                     f"<td>{100 * r['fraction_of_time']:.1f}</td><td>{100 * r['share']:.1f}</td></tr>")
    parts.append("</table></div>")
    return rep.write()
