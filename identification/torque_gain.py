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


def _design(ws: list[Window], T_em_gain: float, joint: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the level form: eq. (3) columns of the window's direction, then -sign(omega) k T_em."""
    ncol = 7 if joint else 4
    X = np.zeros((len(ws), ncol))
    for i, w in enumerate(ws):
        c = 3 if (joint and w.direction < 0) else 0
        X[i, c:c + 3] = (1.0, abs(w.omega), abs(w.F))
        X[i, -1] = -w.direction * T_em_gain * w.T_em
    return X, np.array([w.T_fs for w in ws]), np.array([w.se for w in ws])


def _wls(X, y, se):
    """wls_random_effect on scaled columns; (beta, cov, dof)."""
    scale = np.maximum(np.abs(X).max(axis=0), 1e-12)
    beta_s, cov_s, _tau, _chi2, dof = wls_random_effect(X / scale, y, se)
    return beta_s / scale, cov_s / np.outer(scale, scale), dof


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
    X, y, se = _design(windows, T_em_gain, joint=True)
    if np.linalg.matrix_rank(X / np.maximum(np.abs(X).max(axis=0), 1e-12), tol=1e-8) < X.shape[1]:
        out["why"] = "not identifiable: the windows do not span speed, load and T_em (rank-deficient design)"
        return out
    beta, cov, dof = _wls(X, y, se)
    per_dir = {}
    for d, name in ((1, "pos"), (-1, "neg")):
        ws = [w for w in windows if w.direction == d]
        b, c, dd = _wls(*_design(ws, T_em_gain, joint=False))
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
    out.update({
        "value": g, "ci95": ci, "se": float(math.sqrt(max(cov[6, 6], 0.0))), "dof": int(dof),
        "determined": consistent, "n_windows": len(windows),
        "friction": {k: float(beta[i]) for i, k in enumerate(names)},
        "friction_ci95": {k: _ci(float(beta[i]), cov[i, i], dof) for i, k in enumerate(names)},
        "per_direction": per_dir,
        "consistency": {"difference": diff, "p": p, "consistent": consistent,
                        "rule": f"p >= {P_CONSISTENT} or |g_pos - g_neg| <= {G_EQUIVALENT}"},
        "significant": bool(ci[0] > 0.0 or ci[1] < 0.0)})
    if not consistent:
        out["why"] = (f"the speed directions disagree (g_pos {per_dir['pos']['value']:+.4f}, g_neg "
                      f"{per_dir['neg']['value']:+.4f}, p = {p:.2g}): the load-sign dependence is a friction "
                      "that depends on the load direction (4Q map), not (only) a torque gain")
    return out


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
