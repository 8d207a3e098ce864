"""The signals every effect sees: the logged ones plus derived ones (`derive`), computed one way for
the estimator (causal filters, as online) and one way for fitting and comparison (zero phase).
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a project dependency; the fallback keeps the module importable without it
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*a, **k):
        return (lambda f: f) if not (a and callable(a[0])) else a[0]


TAU_DERIV = 0.004     # s     time constant of the causal filtered derivative
#: s  the gap's second derivative (backlash): the gap is crossed in ~8 ms, faster than TAU_DERIV
TAU_GAP = 0.0005
Z_SS = 0.02           # rad   presliding angle of the friction direction (about T_fs / sigma0, eq. 2)
#: s  first-order low-pass of the speed that speed-dependent friction levels see (`abs_omega_slow`,
#: corner 10 Hz): the 1-mass model of eq. (1) holds below ~10 Hz (paper Fig. 5); above it the rotor
#: speed the ECU reports is not the sliding speed at the ball nut (belt and screw compliance, the
#: ECU and resolver filters between), so a level that follows it sample by sample adds noise there
TAU_SLOW = 1.0 / (2.0 * math.pi * 10.0)


@njit(cache=True)
def _lowpass1(x, dt, tau):
    """Causal first-order low-pass (1 / (tau s + 1)), exact discretisation, started at x[0]."""
    n = x.shape[0]
    out = np.empty(n)
    if n == 0:
        return out
    a = math.exp(-dt / tau)
    y = x[0]
    out[0] = y
    for k in range(1, n):
        y = a * y + (1.0 - a) * x[k]
        out[k] = y
    return out


@njit(cache=True)
def _filt_deriv(x, dt, tau):
    """Causal derivative of a first-order low-pass (s / (tau s + 1)): the rate of `_lowpass1`."""
    y = _lowpass1(x, dt, tau)
    out = np.zeros(x.shape[0])
    for k in range(1, x.shape[0]):
        out[k] = (y[k] - y[k - 1]) / dt
    return out


@njit(cache=True)
def _friction_direction(omega, dt, z_ss, u0):
    """Friction direction u in [-1, 1]: the normalised LuGre bristle state of eq. (2a),
    u = sigma0 z / T_fs, with the presliding angle z_ss = T_fs / sigma0 per sample:
    du/dt = (omega - |omega| u) / z_ss, exact update per sample. In gross sliding u = sign(omega);
    at standstill it holds its value (no chatter on speed noise)."""
    n = omega.shape[0]
    out = np.empty(n)
    u = u0
    for k in range(n):
        w = omega[k]
        zs = z_ss[k] if z_ss[k] > 1e-6 else 1e-6
        if w > 0.0:
            u = 1.0 + (u - 1.0) * math.exp(-w * dt / zs)
        elif w < 0.0:
            u = -1.0 + (u + 1.0) * math.exp(w * dt / zs)
        out[k] = u
    return out


def presliding_angle(omega, F_r, params) -> np.ndarray:
    """z_ss = T_fs(omega, F_r) / sigma0 (rad), eq. (2a) with T_fs of eq. (3) from `params`."""
    f = params.friction
    aw, aF = np.abs(omega), np.abs(F_r)
    T_fs = np.where(omega >= 0, f.k0_pos + f.kw_pos * aw + f.kr_pos * aF, f.k0_neg + f.kw_neg * aw + f.kr_neg * aF)
    return np.asarray(T_fs / params.lugre.sigma0, float)


def zero_phase_deriv(x, dt):
    """Zero-phase derivative (Savitzky-Golay, 2nd order over 9 samples): for offline fitting."""
    from scipy.signal import savgol_filter

    if len(x) < 9:
        return np.gradient(x, dt) if len(x) > 1 else np.zeros(len(x))
    return savgol_filter(x, 9, 2, deriv=1, delta=dt)


def _gap_accel(sig: dict, x, dt: float, causal: bool) -> np.ndarray:
    """d2g/dt2 of the gap g = phi_rot / i_APA - x_r (rack side minus the tie-rod end); zero where x_r
    is not logged (without it there is no tie-rod side to compare with)."""
    n = len(sig["t"])
    if x is None or n < 3:
        return np.zeros(n)
    g = np.asarray(sig["phi_rot"], float) / sig["i_APA"] - np.asarray(x, float)
    ok = np.isfinite(g)
    if not ok.any():
        return np.zeros(n)
    g = np.where(ok, g, np.interp(np.arange(n), np.flatnonzero(ok), g[ok]))
    if causal:
        out = _filt_deriv(_filt_deriv(g, dt, TAU_GAP), dt, TAU_GAP)
    else:
        from scipy.signal import savgol_filter

        out = savgol_filter(g, 5, 2, deriv=2, delta=dt) if n >= 5 else np.zeros(n)
    return np.where(ok, out, 0.0)


def derive(signals: dict, mech, causal: bool = True, params=None) -> dict:
    """The signal dict the effects see: the logged signals plus derived ones.

    Logged (as available): t, T_sen, T_em, omega_rot, phi_rot, F_r, x_r, delta_sw, omega_sw, temp.
    Derived: T_1m (eq. 1a), dt, u (friction direction), u_pos = max(u,0), u_neg = min(u,0),
    abs_omega, abs_omega_slow (|omega_rot| low-passed at TAU_SLOW: causal, or forward-backward when
    not causal), abs_F = |F_r|, domega, dT_sen, dT_em (causal filtered derivatives, TAU_DERIV),
    ddomega (backward difference of domega), ddgap (d2/dt2 of the gap phi_rot/i_APA - x_r, TAU_GAP),
    x_n = x_r / x_r_max (or phi_rot / i_APA / x_r_max without x_r), theta (temp, or t without temp),
    and the mechanics i_APA, i_pi, J_1m, x_r_max, r = i_pi / i_APA.
    `params` (EpsParams): the friction direction uses the load-dependent presliding angle
    T_fs/sigma0 of these parameters (else the fixed Z_SS).
    `causal=True` (estimator path, online and offline): derivatives by the causal filter, as the
    online estimator can compute them; `causal=False` (fitting, comparison): zero-phase derivatives,
    so that the torque balance of eq. (1d) is not biased by the filter lag (J_1m tau d2omega/dt2).
    All arrays are float64 of one length. Works on whole logs and on short online buffers alike.
    """
    t = np.asarray(signals["t"], dtype=float)
    n = len(t)
    sig: dict = {}
    for k, v in signals.items():
        if isinstance(v, str):
            continue
        a = np.asarray(v)
        if a.shape == (n,) and a.dtype.kind in "fiub":
            sig[k] = a.astype(float)
    dt = float(np.median(np.diff(t))) if n > 1 else 1e-3
    if not (dt > 0):
        dt = 1e-3
    sig["dt"] = dt
    for k in ("i_APA", "i_pi", "J_1m", "x_r_max"):
        sig[k] = float(getattr(mech, k))
    sig["r"] = sig["i_pi"] / sig["i_APA"]
    z = np.zeros(n)
    for k in ("T_sen", "T_em", "omega_rot"):
        sig.setdefault(k, z)
    sig["T_1m"] = sig["T_em"] + sig["r"] * sig["T_sen"]
    if "phi_rot" not in sig:
        sig["phi_rot"] = np.concatenate([[0.0], np.cumsum(sig["omega_rot"][1:]) * dt])
    if "F_r" not in sig:
        sig["F_r"] = z
    w = np.nan_to_num(sig["omega_rot"])
    if params is not None:
        zss = presliding_angle(w, np.nan_to_num(sig["F_r"]), params)
        sig["T_fs_ref"] = zss * params.lugre.sigma0
    else:
        zss = np.full(n, Z_SS)
        sig["T_fs_ref"] = np.full(n, Z_SS * 4.5)
    u = _friction_direction(w, dt, np.ascontiguousarray(zss, dtype=float), 0.0)
    sig["u"] = u
    sig["u_pos"] = np.maximum(u, 0.0)
    sig["u_neg"] = np.minimum(u, 0.0)
    sig["abs_omega"] = np.abs(w)
    w_slow = _lowpass1(w, dt, TAU_SLOW)
    sig["abs_omega_slow"] = np.abs(w_slow if causal else _lowpass1(w_slow[::-1].copy(), dt, TAU_SLOW)[::-1])
    sig["abs_F"] = np.abs(np.nan_to_num(sig["F_r"]))
    D = (lambda x: _filt_deriv(x, dt, TAU_DERIV)) if causal else (lambda x: zero_phase_deriv(x, dt))
    sig["domega"] = D(w)
    sig["dT_sen"] = D(np.nan_to_num(sig["T_sen"]))
    sig["dT_em"] = D(np.nan_to_num(sig["T_em"]))
    dd = np.zeros(n)
    if causal:
        dd[1:] = np.diff(sig["domega"]) / dt
    elif n > 1:
        dd = np.gradient(sig["domega"], dt)
    sig["ddomega"] = dd
    x = sig.get("x_r")
    sig["ddgap"] = _gap_accel(sig, x, dt, causal)
    if x is None or not np.all(np.isfinite(x)):
        x = (sig["phi_rot"] - sig["phi_rot"][0]) / sig["i_APA"] if n else z
    sig["x_n"] = np.nan_to_num(x) / sig["x_r_max"]
    temp = sig.get("temp")
    if temp is not None and n and np.all(np.isfinite(temp)):
        sig["theta"] = temp
        sig["theta_unit"] = "degC"
    else:
        sig["theta"] = t
        sig["theta_unit"] = "s"
    return sig
