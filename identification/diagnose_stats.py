"""The statistics behind `diagnose`: folds, the significance test and the gates an effect must pass.

Folds. Every log (and row kind) is cut into K contiguous stretches in time; fold k tests on the k-th
stretch of every log and trains on the rest *minus a gap*: training rows of the same log within
`gap` seconds of the test stretch are dropped. The gap is the correlation length of the baseline
residual (`correlation_length`: the first lag where its autocorrelation falls below 1/e, at least
one block), so a training row carries (almost) no information about the test residual next to it.

Test (`batch_test`). The statistic is the held-out RMS the candidate removes, R0 - R1, over all
held-out rows of one kind: R0 from the baseline's cross-validated residual e0, R1 from the
candidate's e1, each row predicted by the model of the fold that held it out. H0: R0 - R1 <= MARGIN
(the effect removes no more than the margin), one-sided, at ALPHA / M (Bonferroni over the M tests
of one selection step). Its variance comes from the rows themselves, not from K fold means: R0 - R1
is, to first order, the mean of the per-row loss difference g = e0^2/(2 R0) - e1^2/(2 R1) (delta
method), and g is a dependent series, so its mean's variance is estimated by batch means (the
standard estimator for a stationary dependent series), stratified by log: each log's rows (one
group: log and kind) are cut into consecutive batches of BATCH_TAU integrated autocorrelation times
of its own g (sum of 1 + 2 rho over the initial positive autocorrelations), at least MIN_BATCHES of
them, and with w_g = n_g / n the log's share of the rows and s_g, m_g its batch means' spread and
count,

    var(R0 - R1) = sum_g w_g^2 s_g^2 / m_g,   t = (R0 - R1 - MARGIN) / sqrt(var),

with the Welch-Satterthwaite degrees of freedom. The statistic is the row-weighted mean of the
logs' means, so this is its variance; batch means pooled over the logs added the spread *between*
the logs' means to it, which is no sampling variance: an effect that acts in the sweep only (inertia,
a delay) and not in a long quasi-static preload run had its sweep batches far above the preload's,
and that difference counted as noise. Measured on the independent rig's pair unit, the second step
(`inertia_error` given `friction_drift`, 6.16 mNm removed): pooled t = 2.51 over 24 batches (p =
0.0097, not named at 0.0063), stratified t = 6.65 (df 12, p = 1e-5). On the boundary of H0 with
three unequal logs (correlation times 5, 40 and 150 rows) the rejections stay in the binomial band
of the nominal level (tests/unit/test_diagnose_stats.py). A single batch length for all logs (the
most correlated log's) was the estimator before; a length set by the row-weighted correlation time
before that, which let a long, weakly correlated log make the batches of a short, strongly correlated
one too short (9-10 % rejections at a nominal 5 % on that boundary).

Batches five correlation times long are nearly uncorrelated (adjacent batch means correlate by about
tau / (2 b), 0.1 here), and a drift of the effect's visibility over the log (a sweep that excites an
effect only at its high frequencies) inflates s_batch, which makes the test conservative, not liberal.
The rows of a fold share one fitted model; with at most ~10 parameters against thousands of rows the
estimation noise this adds to g is of order p/n of the loss and is ignored. The fold-level corrected
resampled t-test of Nadeau & Bengio (2003), t = (mean d_k - MARGIN) / sqrt((1/K + n_test/n_train) s^2)
over the K per-fold RMS differences d_k, is still reported (`t_folds`, `p_folds`): measured on the
mismatch world it had too little power (ten fold means, each as heterogeneous as the sweep), e.g.
p = 0.03-0.1 for effects that remove 2-4 mNm, against p < 0.005 with the batch test on the same rows.

Margin. MARGIN is a physical resolution, not fitted to any data: half the resolution of the reported
motor torque (1 mNm), i.e. the RMS a model difference must remove to be visible in the torque
reading at all (0.5 mNm = 1.2 N of rack force through i_APA).

Gates (`gates`), each must pass besides the test:
- identifiable: no searched parameter sits on the first or last point of its grid (or at a bound),
  or has a 95 % profile-likelihood set that reaches both ends of its grid (the grid points v with
  SSE(v) - SSE_min <= chi2_1(0.95) s^2 tau, the linear parameters solved again at each v and any
  other searched parameter held at its fitted value: the likelihood-ratio test of Wilks on n / tau
  effective rows; the best of 60 ripple orders on data without a ripple removes some residual, but
  so do the orders at both ends, and the set spans the grid), and not every linear parameter's 95 % interval covers zero (a term of a multi-term effect may be
  absent, e.g. a delay on one signal only; the effect as a whole must differ from zero). The interval is the least-squares one inflated
  by sqrt(tau), tau the integrated autocorrelation time of the residual in rows (the effective
  sample count is n / tau), and for an effect with searched parameters widened to Bonferroni's
  over the G grid points searched (the intervals are those of the best of G fits).
- flexibility: the effect's held-out SSE is below that of two physics-free competitors, a basis
  with as many free parameters on its input signals and step functions of its own regressors
  (identification/flexibility.py).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from estimator.effects import Effect

from .lugre_fit import _tau_int

MARGIN = 0.5e-3        # Nm   half the resolution of the reported motor torque (see docstring)
ALPHA = 0.05
#: the pair stage of the selection (two effects that hide each other) tests at PAIR_SHARE ALPHA in
#: addition to the single-effect steps' ALPHA (left as they are, so they lose no power): under "no
#: effect" the selection names something with probability <= (1 + PAIR_SHARE) ALPHA = 0.06
PAIR_SHARE = 0.2
K_FOLDS = 10
BATCH_TAU = 5          # batch length of the significance test, in integrated autocorrelation times
MIN_BATCHES = 10       # fewer batches than this: the batches are shortened to give this many


def correlation_length(e: np.ndarray, t: np.ndarray, log_id: np.ndarray) -> tuple[float, float]:
    """(seconds, tau): the first lag where the residual's autocorrelation (rows of each log, pooled)
    falls below 1/e, in seconds of the row spacing, and the integrated autocorrelation time tau (rows,
    sum of 1 + 2 rho over the lags before the first negative rho)."""
    lags = 200
    num = np.zeros(lags + 1)
    den = 0.0
    dts = []
    for i in np.unique(log_id):
        x = np.nan_to_num(e[log_id == i])
        x = x - x.mean()
        n = len(x)
        if n < 10:
            continue
        den += float(x @ x)
        for L in range(min(lags, n - 1) + 1):
            num[L] += float(x[:n - L] @ x[L:])
        ti = t[log_id == i]
        dts.append(float(np.median(np.diff(ti))) if n > 1 else 0.0)
    if den <= 0:
        return 0.0, 1.0
    rho = num / den
    below = np.nonzero(rho < 1 / math.e)[0]
    L = int(below[0]) if len(below) else lags
    neg = np.nonzero(rho[1:] < 0)[0]
    cut = int(neg[0]) + 1 if len(neg) else lags
    tau = max(1.0, 1.0 + 2.0 * float(rho[1:cut].sum()))
    return max(L, 1) * (float(np.median(dts)) if dts else 0.0), tau


def folds(t: np.ndarray, log_id: np.ndarray, kind: np.ndarray, k: int, gap: float):
    """(test fold per row, list of k training masks): contiguous stretches per log and kind, training
    rows within `gap` s of the test stretch (same log and kind) removed."""
    f = np.zeros(len(t), int)
    groups = []
    for i in np.unique(log_id):
        for g in np.unique(kind):
            m = (log_id == i) & (kind == g)
            n = int(m.sum())
            f[m] = np.minimum((np.arange(n) * k) // max(n, 1), k - 1)
            groups.append(m)
    train = []
    for j in range(k):
        tr = f != j
        for m in groups:
            te = m & (f == j)
            if te.any() and gap > 0:
                lo, hi = t[te].min() - gap, t[te].max() + gap
                tr &= ~(m & (t >= lo) & (t <= hi))
        train.append(tr)
    return f, train


def corrected_t(d: np.ndarray, n_test: float, n_train: float, margin: float) -> tuple[float, float]:
    """One-sided corrected resampled t-test of H0: mean d <= margin (see module docstring)."""
    K = len(d)
    if K < 2:
        return 0.0, 1.0
    s2 = float(np.var(d, ddof=1))
    var = (1.0 / K + n_test / max(n_train, 1.0)) * s2
    diff = float(np.mean(d)) - margin
    if var <= 0:
        return (math.inf, 0.0) if diff > 0 else (-math.inf, 1.0)
    t = diff / math.sqrt(var)
    return t, float(stats.t.sf(t, K - 1))


def batch_test(e0: np.ndarray, e1: np.ndarray, group: np.ndarray, margin: float) -> dict:
    """One-sided test of H0: RMS(e0) - RMS(e1) <= margin on per-row held-out residuals (module
    docstring, "Test"): batch means of the linearised loss difference g = e0^2/(2 R0) - e1^2/(2 R1),
    batches of BATCH_TAU integrated autocorrelation times of g within each group (log and kind),
    the mean's variance stratified by group (module docstring)."""
    ok = np.isfinite(e0) & np.isfinite(e1)
    e0, e1, group = e0[ok], e1[ok], group[ok]
    n = len(e0)
    if n < 4:
        return {"t": 0.0, "p_value": 1.0, "batches": 0, "batch_rows": 0, "tau_rows": 1.0}
    R0, R1 = math.sqrt(float(e0 @ e0) / n), math.sqrt(float(e1 @ e1) / n)
    g = e0 ** 2 / (2 * max(R0, 1e-12)) - e1 ** 2 / (2 * max(R1, 1e-12))
    parts = [g[group == i] for i in np.unique(group)]
    var, df_den, nb, taus, lengths = 0.0, 0.0, 0, [], []
    for x in parts:  # each group its own batches; its mean's variance weighted by its share of rows
        tau = _tau_int(x)
        b = batch_rows(tau)
        means = batch_means([x], b)
        if len(means) < MIN_BATCHES:  # too few batches for a variance: MIN_BATCHES shorter ones
            b = max(1, len(x) // MIN_BATCHES)
            means = batch_means([x], b)
        taus.append(tau)
        if len(means) < 2:
            continue
        v = (len(x) / n) ** 2 * float(np.var(means, ddof=1)) / len(means)
        var += v
        df_den += v * v / (len(means) - 1)
        nb += len(means)
        lengths.append(b)
    if not lengths:
        return {"t": 0.0, "p_value": 1.0, "batches": nb, "batch_rows": 0, "tau_rows": max(taus)}
    se = math.sqrt(var)
    df = var * var / df_den if df_den > 0 else float(nb - 1)  # Welch-Satterthwaite
    diff = (R0 - R1) - margin
    t = diff / se if se > 0 else (math.inf if diff > 0 else -math.inf)
    return {"t": float(t), "p_value": float(stats.t.sf(t, df)), "batches": int(nb), "batch_rows": int(max(lengths)),
            "tau_rows": max(taus), "se": se, "df": float(df)}


def batch_rows(tau: float) -> int:
    """The batch length (rows) for an integrated autocorrelation time `tau`: BATCH_TAU times it."""
    return max(1, int(math.ceil(BATCH_TAU * tau)))


def batch_means(parts: list[np.ndarray], b: int) -> np.ndarray:
    """Means of consecutive batches of `b` rows within each part (a log and kind); a part shorter
    than a batch gives none."""
    kept = [x[: len(x) // b * b].reshape(-1, b).mean(axis=1) for x in parts if len(x) >= b]
    return np.concatenate(kept) if kept else np.empty(0)


def score(sse0: np.ndarray, sse1: np.ndarray, cnt: np.ndarray, n_train: float, margin: float = MARGIN,
          e0: np.ndarray | None = None, e1: np.ndarray | None = None, group: np.ndarray | None = None) -> dict:
    """Held-out comparison of one (candidate, kind) from per-fold SSE and counts; with the per-row
    held-out residuals `e0`, `e1` (and their `group`, log and kind) the p-value is the batch-means
    test's (`batch_test`), else the fold-level corrected t-test's (`corrected_t`)."""
    used = cnt > 0
    r0 = np.sqrt(sse0[used] / cnt[used])
    r1 = np.sqrt(sse1[used] / cnt[used])
    d = r0 - r1
    n = cnt.sum()
    t_f, p_f = corrected_t(d, float(np.mean(cnt[used])) if used.any() else 0.0, n_train, margin)
    bt = batch_test(e0, e1, group, margin) if e0 is not None else None
    red = 1.0 - math.sqrt(sse1.sum() / sse0.sum()) if sse0.sum() > 0 else 0.0
    rmse0 = math.sqrt(sse0.sum() / n) if n else 0.0
    rmse1 = math.sqrt(sse1.sum() / n) if n else math.nan
    return {"error_reduction": float(red), "p_value": bt["p_value"] if bt else p_f, "t": bt["t"] if bt else t_f,
            "batches": bt["batches"] if bt else 0, "batch_rows": bt["batch_rows"] if bt else 0,
            "t_folds": t_f, "p_folds": p_f, "folds_improved": int((d > 0).sum()),
            "folds": int(len(d)), "rms_removed": float(rmse0 - rmse1) if n else 0.0,
            "rmse_heldout": float(rmse1), "rmse_baseline": float(rmse0), "blocks": int(n),
            "fold_sse": [float(v) for v in sse1]}


def at_search_edge(eff: Effect, values: dict[str, float]) -> list[str]:
    """The effect's searched parameters (fitted `values` by name) that sit on the first or last
    point of their grid or at a bound, as reasons."""
    from .effect_fit import _default_grid

    why = []
    for p in eff.nonlinear_params:
        v = values.get(p.name)
        grid = [float(x) for x in (p.grid or _default_grid(p))]
        if v is None or len(grid) < 2:
            continue
        lo, hi = min(grid), max(grid)
        tol = 1e-6 * max(abs(hi - lo), 1e-12)
        if v <= lo + tol or v >= hi - tol or v <= p.bounds[0] or v >= p.bounds[1]:
            why.append(f"{p.name} = {v:.4g} sits at the edge of its search range [{lo:.4g}, {hi:.4g}]")
    return why


def profile_gate(grid: np.ndarray, sse: np.ndarray, sse_min: float, n: int, k: int, tau: float,
                 level: float = 0.95) -> dict:
    """The profile-likelihood confidence set of a searched parameter (module docstring): the grid
    points whose profile SSE lies within chi2_1(level) * s^2 * tau of the minimum, s^2 = SSE_min /
    (n - k), tau the residual's integrated autocorrelation time (n / tau effective rows). `spans`: the
    set reaches both ends of the grid, so the data do not locate the parameter."""
    s2 = sse_min / max(n - k, 1)
    inside = sse - sse_min <= float(stats.chi2.ppf(level, 1)) * s2 * max(tau, 1.0)
    if not inside.any():  # the fitted value lies between grid points, every point is outside
        inside = sse <= sse.min()
    return {"lo": float(grid[inside].min()), "hi": float(grid[inside].max()),
            "points": int(inside.sum()), "of": int(len(grid)), "spans": bool(inside[0] and inside[-1])}


def identifiability(fr, eff: Effect, tau: float, profiles: dict | None = None) -> list[str]:
    """Reasons the fitted effect is not identified (empty: identified); see module docstring.
    `profiles`: {searched parameter: `profile_gate` result}."""
    name = eff.name
    why = at_search_edge(eff, fr.effect_params[name])
    for pname, pr in (profiles or {}).items():
        if pr["spans"]:
            why.append(f"the 95 % profile-likelihood set of {pname} spans its whole search range "
                       f"[{pr['lo']:.4g}, {pr['hi']:.4g}] ({pr['points']} of {pr['of']} grid points): "
                       "the data do not locate it")
    covered = []
    # the linear parameters are fitted at the best of G searched grid points: their 95 % intervals
    # are widened to Bonferroni's over those G (z of 1 - 0.025 / G instead of 1.96), else the best
    # of 60 ripple orders clears zero on data without a ripple
    G = math.prod(pr["of"] for pr in (profiles or {}).values())
    widen = float(stats.norm.isf(0.025 / G) / stats.norm.isf(0.025))
    for p in eff.linear_params:
        key = f"{name}.{p.name}"
        v, h = fr.values.get(key), fr.ci95.get(key)
        if v is None or h is None or not math.isfinite(h):
            continue
        h *= math.sqrt(tau) * widen
        if abs(v) <= h:
            covered.append(f"{p.name} ({v:.3g} +- {h:.2g})")
    if covered and len(covered) == len(eff.linear_params):
        why.append(f"the 95 % intervals of all its linear parameters cover zero: {', '.join(covered)}")
    return why
