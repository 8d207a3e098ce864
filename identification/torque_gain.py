"""Motor torque-gain error against the load terms of eq. (3), from preload windows of both load signs.

The ECU reports T_em from the phase current with its nominal torque constant; the motor applies
(1 + g) T_em (`mechanics.T_em_gain` = 1 + g). The measured friction of eq. (1d) is then short by
g T_em, and in a steady window T_em = F_r / i_APA + T_f - (i_pi/i_APA) T_sen, so per speed direction

    T_fs,meas = k0 + kw |omega_rot| + kr |F_r| - g sign(omega_rot) T_em             (level, > 0)

The g T_em term carries F_r / i_APA with its sign: ANTISYMMETRIC in sign(F_r), while friction's
kr |F_r| is symmetric. With one load sign |F_r| = +-F_r and the two columns are the same (kr and g
are not separately identifiable: only kr - g/i_APA or kr + g/i_APA is); with both they separate.

What the separation rests on (reported as `rests_on`):
  1. preloads of both signs in each speed direction;
  2. a friction load term that is symmetric in sign(F_r) within each speed direction. A friction that
     depends on the direction of the load (a 4Q map) adds its own antisymmetric term; a torque gain
     makes the same g in both speed directions, a load-direction friction in general does not, so
     g is fitted per direction as well and the two are compared (`consistency`). A 4Q friction whose
     antisymmetric part is equal in both directions looks exactly like a gain: in the level form the
     gain term goes with sign(omega) sign(F_r), the direction of the power flow, so a ball screw whose
     efficiency differs between driving and back-driven operation (`quadrant_friction` with
     q1 = q3 != q2 = q4 and kr+ ~ kr-) is a gain to every constant-speed window. What tells them
     apart is a torque balance without sliding friction (the wheel held, the rotor at rest:
     T_sen against the applied torque), not another preload grid;
  2b. when the gain alone leaves the two directions inconsistent, a load-direction factor q on kr
     for F_r < 0, the same in both speed directions (a rack pressed into its yoke by one sign of the
     force: kr+- |F_r| (q if F_r < 0 else 1)), is searched (`Q_GRID`, then a parabola) jointly with g;
     with it the level form's antisymmetric terms are -g sign(omega) T_em (odd in omega) and the
     yoke's (q - 1) kr+- |F_r| [F_r < 0] (even), so the two separate. g is written only if the
     directions then agree; its interval is conditional on q (q's own uncertainty is not in it);
  3. steady windows (domega = 0), as for eq. (3) itself.

Statistics: the samples are the windows' means (the samples inside a window are correlated; the
window means of different windows are not, up to a window-level scatter), fitted by the same
random-effect WLS as eq. (3) (`linear_fit.wls_random_effect`: var_i = se_i^2 + tau^2, Paule-Mandel
tau, Birge-ratio floor), with Student-t intervals on the window degrees of freedom.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy import stats

from .linear_fit import wls_random_effect
from .segments import Window

#: N  a window's load counts as signed beyond this (the preload-id at 0 N holds |F_r| within ~20 N)
F_SIGN = 100.0
#: windows of each load sign per speed direction needed for g
MIN_PER_SIGN = 2
#: two-sided level below which the per-direction g differ significantly
P_CONSISTENT = 0.01
#: a per-direction difference below this is immaterial whatever its p: 0.5 % of T_em at the 3000 N
#: preload is 6 mNm, half the estimator's sigma_T model-error budget (12 mNm)
G_EQUIVALENT = 0.005
#: load-direction factors searched when the gain alone leaves the speed directions inconsistent
Q_GRID = np.exp(np.linspace(np.log(0.25), np.log(4.0), 81))


def _design(ws: list[Window], T_em_gain: float, joint: bool, q: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the level form: eq. (3) columns of the window's direction (the load column scaled by
    the load-direction factor `q` where F_r < 0), then -sign(omega) k T_em."""
    ncol = 7 if joint else 4
    X = np.zeros((len(ws), ncol))
    for i, w in enumerate(ws):
        c = 3 if (joint and w.direction < 0) else 0
        X[i, c:c + 3] = (1.0, abs(w.omega), abs(w.F) * (q if w.F < 0 else 1.0))
        X[i, -1] = -w.direction * T_em_gain * w.T_em
    return X, np.array([w.T_fs for w in ws]), np.array([w.se for w in ws])


def _wls(X, y, se):
    """wls_random_effect on scaled columns; (beta, cov, dof)."""
    scale = np.maximum(np.abs(X).max(axis=0), 1e-12)
    beta_s, cov_s, _tau, _chi2, dof = wls_random_effect(X / scale, y, se)
    return beta_s / scale, cov_s / np.outer(scale, scale), dof


def _weighted_sse(windows: list[Window], T_em_gain: float, q: float) -> float:
    """Sum of (residual / se)^2 of the joint fit with the load-direction factor q (tau = 0 weights:
    the random-effect tau adapts to the misfit and would flatten the comparison between q)."""
    X, y, se = _design(windows, T_em_gain, True, q)
    beta, _, _ = _wls(X, y, se)
    r = (y - X @ beta) / np.where(se > 0, se, np.nanmedian(se[se > 0]) if np.any(se > 0) else 1.0)
    return float(r @ r)


def _yoke_q(windows: list[Window], T_em_gain: float) -> float:
    """The load-direction factor q (module docstring, 2b) that fits the windows best jointly with g:
    a grid over Q_GRID and a parabola through the best point and its neighbours."""
    sse = np.array([_weighted_sse(windows, T_em_gain, q) for q in Q_GRID])
    i = int(np.argmin(sse))
    if 0 < i < len(Q_GRID) - 1:
        x, y = np.log(Q_GRID[i - 1:i + 2]), sse[i - 1:i + 2]
        den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
        a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / den
        b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / den
        if a > 0:
            return float(np.exp(-b / (2 * a)))
    return float(Q_GRID[i])


def _ci(v: float, var: float, dof: int) -> list[float]:
    h = float(stats.t.ppf(0.975, dof) * math.sqrt(max(var, 0.0))) if dof > 0 else float("nan")
    return [v - h, v + h]


def load_signs(windows: list[Window]) -> dict[str, dict[str, int]]:
    """Windows per speed direction with F_r < -F_SIGN ("neg") and > F_SIGN ("pos")."""
    out = {}
    for d, name in ((1, "pos"), (-1, "neg")):
        ws = [w for w in windows if w.direction == d]
        out[name] = {"F_neg": sum(w.F < -F_SIGN for w in ws), "F_pos": sum(w.F > F_SIGN for w in ws)}
    return out


def fit_torque_gain(windows: list[Window], T_em_gain: float = 1.0) -> dict:
    """g (relative to `T_em_gain`, the gain the windows were measured with) jointly with k0±, kw±, kr±,
    per direction for the consistency check. Returns the `torque_gain_error` JSON entry; `value` is
    None when g is not identifiable on these windows (`why` says which condition failed)."""
    signs = load_signs(windows)
    rests_on = [f"preloads of both signs in each speed direction (|F_r| > {F_SIGN:g} N): "
                + ", ".join(f"omega {d}: {c['F_neg']} windows F_r < 0, {c['F_pos']} F_r > 0" for d, c in signs.items()),
                "friction's load term symmetric in sign(F_r) within each speed direction (kr+- |F_r|); "
                "checked by the two speed directions giving the same g (`consistency`); a friction that "
                "follows the power flow (driving vs back-driven efficiency, equal in both speed "
                "directions) would pass as a gain",
                "steady windows: T_em = F_r/i_APA + T_f there, so g T_em is antisymmetric in sign(F_r)"]
    out = {"value": None, "ci95": None, "determined": False, "rests_on": rests_on,
           "method": "joint WLS over the window means (var = se^2 + tau^2, Paule-Mandel), Student t",
           "T_em_gain_measured_with": T_em_gain}
    short = [d for d, c in signs.items() if min(c["F_neg"], c["F_pos"]) < MIN_PER_SIGN]
    if short:
        out["why"] = (f"not identifiable: speed direction(s) {', '.join(short)} lack windows of both load signs "
                      f"(need >= {MIN_PER_SIGN} with F_r < -{F_SIGN:g} N and > {F_SIGN:g} N); with one "
                      "load sign a torque-gain error scales like kr (run preload-id with negative preloads)")
        return out
    if any(not math.isfinite(w.T_em) for w in windows):
        out["why"] = "not identifiable: windows without T_em"
        return out
    res = _fit_at(windows, T_em_gain, 1.0)
    if res["rank_deficient"]:
        out["why"] = "not identifiable: the windows do not span speed, load and T_em (rank-deficient design)"
        return out
    if not res["consistency"]["consistent"]:
        q = _yoke_q(windows, T_em_gain)
        yoke = _fit_at(windows, T_em_gain, q)
        if not yoke["rank_deficient"] and yoke["consistency"]["consistent"]:
            yoke["load_direction_factor"] = q
            yoke["gain_only"] = {k: res[k] for k in ("value", "ci95", "per_direction", "consistency")}
            res = yoke
    out.update({k: v for k, v in res.items() if k != "rank_deficient"})
    pd = res["per_direction"]
    if not res["consistency"]["consistent"]:
        out["why"] = (f"the speed directions disagree (g_pos {pd['pos']['value']:+.4f}, g_neg "
                      f"{pd['neg']['value']:+.4f}, p = {res['consistency']['p']:.2g}), also with a load-direction "
                      "factor on kr for F_r < 0: the load-sign dependence is a friction that depends on the load "
                      "direction (4Q map), not (only) a torque gain")
    elif "load_direction_factor" in res:
        out["rests_on"] = rests_on + [
            f"with the gain alone the speed directions disagreed (p = {res['gain_only']['consistency']['p']:.2g}); "
            f"a load-direction factor q = {res['load_direction_factor']:.3g} on kr for F_r < 0, the same in both "
            "speed directions (a rack pressed into its yoke by one sign of the force), makes them agree"]
    return out


def _fit_at(windows: list[Window], T_em_gain: float, q: float) -> dict:
    """The joint fit and the per-direction consistency check with the load-direction factor q."""
    X, y, se = _design(windows, T_em_gain, True, q)
    if np.linalg.matrix_rank(X / np.maximum(np.abs(X).max(axis=0), 1e-12), tol=1e-8) < X.shape[1]:
        return {"rank_deficient": True}
    beta, cov, dof = _wls(X, y, se)
    per_dir = {}
    for d, name in ((1, "pos"), (-1, "neg")):
        ws = [w for w in windows if w.direction == d]
        b, c, dd = _wls(*_design(ws, T_em_gain, False, q))
        per_dir[name] = {"value": float(b[3]), "se": float(math.sqrt(max(c[3, 3], 0.0))), "dof": int(dd),
                         "ci95": _ci(float(b[3]), c[3, 3], dd)}
    diff = per_dir["pos"]["value"] - per_dir["neg"]["value"]
    sd = math.hypot(per_dir["pos"]["se"], per_dir["neg"]["se"])
    dof_min = min(per_dir["pos"]["dof"], per_dir["neg"]["dof"])
    p = float(2.0 * stats.t.sf(abs(diff) / sd, dof_min)) if sd > 0 and dof_min > 0 else float("nan")
    consistent = bool(abs(diff) <= G_EQUIVALENT or (math.isfinite(p) and p >= P_CONSISTENT))
    g = float(beta[6])
    ci = _ci(g, cov[6, 6], dof)
    names = ("k0_pos", "kw_pos", "kr_pos", "k0_neg", "kw_neg", "kr_neg")
    return {"rank_deficient": False, "value": g, "ci95": ci, "se": float(math.sqrt(max(cov[6, 6], 0.0))),
            "dof": int(dof), "determined": consistent, "n_windows": len(windows),
            "friction": {k: float(beta[i]) for i, k in enumerate(names)},
            "friction_ci95": {k: _ci(float(beta[i]), cov[i, i], dof) for i, k in enumerate(names)},
            "per_direction": per_dir,
            "consistency": {"difference": diff, "p": p, "consistent": consistent,
                            "rule": f"p >= {P_CONSISTENT} or |g_pos - g_neg| <= {G_EQUIVALENT}"},
            "significant": bool(ci[0] > 0.0 or ci[1] < 0.0)}


def corrected(windows: list[Window], g: float, T_em_gain: float) -> list[Window]:
    """Windows as measured with the gain (1 + g) T_em_gain: T_f + g T_em_gain T_em (eq. 1d)."""
    return [replace(w, T_f=w.T_f + g * T_em_gain * w.T_em) for w in windows]


def text_lines(tg: dict) -> list[str]:
    """The text of a `fit_torque_gain` result (what `fit friction` prints)."""
    if tg["value"] is None:
        return [f"torque-gain error: {tg['why']}"]
    lo, hi = tg["ci95"]
    pd = tg["per_direction"]
    lines = [f"torque-gain error g = {100 * tg['value']:+.3f} %, 95 % CI [{100 * lo:+.3f}, {100 * hi:+.3f}] % "
             f"(omega+ {100 * pd['pos']['value']:+.3f} %, omega- {100 * pd['neg']['value']:+.3f} %, "
             f"p = {tg['consistency']['p']:.2g}); kr_pos {tg['friction']['kr_pos']:.4e}, "
             f"kr_neg {tg['friction']['kr_neg']:.4e} Nm/N with it"]
    if tg.get("written"):
        lines.append(f"  written: mechanics.T_em_gain = {tg['T_em_gain']:.5f}; map and eq. (3) corrected for it")
    else:
        lines.append("  not written: " + (tg.get("why") or ("CI covers 0" if not tg["significant"]
                                                            else "--no-torque-gain")))
    return lines + [f"  rests on: {r}" for r in tg["rests_on"]]
