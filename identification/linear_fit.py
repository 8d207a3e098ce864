"""Linear approximation of the 2Q static friction map, paper eq. (3) and Table 2:

    T_fs(omega_rot, F_r) = k0_pos + kw_pos |omega_rot| + kr_pos |F_r|    for omega_rot >= 0
                           k0_neg + kw_neg |omega_rot| + kr_neg |F_r|    for omega_rot <  0

fitted by weighted least squares to the measuring windows (one row per window), separately per
speed direction (the directions share no parameter).

Error model. A window mean `T_fs_i` scatters about the map for two reasons: (a) sample noise
inside the window, whose standard error `se_i` is estimated by batch means (the torque and speed
noise is low-pass filtered by the ECU, so `spread/sqrt(count)` would be too optimistic), and (b) a
window-level error that does not shrink with window length: repetitions of the same grid point
differ (slowly drifting noise, the bristle state at window start, the residual of the drive's
speed loop). (b) is what dominates when windows repeat, so per-window spreads alone would give
intervals that are far too narrow. The variance of window i is modelled as

    var_i = se_i^2 + tau^2,

with the between-window variance `tau^2` estimated from the residual scatter (Paule-Mandel: the
value that makes the weighted residual chi-square equal its degrees of freedom, 0 when the within-
window errors already explain the scatter). Weights are 1/var_i; the covariance is the WLS
covariance scaled by the residual reduced chi-square when that exceeds 1 (the Birge ratio rule of
CODATA/PDG averages: the residual scatter, not an assumed noise level, sets the interval width, but a
scatter that happens to come out below the sampling error does not shrink it); the 95 % intervals
use Student's t with n - 3 degrees of freedom. On 40 seeds of the simulated preload-id grid this
gives 97.5-100 % coverage per parameter (without the floor: 92.5-97.5 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.optimize import brentq

from epsrig.errors import EpsrigError

from .segments import Window

PARAM_NAMES = ("k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg")
UNITS = {"k0": "Nm", "kw": "Nms/rad", "kr": "Nm/N"}
MIN_PER_DIRECTION = 4  # 3 parameters + at least one degree of freedom for the error scale


@dataclass
class DirectionFit:
    direction: str             # "pos" or "neg"
    beta: np.ndarray           # k0, kw, kr
    cov: np.ndarray            # 3x3
    ci95: np.ndarray           # 3x2 [lo, hi]
    n: int                     # windows
    dof: int
    tau: float                 # Nm  between-window standard deviation
    chi2_red: float            # weighted residual chi-square / dof (1 when tau > 0)
    rmse: float                # Nm  window-level residual RMS (unweighted)
    r2: float
    max_abs: float             # Nm
    residuals: np.ndarray      # Nm per window
    X: np.ndarray              # design matrix (1, |omega|, |F|)
    y: np.ndarray              # T_fs per window
    rank_ok: bool = True


@dataclass
class LinearFit:
    pos: DirectionFit
    neg: DirectionFit
    notes: list[str] = field(default_factory=list)

    @property
    def params(self) -> dict[str, float]:
        return {"k0_pos": float(self.pos.beta[0]), "k0_neg": float(self.neg.beta[0]),
                "kw_pos": float(self.pos.beta[1]), "kw_neg": float(self.neg.beta[1]),
                "kr_pos": float(self.pos.beta[2]), "kr_neg": float(self.neg.beta[2])}

    @property
    def ci95(self) -> dict[str, list[float]]:
        out = {}
        for d in (self.pos, self.neg):
            for j, k in enumerate(("k0", "kw", "kr")):
                out[f"{k}_{d.direction}"] = [float(d.ci95[j, 0]), float(d.ci95[j, 1])]
        return {k: out[k] for k in PARAM_NAMES}

    @property
    def se(self) -> dict[str, float]:
        out = {}
        for d in (self.pos, self.neg):
            for j, k in enumerate(("k0", "kw", "kr")):
                out[f"{k}_{d.direction}"] = float(math.sqrt(max(d.cov[j, j], 0.0)))
        return {k: out[k] for k in PARAM_NAMES}

    @property
    def rmse(self) -> float:
        r = np.concatenate([self.pos.residuals, self.neg.residuals])
        return float(np.sqrt(np.mean(r * r)))

    def metrics(self) -> dict:
        y = np.concatenate([self.pos.y, self.neg.y])
        return {
            "rmse": self.rmse,
            "rmse_rel_range": self.rmse / float(np.ptp(y)) if np.ptp(y) > 0 else float("nan"),
            "n_windows": self.pos.n + self.neg.n,
            **{f"{d.direction}_{k}": getattr(d, k) for d in (self.pos, self.neg)
               for k in ("n", "dof", "tau", "chi2_red", "rmse", "r2", "max_abs")},
        }

    def predict(self, omega, F) -> np.ndarray:
        """Static level T_fs (positive magnitude) of eq. (3) at signed speed `omega`, load `F`."""
        omega, F = np.asarray(omega, float), np.asarray(F, float)
        p = self.params
        pos = p["k0_pos"] + p["kw_pos"] * np.abs(omega) + p["kr_pos"] * np.abs(F)
        neg = p["k0_neg"] + p["kw_neg"] * np.abs(omega) + p["kr_neg"] * np.abs(F)
        return np.where(omega >= 0, pos, neg)


def wls_random_effect(X: np.ndarray, y: np.ndarray, se: np.ndarray):
    """WLS with var_i = se_i^2 + tau^2, tau^2 by Paule-Mandel; returns beta, cov, tau, chi2_red, dof."""
    n, p = X.shape
    dof = n - p
    se2 = np.where(np.isfinite(se) & (se > 0), se, np.nanmedian(se[se > 0]) if np.any(se > 0) else 1e-6)
    se2 = se2**2

    def solve(tau2):
        w = 1.0 / (se2 + tau2)
        sw = np.sqrt(w)
        beta, *_ = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)
        r = y - X @ beta
        return beta, w, float(np.sum(w * r * r))

    beta, w, q = solve(0.0)
    tau2 = 0.0
    if dof > 0 and q > dof:
        hi = max(float(np.var(y - X @ beta)) * 10.0, 1e-30)
        while solve(hi)[2] > dof:
            hi *= 10.0
        tau2 = brentq(lambda t2: solve(t2)[2] - dof, 0.0, hi, xtol=1e-30, rtol=1e-10)
        beta, w, q = solve(tau2)
    chi2_red = q / dof if dof > 0 else float("nan")
    xtwx = X.T @ (X * w[:, None])
    # Birge-ratio rule: scale by the residual scatter when it exceeds what the weights predict, never
    # shrink below the within-window sampling error when it happens to be smaller
    cov = np.linalg.pinv(xtwx) * (max(chi2_red, 1.0) if dof > 0 else float("nan"))
    return beta, cov, math.sqrt(tau2), chi2_red, dof


def cluster_levels(values, abs_tol: float, rel_tol: float) -> np.ndarray:
    """Centres of 1-D clusters: sorted values split where a gap exceeds abs_tol + rel_tol * value."""
    v = np.sort(np.asarray(values, float))
    if v.size == 0:
        return v
    groups, cur = [], [v[0]]
    for a in v[1:]:
        if a - cur[-1] > abs_tol + rel_tol * abs(cur[-1]):
            groups.append(cur)
            cur = [a]
        else:
            cur.append(a)
    groups.append(cur)
    return np.array([float(np.mean(g)) for g in groups])


def fit_direction(ws: list[Window], direction: str) -> DirectionFit:
    X = np.array([[1.0, abs(w.omega), abs(w.F)] for w in ws])
    y = np.array([w.T_fs for w in ws])
    se = np.array([w.se for w in ws])
    # scale the columns so that the normal equations are well conditioned (|F| ~ 1e3, |omega| ~ 10)
    scale = np.maximum(np.abs(X).max(axis=0), 1e-12)
    Xs = X / scale
    rank = np.linalg.matrix_rank(Xs, tol=1e-8)
    beta_s, cov_s, tau, chi2_red, dof = wls_random_effect(Xs, y, se)
    beta = beta_s / scale
    cov = cov_s / np.outer(scale, scale)
    q = stats.t.ppf(0.975, dof) if dof > 0 else float("nan")
    half = q * np.sqrt(np.maximum(np.diag(cov), 0.0))
    r = y - X @ beta
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return DirectionFit(direction=direction, beta=beta, cov=cov,
                        ci95=np.column_stack([beta - half, beta + half]), n=len(ws), dof=dof, tau=tau,
                        chi2_red=chi2_red, rmse=float(np.sqrt(np.mean(r * r))),
                        r2=1.0 - float(np.sum(r * r)) / ss_tot if ss_tot > 0 else float("nan"),
                        max_abs=float(np.max(np.abs(r))), residuals=r, X=X, y=y, rank_ok=rank == 3)


#: windows whose |omega_rot| differ by less than this are at one speed level (cluster_levels)
SPEED_LEVEL_ABS, SPEED_LEVEL_REL = 0.2, 0.1   # rad/s, fraction


def fit_linear(windows: list[Window], min_per_direction: int = MIN_PER_DIRECTION) -> LinearFit:
    """Fit eq. (3) to measuring windows. EpsrigError when a direction has too few windows."""
    pos = [w for w in windows if w.direction > 0]
    neg = [w for w in windows if w.direction < 0]
    for name, ws in (("omega_rot >= 0", pos), ("omega_rot < 0", neg)):
        if len(ws) < min_per_direction:
            raise EpsrigError(f"too few measuring windows for eq. (3): {len(ws)} with {name} "
                              f"(need >= {min_per_direction}; found {len(pos)} positive, "
                              f"{len(neg)} negative)")
    for name, ws in (("omega_rot >= 0", pos), ("omega_rot < 0", neg)):
        # one speed level: the constant k0 and kw |omega| are the same column, and a minimum-norm or
        # noise-driven split of the two (k0 = 3 Nm, kw < 0) is worse than no fit
        lv = cluster_levels([abs(w.omega) for w in ws], SPEED_LEVEL_ABS, SPEED_LEVEL_REL)
        if len(lv) < 2:
            raise EpsrigError(f"eq. (3) needs windows at two speeds at least per direction: the {len(ws)} "
                              f"with {name} are all near {lv[0]:.3g} rad/s (k0 and kw cannot be separated)")
    fit = LinearFit(fit_direction(pos, "pos"), fit_direction(neg, "neg"))
    for d in (fit.pos, fit.neg):
        if not d.rank_ok:
            fit.notes.append(f"direction {d.direction}: windows do not span speed and load (rank-deficient "
                             "design): kw/kr not identifiable, minimum-norm solution")
    return fit
