"""Plant frequency response from `freq-response` logs (paper Fig. 5-6) and a fit of J_1m.

Measured responses (Welch averaging, Hann windows, 50 % overlap):
- `H1 = S_uy / S_uu` with coherence `gamma^2 = |S_uy|^2 / (S_uu S_yy)` for the plant T_em -> omega_rot
  (the EPS motor torque is the excitation of the procedure).
- The 1-mass dynamics of eq. (1d): the net torque u = T_1m - F_r / i_APA (eq. 1a) against omega_rot.
  u is not an independent input (the linear motor closes a spring-damper loop around the rack, so
  F_r depends on the motion and its noise): the response is estimated through the excitation r =
  T_em as an instrument, H_u->omega = S_r,omega / S_r,u, which is unbiased under feedback.

J_1m fit: eq. (1d) with the friction linearised to a first-harmonic (describing-function) term
gives 1/H_u->omega(j w) = b + j (J_1m w - k / w): an equivalent viscous term b (Coulomb friction
in sliding acts in phase with the speed) and an equivalent stiffness k (presliding bristles, eq. 2).
That is linear in (b, J_1m, k): real part gives b, imaginary part J_1m and k, by least squares over
the bins with coherence above a threshold, weighted by coherence / (1 - coherence) (the inverse of the
relative variance of an H1 estimate), with a 95 % interval from the residual scatter.

What the interval covers. The residual scatter is the noise of the coherent bins: it says nothing of
a model error. Two parts of a model error can be told from one log, one cannot:
- J_1m fitted on the lower and on the upper half of the used bins (`J_bands`): where the 1-mass
  model holds both estimate the same J; a column or belt resonance makes J depend on frequency, and
  half their difference is the model-error half-width `hJ_model`. `ci95_J_total` is the noise
  interval widened by it (half-widths added in quadrature).
- An error that is the same in every band (a gain error of the logged T_em, a window bias of the
  spectra) shifts both halves alike and is in no interval from the log: on a simulated linear
  1-mass plant the fit is 1.3 % low with a noise interval of +-0.02 % and bands that agree. The
  CLI says so with every J_1m it prints.

Refusals (statistics of the fit; `analyse` raises EpsrigError, `epsrig fit frf` names the log):
- fewer than MIN_BINS coherent bins: J_1m and k come from the imaginary parts (two parameters) and
  the outlier clip scales by the MAD of the residuals; with 8 bins the residual keeps >= 6 degrees
  of freedom (Student t_0.975 <= 2.45, against 4.30 with 2 left at the former minimum of 4) and the
  MAD rests on 8 residuals instead of 4 (a scale from 4 points cannot single out an outlier).
- a 95 % interval of J_1m wider than +-J_CI_REL_MAX of the estimate: the residual scatter says the
  coherent bins do not follow the 1-mass model, so the estimate cannot be trusted. This, not the
  bin count, is what tells a too-short sweep on the full simulated rig: 0-8 Hz in 10 s (18 bins) or
  15 s (28 bins) give J_1m = 2.7e-4 kg m^2 (2x the plant's 1.32e-4) with +-18..21 %, because the
  bins above ~5.5 Hz that deviate from the 1-mass response (dropped as outliers from a 20 s or
  40 s sweep: J_1m 1.29e-4 +-0.6 %, 1.35e-4 +-2.3 %) pull the weighted fit so far that none of them
  exceeds the clip; a 10 s sweep on the bare plant (17 bins) is accurate (1.24e-4, +-2.7 %).
  The limit of 10 % lies between the accepted (<= 2.7 %) and the wrong (>= 18 %) fits.

Models compared (Fig. 5):
- 1-mass (fully condensed, the paper's "1ms"): all masses on the motor side, J_c = J_1m +
  (i_pi / i_APA)^2 J_sw, linear-motor spring-damper k_lm, d_lm on the rack (fitted from F_r against
  x_r and the rack speed), friction equivalent b:  omega / T_em = s / (J_c s^2 + (b + d_lm/i^2) s + k_lm/i^2).
- 2-mass (the paper's "2ms", Fig. 2 lower left): the column J_sw on the torsion bar (c_sen, b_sen)
  and the 1-mass rack side, wheel free. J_sw, c_sen and b_sen are fitted in the time domain from the
  logged steering-wheel angle and speed and T_sen (`T_sen = c_sen (delta_sw - phi_rot i_pi/i_APA) +
  b_sen (omega_sw - omega_rot i_pi/i_APA)`, `J_sw domega_sw/dt = -T_sen`), when those are logged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.signal import coherence, csd, welch

from epsrig.errors import EpsrigError
from epsrig.signals import T_1m
from estimator.params import Mechanics

from .segments import domega_dt

FRF_REQUIRED = ("T_em", "T_sen", "omega_rot", "F_r")
FRF_OPTIONAL = ("x_r", "phi_rot", "delta_sw", "omega_sw")
#: fewest coherent bins for the J_1m fit (see the module docstring: degrees of freedom, MAD clip)
MIN_BINS = 8
#: largest relative half-width of the 95 % interval of J_1m that is reported (module docstring)
J_CI_REL_MAX = 0.10


@dataclass
class FrfResult:
    f: np.ndarray                   # Hz
    H_plant: np.ndarray             # T_em -> omega_rot, rad/s/Nm
    coh_plant: np.ndarray
    H_1m: np.ndarray                # net torque -> omega_rot (instrumented)
    coh_1m: np.ndarray
    used: np.ndarray                # bins used in the J fit
    J_1m: float                     # kg m^2
    ci95_J: list[float]
    b_eq: float                     # Nms/rad
    k_eq: float                     # Nm/rad
    k_lm: float                     # N/m   linear-motor spring (fitted)
    d_lm: float                     # Ns/m  linear-motor damper (fitted)
    column: dict | None             # J_sw, c_sen, b_sen when the column signals are logged
    models: dict[str, np.ndarray] = field(default_factory=dict)  # name -> T_em -> omega_rot response
    fit_rmse: float = float("nan")  # relative residual of the 1/H fit
    notes: list[str] = field(default_factory=list)
    J_bands: tuple[float, float] = (float("nan"), float("nan"))  # kg m^2  lower / upper half of the bins
    ci95_J_total: list[float] = field(default_factory=list)      # noise and the band difference

    @property
    def hJ_model(self) -> float:
        """Half the difference of the band estimates (0 when the bands are too few to fit)."""
        d = abs(self.J_bands[1] - self.J_bands[0]) / 2
        return float(d) if np.isfinite(d) else 0.0

    def model_error(self, name: str) -> float:
        """Median relative magnitude error of a model against H_plant over the coherent bins."""
        H = self.models[name]
        u = self.used
        return float(np.median(np.abs(np.abs(H[u]) - np.abs(self.H_plant[u])) / np.abs(self.H_plant[u])))


def h1(u: np.ndarray, y: np.ndarray, fs: float, nperseg: int):
    """H1 estimate S_uy / S_uu and coherence of y against u."""
    f, Suu = welch(u, fs=fs, nperseg=nperseg)
    _, Suy = csd(u, y, fs=fs, nperseg=nperseg)
    _, coh = coherence(u, y, fs=fs, nperseg=nperseg)
    return f, Suy / np.where(Suu > 0, Suu, np.inf), coh


def fit_inverse_1m(f, H, weight, clip: float = 4.0):
    """LS fit of 1/H = b + j (J w - k / w); returns (b, J, k, cov of (J, k), relative rmse, dof, keep).

    Bins whose residual exceeds `clip` robust standard deviations (1.4826 MAD) are dropped and the
    fit repeated until none is (at low frequency and small amplitude the response is dominated by
    stick-slip friction: a coherent but not linear response)."""
    w = 2 * np.pi * f
    Z = 1.0 / H
    keep = np.ones(len(f), bool)
    for _ in range(10):
        sw = np.sqrt(weight[keep])
        A = np.column_stack([w[keep], -1.0 / w[keep]]) * sw[:, None]
        y = Z.imag[keep] * sw
        beta, *_ = np.linalg.lstsq(A, y, rcond=None)
        r_all = (Z.imag - (beta[0] * w - beta[1] / w)) * np.sqrt(weight)
        mad = 1.4826 * float(np.median(np.abs(r_all[keep] - np.median(r_all[keep]))))
        new = keep & (np.abs(r_all) <= clip * mad) if mad > 0 else keep
        if new.sum() < 4 or np.array_equal(new, keep):
            break
        keep = new
    sw = np.sqrt(weight[keep])
    r = Z.imag[keep] * sw - np.column_stack([w[keep], -1.0 / w[keep]]) @ beta * sw
    A = np.column_stack([w[keep], -1.0 / w[keep]]) * sw[:, None]
    dof = max(int(keep.sum()) - 2, 1)
    s2 = float(r @ r) / dof
    cov = np.linalg.pinv(A.T @ A) * s2
    b = float(np.sum(weight[keep] * Z.real[keep]) / np.sum(weight[keep]))
    rel = float(np.sqrt(np.mean((r / sw) ** 2)) / np.sqrt(np.mean(np.abs(Z[keep]) ** 2)))
    return b, float(beta[0]), float(beta[1]), cov, rel, dof, keep


def _lm_spring(sig, mech: Mechanics):
    """Linear-motor spring-damper on the rack: F_r = k x_r + d v_r + F0 by least squares."""
    if "x_r" not in sig:
        return float("nan"), float("nan")
    x = sig["x_r"]
    v = sig["omega_rot"] / mech.i_APA
    A = np.column_stack([x, v, np.ones_like(x)])
    beta, *_ = np.linalg.lstsq(A, sig["F_r"], rcond=None)
    return float(beta[0]), float(beta[1])


def _column(sig, mech: Mechanics):
    """J_sw, c_sen, b_sen from the steering-wheel signals (wheel free), or None."""
    if not all(k in sig for k in ("delta_sw", "omega_sw", "phi_rot")):
        return None
    r = mech.i_pi / mech.i_APA
    tw = sig["delta_sw"] - sig["phi_rot"] * r
    dw = sig["omega_sw"] - sig["omega_rot"] * r
    A = np.column_stack([tw - tw.mean(), dw - dw.mean()])
    (c, b), *_ = np.linalg.lstsq(A, sig["T_sen"] - sig["T_sen"].mean(), rcond=None)
    acc = domega_dt(sig["t"], sig["omega_sw"], 0.01)
    J = float(-np.dot(acc, sig["T_sen"] - sig["T_sen"].mean()) / max(np.dot(acc, acc), 1e-30))
    if not (c > 0 and J > 0):
        return None
    return {"J_sw": J, "c_sen": float(c), "b_sen": float(max(b, 0.0))}


def _band_estimates(f, H, coh, used) -> tuple[float, float]:
    """J_1m from the lower and the upper half of the used bins, fitted as the whole (same weights)."""
    idx = np.flatnonzero(used)
    if len(idx) < 2 * 4:
        return float("nan"), float("nan")
    c = np.clip(coh[idx], 0, 0.999)
    wgt = c / (1 - c)
    half = len(idx) // 2
    out = []
    for part in (slice(0, half), slice(half, None)):
        out.append(fit_inverse_1m(f[idx][part], H[idx][part], wgt[part])[1])
    return float(out[0]), float(out[1])


def model_1mass(f, J_c, b, k_lm, d_lm, mech: Mechanics):
    s = 2j * np.pi * f
    i2 = mech.i_APA**2
    return s / (J_c * s**2 + (b + d_lm / i2) * s + k_lm / i2)


def model_2mass(f, J_1m, b, k_lm, d_lm, col: dict, mech: Mechanics):
    """T_em -> omega_rot of the 2-mass model: column J_sw on the torsion bar, rack side 1-mass."""
    s = 2j * np.pi * f
    r = mech.i_pi / mech.i_APA
    i2 = mech.i_APA**2
    Zs = col["c_sen"] + col["b_sen"] * s       # torsion bar impedance (torque per angle difference)
    Zc = col["J_sw"] * s**2                     # column inertia
    # column: J_sw s^2 d = -Zs (d - r phi)  ->  d = Zs r phi / (Zc + Zs)
    # T_sen = Zs (d - r phi) = -Zs Zc r phi / (Zc + Zs)
    T_sen_per_phi = -Zs * Zc * r / (Zc + Zs)
    rack = J_1m * s**2 + (b + d_lm / i2) * s + k_lm / i2
    phi_per_T = 1.0 / (rack - r * T_sen_per_phi)
    return s * phi_per_T


def analyse(sig: dict[str, np.ndarray], mech: Mechanics, t_range=None, nperseg: int | None = None,
            coh_min: float = 0.9, f_band=(0.3, 8.0), col_params: dict | None = None,
            ci_rel_max: float = J_CI_REL_MAX) -> FrfResult:
    """Frequency response, J_1m fit and model responses from a freq-response record; refuses (EpsrigError)
    with fewer than MIN_BINS coherent bins or a 95 % interval of J_1m wider than +-ci_rel_max."""
    for k in FRF_REQUIRED:
        if k not in sig:
            raise EpsrigError(f"signal '{k}' missing (frequency response needs {', '.join(FRF_REQUIRED)})")
    t = sig["t"]
    fs = 1.0 / float(np.median(np.diff(t)))
    if t_range is not None:
        m = (t >= t_range[0]) & (t <= t_range[1])
        sig = {k: v[m] for k, v in sig.items()}
    n = len(sig["t"])
    if nperseg is None:
        nperseg = int(min(n // 4, 8 * fs))
    if nperseg < 256:
        raise EpsrigError(f"frequency-response record too short: {n} samples (need >= 1024)")
    r_ex = sig["T_em"] - np.mean(sig["T_em"])
    om = sig["omega_rot"] - np.mean(sig["omega_rot"])
    u = T_1m(mech.T_em_gain * sig["T_em"], sig["T_sen"], mech.i_pi, mech.i_APA) - sig["F_r"] / mech.i_APA
    u = u - u.mean()
    f, Hp, cp = h1(r_ex, om, fs, nperseg)
    _, Hru, cru = h1(r_ex, u, fs, nperseg)
    H1m = Hp / np.where(np.abs(Hru) > 0, Hru, np.inf)
    coh = np.minimum(cp, cru)
    used = (f >= f_band[0]) & (f <= f_band[1]) & (coh >= coh_min) & np.isfinite(H1m) & (np.abs(H1m) > 0)
    if used.sum() < MIN_BINS:
        raise EpsrigError(f"only {int(used.sum())} frequency bins with coherence >= {coh_min} in "
                          f"{f_band[0]}-{f_band[1]} Hz (need >= {MIN_BINS}): not a freq-response log, "
                          f"or the sweep is too short (record a longer T_sweep)")
    wgt = np.clip(coh[used], 0, 0.999) / (1 - np.clip(coh[used], 0, 0.999))
    b, J, k, cov, rel, dof, keep = fit_inverse_1m(f[used], H1m[used], wgt)
    n_out = int((~keep).sum())
    n_coh = int(used.sum())
    used_idx = np.flatnonzero(used)
    used[used_idx[~keep]] = False
    qt = stats.t.ppf(0.975, dof)
    hJ = qt * float(np.sqrt(max(cov[0, 0], 0.0)))
    if not (J > 0 and hJ <= ci_rel_max * J):
        width = f"+-{100 * hJ / abs(J):.0f} %" if J else "unbounded"
        raise EpsrigError(f"J_1m not determined: {J:.3e} kg m^2 with a 95 % interval of {width} (limit "
                          f"+-{100 * ci_rel_max:.0f} %) from {int(keep.sum())} of {n_coh} coherent "
                          f"bins, the response does not follow the 1-mass model (eq. 1d); record a longer "
                          f"sweep (T_sweep, default 40 s)")
    k_lm, d_lm = _lm_spring(sig, mech)
    col = col_params or _column(sig, mech)
    res = FrfResult(f=f, H_plant=Hp, coh_plant=cp, H_1m=H1m, coh_1m=coh, used=used, J_1m=J,
                    ci95_J=[J - hJ, J + hJ], b_eq=b, k_eq=k, k_lm=k_lm, d_lm=d_lm, column=col,
                    fit_rmse=rel, J_bands=_band_estimates(f, H1m, coh, used))
    h_tot = float(np.hypot(hJ, res.hJ_model))
    res.ci95_J_total = [J - h_tot, J + h_tot]
    if n_out:
        res.notes.append(f"{n_out} coherent bins left out of the J_1m fit as outliers (non-linear response)")
    if np.isfinite(k_lm):
        J_c = J + (mech.i_pi / mech.i_APA) ** 2 * (col["J_sw"] if col else 0.0)
        res.models["1-mass"] = model_1mass(f, J_c, b, k_lm + k * mech.i_APA**2, d_lm, mech)
        if col:
            res.models["2-mass"] = model_2mass(f, J, b, k_lm + k * mech.i_APA**2, d_lm, col, mech)
        else:
            res.notes.append("delta_sw/omega_sw/phi_rot not logged: no 2-mass model")
    else:
        res.notes.append("x_r not logged: linear-motor spring unknown, no model responses")
    return res
