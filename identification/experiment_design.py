"""What the logs cannot tell, and the experiment that can (`diagnose`'s `ambiguous`, `unexcited`,
`next_experiments` and `lash_test`).

Inputs: the `Diagnosis` that `identification.diagnose.diagnose` returns (per candidate the fitted parameters
and, per kind of observation, the held-out SSE of every fold) and the prepared logs it was computed
on (`effect_fit.LogData`), so nothing here refits a candidate.

Ambiguous (two reasons):
- scores: the best candidate and every other candidate that removes at least AMBIG_MIN_REDUCTION of
  the held-out error are compared fold by fold, d_k = ln(SSE_other,k / SSE_best,k), by a two-sided
  paired t-test (df = folds - 1); p >= AMBIG_ALPHA means the logs do not rank the two.
- collinear columns: the regressors of two effects (at their fitted non-linear parameters) span
  nearly the same direction on these logs - the largest principal cosine between the two column
  spaces exceeds COLLINEAR (0.9). Uncentred, because the model has no intercept: it is the angle the
  least-squares solve sees. The eq. (3) gains count as a group of their own (k0, kw, kr), so a
  torque-sensor offset in pure sliding (exactly u+ - u-, a shift of k0+ against k0-) shows here, and a
  motor torque-gain error (T_extra = g T_em, not a library effect: `torque_gain`) against kr+/kr-.

Unexcited: an effect whose regressor the logs barely move, with the figure: each effect's own
check (`Effect.excitation`, on the logs seen through `LogsExcitation`), built-in or from a user file.
Next experiments (`experiments.py`): for every unexcited effect and every ambiguous group, the
procedure (and its parameters) that adds the missing excitation, as an `epsrig run` line to paste.

Lash test: a centre-reversal (or any log with the rack at rest under low force of both signs) shows
lash directly as the jump of the gap g = phi_rot / i_APA - x_r between the two contact lines,
g = g0 + C F_r + (lash/2) sign(F_r) (docs/how-to/experiments.md); the friction balance does not see
it. The jump term is tested like a diagnose candidate: blocked K-fold CV in time with a gap of the
residual's correlation length, the one-sided batch-means test on the held-out rows
(`diagnose_stats.batch_test`), and a minimum error reduction.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import stats

from estimator.effects import entries_of, library
from estimator.effects.backlash import LASH_F_MAX, LASH_F_MIN, MIN_REST_S, rest_near_centre

from . import diagnose_stats as st
from .diagnosis import Diagnosis
from .effect_data import LogData
from .effect_fit import BASE_NAMES, Problem
from .experiments import BASE_GROUPS, EXPERIMENTS, advised, command, merge_params, next_experiments  # noqa: F401 - re-exported
from .segments import DYNAMIC_PROCEDURES, log_windows
from .torque_gain import fit_torque_gain

AMBIG_ALPHA = 0.05
#: candidates below this held-out error reduction are not grouped by score (nothing to tell apart)
AMBIG_MIN_REDUCTION = 0.1
COLLINEAR = 0.9
LASH_K = 10
LASH_MIN_REDUCTION = 0.25
LASH_MIN = 20e-6              # m     smallest lash worth naming (the rack position resolution is ~1 um)



def _cat(logs: list[LogData], name: str) -> np.ndarray | None:
    """Block means of signal `name` over the sliding blocks of `logs`; None when a log lacks it."""
    if not all(name in lg.sig for lg in logs):
        return None
    return np.concatenate([lg.agg(lg.sig[name]) for lg in logs]) if logs else np.zeros(0)


# -- excitation -------------------------------------------------------------------------------------
class LogsExcitation:
    """The prepared logs as an effect's excitation check reads them (estimator.effects.ExcitationData):
    block figures over the gross-sliding blocks of the logs that have them, full-rate figures over
    every log, also one without sliding (a centre-reversal)."""

    def __init__(self, logs: list[LogData], zero_blocks: int):
        self._logs = list(logs)
        self._sliding = [lg for lg in logs if len(lg.y)]
        self.zero_blocks = int(zero_blocks)
        first = self._sliding[0] if self._sliding else None
        self.block_s = float(first.sig["dt"]) * first.blocks.shape[1] if first else 0.0

    def sliding(self, name: str) -> np.ndarray | None:
        return _cat(self._sliding, name)

    def constant(self, name: str) -> float:
        return float(self._logs[0].sig[name])

    def full_rate(self) -> list[tuple[dict, np.ndarray]]:
        return [(lg.sig, lg.valid_full) for lg in self._logs]


def excitation(logs: list[LogData], zero_blocks: int, lib=None) -> dict[str, dict]:
    """Per effect of `lib` (default: the built-in library) and the torque-gain error: the figure that
    shows how well the logs excite its regressor, and whether that is enough ("excited"); effects
    without a requirement are left out."""
    data = LogsExcitation(logs, zero_blocks)
    out: dict[str, dict] = {}
    for eff in advised(lib).values():
        rec = eff.excitation(data)
        if rec is not None:
            out[eff.name] = rec
    return out


# -- ambiguity --------------------------------------------------------------------------------------
def _paired_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided paired t-test of ln(a_k / b_k) = 0 over the folds both have."""
    ok = (a > 0) & (b > 0)
    d = np.log(a[ok] / b[ok])
    if len(d) < 2 or np.std(d, ddof=1) == 0:
        return 1.0 if not len(d) or np.all(d == 0) else 0.0
    tstat = float(np.mean(d) / (np.std(d, ddof=1) / math.sqrt(len(d))))
    return float(2 * stats.t.sf(abs(tstat), len(d) - 1))


def score_groups(rows: list[dict]) -> list[dict]:
    """The best candidate and the others the held-out fold scores do not rank against it."""
    rel = [r for r in rows if r["error_reduction"] >= AMBIG_MIN_REDUCTION and "sliding" in r.get("by_kind", {})
           and "fold_sse" in r["by_kind"]["sliding"]]
    if len(rel) < 2:
        return []
    best = max(rel, key=lambda r: r["by_kind"]["sliding"]["error_reduction"])
    b = np.asarray(best["by_kind"]["sliding"]["fold_sse"], float)
    group, ps = [best["name"]], []
    for r in rel:
        if r is best or (r.get("named") and best.get("named")):  # both in the model: not alternatives
            continue
        p = _paired_p(np.asarray(r["by_kind"]["sliding"]["fold_sse"], float), b)
        if p >= AMBIG_ALPHA:
            group.append(r["name"])
            ps.append(f"{r['name']} p = {p:.2g}")
    if len(group) < 2:
        return []
    return [{"effects": group, "kind": "scores",
             "reason": f"held-out sliding errors of {', '.join(group)} not significantly different "
                       f"(two-sided paired t-test over the folds against {best['name']}: {'; '.join(ps)})"}]


def _orth(A: np.ndarray) -> np.ndarray:
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    return U[:, s > 1e-9 * (s[0] if len(s) else 1.0)] if len(s) and s[0] > 0 else U[:, :0]


def max_cosine(A: np.ndarray, B: np.ndarray) -> float:
    """Largest principal cosine between the column spaces of A and B (uncentred)."""
    QA, QB = _orth(A), _orth(B)
    if not QA.shape[1] or not QB.shape[1]:
        return 0.0
    return float(np.linalg.svd(QA.T @ QB, compute_uv=False)[0])


def columns(prob: Problem, rows: list[dict]) -> dict[str, np.ndarray]:
    """Each candidate's regressor columns at its fitted non-linear parameters (all rows), the eq. (3)
    groups and the torque-gain column g T_em."""
    cols: dict[str, np.ndarray] = {}
    for r in rows:
        eff = prob.lib[r["name"]]
        nl = {p.name: float(r["params"].get(p.name, p.init)) for p in eff.nonlinear_params}
        _, M = prob.eff_cols(r["name"], nl)
        if M.shape[1] == 0 and not eff.has_columns:
            M = prob.eff_offset(r["name"], {**nl, **r["params"]})[:, None]
        if M.shape[1]:
            cols[r["name"]] = M
    for g, names in BASE_GROUPS.items():
        cols[g] = prob.B[:, [BASE_NAMES.index(k) for k in names]]
    te = _cat(prob.logs, "T_em")
    if te is not None:   # the zero check (override off) does not see a gain error
        cols["torque_gain"] = np.concatenate([te, np.zeros(len(prob.y) - prob.n_slide)])[:, None]
    return cols


def _kind_cosine(A: np.ndarray, B: np.ndarray, kinds: np.ndarray) -> float:
    """Principal cosine on every kind of rows where one of the two predicts something; the smallest
    counts (a kind where only one of them acts, e.g. the zero check for a sensor offset against the
    eq. (3) gains, tells them apart)."""
    cs = []
    for g in np.unique(kinds):
        m = kinds == g
        na, nb = np.linalg.norm(A[m]), np.linalg.norm(B[m])
        if na == 0 and nb == 0:
            continue
        cs.append(max_cosine(A[m], B[m]) if na > 0 and nb > 0 else 0.0)
    return min(cs) if cs else 0.0


def collinear_groups(cols: dict[str, np.ndarray], kinds: np.ndarray) -> list[dict]:
    """Connected groups of effects (and eq. 3 gain groups) whose columns are pairwise collinear."""
    ok = np.all(np.isfinite(np.column_stack(list(cols.values()))), axis=1)
    names = list(cols)
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if a in BASE_GROUPS and b in BASE_GROUPS:
                continue
            c = _kind_cosine(cols[a][ok], cols[b][ok], kinds[ok])
            if c > COLLINEAR:
                pairs.append((a, b, c))
    comp: dict[str, set[str]] = {}
    for a, b, _ in pairs:
        merged = comp.get(a, {a}) | comp.get(b, {b})
        for m in merged:
            comp[m] = merged
    out, seen = [], set()
    for a, _b, _ in pairs:
        grp = comp[a]
        if id(grp) in seen:
            continue
        seen.add(id(grp))
        cos = "; ".join(f"{x}~{y} {c:.3f}" for x, y, c in pairs if x in grp)
        out.append({"effects": sorted(grp), "kind": "collinear",
                    "cosine": max(c for x, _, c in pairs if x in grp),
                    "reason": f"fitted columns collinear on these logs (|corr| > {COLLINEAR}, uncentred: {cos})"})
    return out


def torque_gain(logs: list[LogData], params, prob: Problem, col: np.ndarray | None) -> dict | None:
    """Relative motor torque-gain error e (the motor applies (1 + e) T_em, the ECU reports T_em),
    fitted as `fit friction` does (`identification.torque_gain.fit_torque_gain`: the constant-speed
    windows' means of the static logs, a random-effect WLS valid for the correlated samples inside a
    window) with the eq. (3) gains. `cosine_with_kr`: the angle of the g T_em column against kr+/kr-
    on the sliding rows (`collinear_groups`); with one load sign they are collinear and e is not
    determined (`determined` false, `why` says which condition failed)."""
    if col is None:
        return None
    windows = []
    for lg in logs:
        if lg.procedure in DYNAMIC_PROCEDURES or not Path(lg.name).is_file():
            continue
        windows += log_windows(lg.name, params.mechanics)[0].windows
    ns = prob.n_slide
    ok = np.isfinite(col[:ns, 0]) & np.all(np.isfinite(prob.B[:ns]), axis=1)
    cos = max_cosine(prob.B[:ns][ok][:, [BASE_NAMES.index(k) for k in BASE_GROUPS["kr"]]], col[:ns][ok])
    tg = fit_torque_gain(windows, params.mechanics.T_em_gain)
    out = {"gain_error": tg["value"], "gain_error_se": tg.get("se"), "ci95": tg["ci95"],
           "determined": bool(tg["determined"]), "cosine_with_kr": cos, "n_windows": len(windows),
           "method": tg["method"], "why": tg.get("why")}
    if tg["value"] is not None:
        out.update(kr_pos=tg["friction"]["kr_pos"], kr_neg=tg["friction"]["kr_neg"])
    return out


# -- lash from the gap ------------------------------------------------------------------------------
def lash_test(logs: list[LogData], k: int = LASH_K) -> dict | None:
    """Held-out test of the lash jump in g = phi_rot/i_APA - x_r at rest under low force (module
    docstring); None when no log has the rack at rest under both force signs. The test is the
    diagnosis's own (`diagnose_stats.batch_test` on the held-out rows of blocked folds with a gap of
    the residual's correlation length): H0 "the lash term removes no held-out RMS of the gap"."""
    X, g, t, lid = [], [], [], []
    for i, lg in enumerate(logs):
        s = lg.sig
        if "x_r" not in s or "phi_rot" not in s:
            continue
        m = rest_near_centre(s, lg.valid_full & np.isfinite(s["phi_rot"]))
        if (m & (s["F_r"] > 0)).sum() * s["dt"] < MIN_REST_S or (m & (s["F_r"] < 0)).sum() * s["dt"] < MIN_REST_S:
            continue
        idx = np.flatnonzero(m)
        X.append(np.column_stack([s["F_r"][idx], 0.5 * np.sign(s["F_r"][idx])]))
        g.append(s["phi_rot"][idx] / s["i_APA"] - s["x_r"][idx])
        t.append(np.asarray(s["t"], float)[idx] if "t" in s else idx * s["dt"])
        lid.append(np.full(len(idx), i))
    if not X:
        return None
    X, g, t, lid = (np.concatenate(v) for v in (X, g, t, lid))
    D = (lid[:, None] == np.unique(lid)[None, :]).astype(float)   # g0 per log (phi_rot has its own zero)
    A0, A1 = np.column_stack([D, X[:, 0]]), np.column_stack([D, X])
    r_in = g - A0 @ np.linalg.lstsq(A0, g, rcond=None)[0]
    gap, _ = st.correlation_length(r_in, t, lid)
    fold, train = st.folds(t, lid, np.zeros(len(g), int), k, gap)
    e0, e1 = np.full(len(g), np.nan), np.full(len(g), np.nan)
    for j in range(k):
        te = fold == j
        for A, e in ((A0, e0), (A1, e1)):
            th = np.linalg.lstsq(A[train[j]], g[train[j]], rcond=None)[0]
            e[te] = g[te] - A[te] @ th
    bt = st.batch_test(e0, e1, lid, 0.0)
    ok = np.isfinite(e0) & np.isfinite(e1)
    red = 1.0 - math.sqrt(float(e1[ok] @ e1[ok]) / float(e0[ok] @ e0[ok])) if ok.any() and e0[ok] @ e0[ok] > 0 else 0.0
    th, *_ = np.linalg.lstsq(A1, g, rcond=None)
    r = g - A1 @ th
    cov = float(r @ r) / max(len(g) - A1.shape[1], 1) * np.linalg.pinv(A1.T @ A1)
    p = bt["p_value"]
    lash = float(th[-1])
    return {"effect": "backlash", "lash": lash, "lash_se": float(math.sqrt(max(cov[-1, -1], 0.0))),
            "compliance": float(th[-2]), "error_reduction": red, "p_value": p, "samples": int(len(g)),
            "batches": bt["batches"], "logs": [logs[int(i)].name for i in np.unique(lid)],
            "significant": bool(p < AMBIG_ALPHA and red >= LASH_MIN_REDUCTION and lash >= LASH_MIN),
            "test": "gap phi_rot/i_APA - x_r = g0 + C F_r (+ lash/2 sign F_r) at rest, |F_r| in "
                    f"[{LASH_F_MIN:.0f}, {LASH_F_MAX:.0f}] N, blocked {k}-fold CV with a gap of "
                    f"{gap:.3g} s, one-sided batch-means test of the held-out RMS removed"}


def advise(d: Diagnosis, logs: list[LogData], params, effect_files=(), rig: str = "sim",
           quick: bool = False) -> dict:
    """`ambiguous`, `unexcited`, `next_experiments` and `lash_test` for the diagnosis `d` computed on
    `logs` with `params` (the same effect files)."""
    files = list(effect_files) + [ent.file for ent in params.effects if ent.file]
    lib = library(files)
    keep = {e.name for e, _ in entries_of(params)}
    prob = Problem(logs, lib)
    zero = d.zero_check_blocks
    exc = excitation(logs, zero, lib)
    cand = {r["name"] for r in d.effects} | {"torque_gain"}
    unexcited = [{"effect": e, **v} for e, v in exc.items() if not v["excited"] and e in cand and e not in keep]
    cols = columns(prob, d.effects)
    ambiguous = score_groups(d.effects) + collinear_groups(cols, prob.kind)
    lash = lash_test(logs)
    if lash is not None and lash["significant"]:
        unexcited = [u for u in unexcited if u["effect"] != "backlash"]
    return {"ambiguous": ambiguous, "unexcited": unexcited, "lash_test": lash,
            "torque_gain": torque_gain(logs, params, prob, cols.get("torque_gain")),
            "next_experiments": next_experiments(unexcited, ambiguous, rig, quick, d.effects, lib)}


def named(d: Diagnosis, advice: dict) -> list[str]:
    """Effects the logs name: the diagnosis' forward selection (`effects_named`, in order) and a
    significant lash test of the `advice`."""
    out = list(d.effects_named)
    lt = advice.get("lash_test")
    if lt and lt["significant"] and "backlash" not in out:
        out.append("backlash")
    return out


def text_lines(adv: dict) -> list[str]:
    """The advice as the text output of `epsrig diagnose` prints it."""
    lines = []
    for g in adv["ambiguous"]:
        lines.append(f"ambiguous: {' / '.join(g['effects'])}: {g['reason']}")
    for u in adv["unexcited"]:
        lines.append(f"unexcited: {u['effect']}: {u['figure']}")
    lt = adv.get("lash_test")
    if lt:
        # significant figures, not fixed decimals: a lash of microns must not print as 0.000 +- 0.000;
        # rounded before printing so that a tiny negative reduction prints 0.0, not -0
        lines.append(f"lash test: lash {1e3 * lt['lash']:.2g} +- {1e3 * lt['lash_se']:.2g} mm, held-out error "
                     f"reduction {round(100 * lt['error_reduction'], 1) + 0.0:.1f} % (p = {lt['p_value']:.2g})"
                     f"{': backlash named' if lt['significant'] else ''}")
    tg = adv.get("torque_gain")
    if tg and tg["determined"]:
        lo, hi = tg["ci95"]
        lines.append(f"motor torque-gain error {100 * tg['gain_error']:+.2f} % (95 % CI [{100 * lo:+.2f}, "
                     f"{100 * hi:+.2f}] %, {tg['n_windows']} window means; kr+ {tg['kr_pos']:.3e}, "
                     f"kr- {tg['kr_neg']:.3e} Nm/N fitted with it)")
    for s in adv["next_experiments"]:
        lines.append(f"next experiment (separates {', '.join(s['separates'])}): {s['command']}\n    why: {s['why']}")
    return lines
