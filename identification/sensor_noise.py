"""The measurement noise of the observer (R = diag(sigma_phi^2, sigma_omega^2), paper eq. 10-11)
identified from a rig's own log instead of a value tuned to one rig's sensors.

At rest the rotor angle and speed do not change, so what phi_rot and omega_rot show there is their
measurement noise (resolver noise and quantisation, the ECU's speed-estimate noise). A dynamic
procedure starts with such a rest: the settle step before its `measure` step. After REST_LEAD (the
rig settling) the samples of that step count when the low-passed speed stays below REST_OMEGA.

    sigma_omega = std(omega_rot),   sigma_phi = std(phi_rot - linear trend)

95 % intervals: chi-square on the effective sample count n / tau_int (tau_int: the integrated
autocorrelation time of the noise; a coloured ECU speed estimate carries fewer independent samples).

The speed's weight. The rest value is the noise of omega_rot, but not its information: an ECU that
computes the speed from the resolver angle (differentiated and filtered) gives a speed error that is
coloured and correlated with the angle's, which a filter with diagonal R counts twice, and the angle
the log carries is often quantised coarser than the one the ECU differentiated, so the relation
cannot be seen at rest. `sigma_omega_from_sweep` therefore chooses the speed's weight where it
matters: the estimator runs over the dynamic part of the logs (the sweep) with sigma_omega = the rest
value times each of SPEED_FACTORS, and the factor with the lowest rack-force RMS error against the
load cell is kept, a larger factor only if it lowers that error by more than SPEED_GAIN_MIN (so a
rig whose speed noise is what R assumes keeps its rest value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from .lugre_fit import _tau_int
from .measured import IdentLog

REST_LEAD = 0.1        # s      rest samples count from this long after the settle step starts
REST_OMEGA = 0.5       # rad/s  ... while the mean |omega_rot| over 50 ms stays below this
MIN_REST = 0.2         # s      shortest rest that gives an estimate
SPEED_FACTORS = (1.0, 3.0, 10.0, 30.0, 100.0, 1000.0)  # sigma_omega candidates / rest value
SPEED_GAIN_MIN = 0.02  #        relative error reduction a larger sigma_omega must bring


@dataclass
class NoiseFit:
    sigma_omega: float             # rad/s
    sigma_phi: float               # rad
    ci95: dict[str, list[float]]
    n: int                         # rest samples used
    notes: list[str] = field(default_factory=list)


def _rest_mask(lg: IdentLog) -> np.ndarray:
    t = lg.signals["t"]
    steps = sorted((e for e in lg.events if e.get("kind") == "step"), key=lambda e: e["t"])
    m = np.zeros(len(t), bool)
    for a, b in zip(steps, steps[1:], strict=False):
        if (a.get("params") or {}).get("phase") == "settle" and (b.get("params") or {}).get("phase") == "measure":
            m |= (t >= a["t"] + REST_LEAD) & (t < b["t"])
    if not m.any():
        return m
    w = np.abs(np.asarray(lg.signals["omega_rot"], float))
    n = max(1, int(round(0.05 / float(np.median(np.diff(t))))))
    slow = np.convolve(w, np.ones(n) / n, mode="same") < REST_OMEGA
    return m & slow


def _sd_ci(x: np.ndarray) -> tuple[float, list[float]]:
    s = float(np.std(x, ddof=1))
    n_eff = max(len(x) / _tau_int(x - x.mean()), 2.0)
    lo = s * np.sqrt((n_eff - 1) / stats.chi2.ppf(0.975, n_eff - 1))
    hi = s * np.sqrt((n_eff - 1) / stats.chi2.ppf(0.025, n_eff - 1))
    return s, [float(lo), float(hi)]


def fit_sensor_noise(logs: list[IdentLog]) -> NoiseFit | None:
    """sigma_omega, sigma_phi from the rest before the measure step of each log (pooled: the
    samples of every rest, each angle record detrended on its own); None without such a rest."""
    om, ph = [], []
    for lg in logs:
        if "phi_rot" not in lg.signals:
            continue
        m = _rest_mask(lg)
        dt = float(np.median(np.diff(lg.signals["t"])))
        if m.sum() * dt < MIN_REST:
            continue
        t = lg.signals["t"][m]
        om.append(np.asarray(lg.signals["omega_rot"], float)[m])
        p = np.asarray(lg.signals["phi_rot"], float)[m]
        ph.append(p - np.polyval(np.polyfit(t - t[0], p, 1), t - t[0]))
    if not om:
        return None
    w, p = np.concatenate(om), np.concatenate(ph)
    s_w, ci_w = _sd_ci(w - w.mean())
    s_p, ci_p = _sd_ci(p)
    notes = []
    if not s_p > 0:
        notes.append("sensor noise: phi_rot does not change at rest (below one LSB); sigma_phi kept")
    return NoiseFit(s_w, s_p, {"sigma_omega": ci_w, "sigma_phi": ci_p}, int(len(w)), notes)


def sigma_omega_from_sweep(paths: list[str], params, sigma_rest: float) -> tuple[float, dict[float, float]]:
    """(sigma_omega, {factor: rack-force RMS error in N}) on the dynamic part of the logs (module
    docstring), with `params` (their other settings) and no output lead."""
    from estimator.effects import estimate_with_effects

    from .output_lead import dynamic_part

    recs = []
    for path in paths:
        sig, m, dt = dynamic_part(path)
        if "F_r" in sig and "phi_rot" in sig:
            recs.append((sig, m, 1.0 / dt))
    if not recs:
        return sigma_rest, {}
    err: dict[float, float] = {}
    for f in SPEED_FACTORS:
        est = params.estimator.model_copy(update={"sigma_omega": f * sigma_rest, "output_lead": 0.0})
        p = params.model_copy(update={"estimator": est})
        sse = n = 0.0
        for sig, m, fs in recs:
            e = (np.asarray(estimate_with_effects(p, sig, fs=fs)["F_r_hat"], float) - sig["F_r"])[m]
            e = e[np.isfinite(e)]
            sse, n = sse + float(e @ e), n + len(e)
        err[f] = math.sqrt(sse / n) if n else math.inf
    best = 1.0
    for f in SPEED_FACTORS[1:]:
        if err[f] < (1.0 - SPEED_GAIN_MIN) * err[best]:
            best = f
    return best * sigma_rest, err
