"""LuGre dynamic parameters sigma0, sigma1_0, omega_sigma1 (paper eq. 2, Table 2) from dynamic logs
(sine sweep, presliding excitation) by simulation-error minimisation.

The friction torque is measured through the 1-mass balance (eq. 1d, `measured.measured_friction`, F_r
aligned by the ECU filter delay as in every fit) and
compared with the LuGre model of the estimator (`estimator.friction.lugre_run`, compiled), driven
by the rotor speed the estimator's friction path follows (the rate of phi_rot, or omega_rot; see
`prepare_log`) and the measured rack force; the bristle state z is simulated, never observed, so the
residual is a simulation error. The static level T_fs (eq. 3 or the 2Q map) comes from the params
file and stays fixed. Measurement and model output pass through the same zero-phase low-pass (the
inertia term J_1m * domega/dt amplifies speed noise), and the speed that drives the model is
low-passed the same way (noise on omega around a reversal would otherwise make the simulated
bristles chatter). Parameters are fitted in log space with bounds (scipy.optimize.least_squares,
trust-region reflective).

Confidence intervals: from the Jacobian at the optimum, cov = s^2 (J^T J)^-1 with s^2 the residual
variance, inflated by the integrated autocorrelation time of the residuals (low-passed, correlated
samples carry less information than their count suggests), then Student's t at 95 % on the log
parameters and mapped back (asymmetric intervals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt

from epsrig.errors import EpsrigError
from estimator.effects.derived import zero_phase_deriv
from estimator.params import Mechanics

from .measured import IdentLog, align, ecu_delay_of, measured_friction

LUGRE_NAMES = ("sigma0", "sigma1_0", "omega_sigma1")
BOUNDS = {"sigma0": (0.05, 500.0), "sigma1_0": (1e-5, 5.0), "omega_sigma1": (0.01, 100.0)}


@dataclass
class LuGreFit:
    params: dict[str, float]
    ci95: dict[str, list[float]]
    rmse: float                    # Nm  filtered measured vs simulated friction
    rmse_start: float              # Nm  same with the starting parameters
    n: int                         # samples used
    tau_int: float                 # integrated autocorrelation time of the residual (samples)
    nfev: int
    fixed: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    t: np.ndarray | None = None    # evaluation samples, for plots
    T_meas: np.ndarray | None = None
    T_model: np.ndarray | None = None
    T_start: np.ndarray | None = None


def _tau_int(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time 1 + 2 sum rho_k (initial positive sequence), >= 1."""
    r = r - r.mean()
    n = len(r)
    L = min(max_lag, n // 4)
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: L + 1]
    if acf[0] <= 0:
        return 1.0
    rho = acf / acf[0]
    s = 0.0
    for k in range(1, L + 1):
        if rho[k] <= 0:
            break
        s += rho[k]
    return max(1.0, 1.0 + 2.0 * s)


def prepare(sig: dict[str, np.ndarray], mech: Mechanics, f_cut: float = 40.0, t_range=None, name: str = "record",
            T_extra: np.ndarray | None = None, speed_from_angle: bool = False):
    """Measured friction (eq. 1d), low-passed speed and rack force for the fit; returns a dict.
    `sig`: the signals on one time base (`measured.align`); `name` (the log) names it in errors;
    `T_extra` (Nm, motor side): the modelled effects' torque, which is not LuGre friction;
    `speed_from_angle`: the speed is the zero-phase rate of phi_rot instead of omega_rot."""
    t = np.asarray(sig["t"], float)
    fs = 1.0 / float(np.median(np.diff(t)))
    sos = butter(4, min(f_cut, 0.4 * fs), fs=fs, output="sos")
    omega = zero_phase_deriv(np.asarray(sig["phi_rot"], float), 1.0 / fs) if speed_from_angle else sig["omega_rot"]
    om_f = sosfiltfilt(sos, omega)
    T_meas = measured_friction({**sig, "omega_rot": om_f}, mech)
    if T_extra is not None:
        T_meas = T_meas - np.nan_to_num(np.asarray(T_extra, float))
    mask = np.ones(len(t), bool)
    if t_range is not None:
        mask = (t >= t_range[0]) & (t <= t_range[1])
    return {"name": name, "t": t, "dt": 1.0 / fs, "sos": sos, "omega": om_f, "F_r": np.asarray(sig["F_r"], float),
            "T_meas": sosfiltfilt(sos, T_meas), "mask": mask}


def prepare_log(lg: IdentLog, params) -> dict:
    """One log (`measured.read_log`) as `fit_lugre` reads it: F_r aligned by the ECU delay, the
    dynamic part of a sweep (`dynamic_t_range`), and the params' effects as the estimator applies
    them: its signal corrections, its J_1m (inertia_error) and the effects' T_extra taken out of the
    measured friction. The LuGre parameters are the estimator's, so they are fitted to what it sees:
    the speed that drives the model (and whose rate is the J_1m term) is the rate of phi_rot when
    the estimator's friction speed comes from its observer (which follows the angle), omega_rot
    only with friction_speed = "measured" or without phi_rot. Measured on the simulated mismatch
    world with omega_rot 4 ms late: fitted on omega_rot, sigma1_0 came out 0.029 Nm s/rad instead
    of 0.021, which doubled the rack-force error on the sweep (18 -> 35 N)."""
    from estimator.effects import apply_effect_params, corrected_signals, effect_terms

    sig = align(lg.signals, ecu_delay_of(lg.metadata, where=lg.path))
    T_x = None
    if params.effects:
        sig = corrected_signals(params, sig)
        T_x = effect_terms(params, sig, F_r=np.nan_to_num(np.asarray(sig["F_r"], float)), causal=False)
    angle = "phi_rot" in sig and params.estimator.friction_speed != "measured"
    return prepare(sig, apply_effect_params(params).mechanics, t_range=dynamic_t_range(lg.events),
                   name=str(lg.path), T_extra=T_x, speed_from_angle=angle)


def fit_lugre(data: list[dict], params, fit_names=LUGRE_NAMES, decimate: int = 4,
              edge: float = 0.2, progress=None) -> LuGreFit:
    """Fit the LuGre parameters `fit_names` to one or more prepared records (see `prepare`).

    `params` is an EpsParams: its static friction part and the LuGre values not fitted stay fixed;
    its LuGre values are the starting point. `edge` seconds at each record end are not scored (the
    zero-phase filter's edge transients). `progress`: called once per simulation of the records."""
    from estimator.friction import lugre_run

    if not data:
        raise EpsrigError("no dynamic record to fit the LuGre parameters to")
    names = list(fit_names)
    lg = params.lugre
    start = {k: float(getattr(lg, k)) for k in LUGRE_NAMES}
    for k in names:
        lo, hi = BOUNDS[k]
        start[k] = min(max(start[k], lo * 1.01), hi / 1.01)
    fixed = {k: v for k, v in start.items() if k not in names}
    idx = []
    for d in data:
        m = d["mask"].copy()
        ne = int(edge / d["dt"])
        m[:ne] = False
        m[len(m) - ne:] = False
        sel = np.flatnonzero(m)[::decimate]
        if sel.size < 20:
            raise EpsrigError(f"{d.get('name', 'record')}: dynamic record too short for the LuGre fit "
                              f"({sel.size} samples scored, need 20)")
        idx.append(sel)

    def simulate(theta) -> list[np.ndarray]:
        ov = dict(fixed)
        ov.update({k: float(math.exp(v)) for k, v in zip(names, theta, strict=True)})
        out = []
        for d in data:
            T = lugre_run(d["omega"], d["F_r"], params, d["dt"], **ov)  # the estimator's friction_source
            out.append(sosfiltfilt(d["sos"], T))
        return out

    def resid(theta):
        sims = simulate(theta)
        if progress is not None:
            progress()
        return np.concatenate([(d["T_meas"] - s)[i] for d, s, i in zip(data, sims, idx, strict=True)])

    th0 = np.log([start[k] for k in names])
    lb = np.log([BOUNDS[k][0] for k in names])
    ub = np.log([BOUNDS[k][1] for k in names])
    r0 = resid(th0)
    res = least_squares(resid, th0, bounds=(lb, ub), x_scale=1.0, diff_step=1e-3, method="trf")
    r = res.fun
    n, p = len(r), len(names)
    tau = _tau_int(r)
    s2 = float(r @ r) / max(n - p, 1)
    Jm = res.jac
    cov = np.linalg.pinv(Jm.T @ Jm) * s2 * tau
    dof = max(int(n / tau) - p, 1)
    q = stats.t.ppf(0.975, dof)
    half = q * np.sqrt(np.maximum(np.diag(cov), 0.0))
    fitted = {k: float(math.exp(v)) for k, v in zip(names, res.x, strict=True)}
    # the interval is on log(parameter); a parameter the logs do not determine has a half width
    # beyond any float's exponent: its interval is then (0, inf), with a note
    ci = {k: [float(np.exp(np.clip(v - h, -700.0, 700.0))), float(np.exp(v + h)) if v + h < 700.0 else math.inf]
          for k, v, h in zip(names, res.x, half, strict=True)}
    notes = [f"{k}: 95 % interval ({ci[k][0]:.3g}, inf): not determined by these logs"
             for k in names if not math.isfinite(ci[k][1])]
    for k, v in zip(names, res.x, strict=True):
        if np.isclose(v, np.log(BOUNDS[k][0]), atol=1e-3) or np.isclose(v, np.log(BOUNDS[k][1]), atol=1e-3):
            notes.append(f"{k} ended at its bound {math.exp(v):.4g}: not identifiable from these logs")
    sims = simulate(res.x)
    sims0 = simulate(th0)
    i0 = idx[0]
    return LuGreFit(params=fitted, ci95=ci, rmse=float(np.sqrt(np.mean(r * r))),
                    rmse_start=float(np.sqrt(np.mean(r0 * r0))), n=n, tau_int=tau, nfev=int(res.nfev),
                    fixed=fixed, notes=notes, t=data[0]["t"][i0], T_meas=data[0]["T_meas"][i0],
                    T_model=sims[0][i0], T_start=sims0[0][i0])


def dynamic_t_range(events: list[dict]) -> tuple[float, float] | None:
    """The one `measure` step of a dynamic procedure log (the sweep), or None to use the whole log
    (no events, or several measure steps as in a preload-id log)."""
    steps = sorted((e for e in events or () if e.get("kind") == "step"), key=lambda e: e["t"])
    meas = [k for k, e in enumerate(steps) if (e.get("params") or {}).get("phase") == "measure"]
    if len(meas) != 1:
        return None
    k = meas[0]
    t1 = steps[k + 1]["t"] if k + 1 < len(steps) else float("inf")
    return float(steps[k]["t"]), float(t1)
