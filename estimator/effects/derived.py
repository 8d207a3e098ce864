"""The signals every effect sees: the logged ones plus derived ones (`derive`). One compiled
per-sample kernel (`derived_step`) computes them for the estimator, online one tick at a time
(`online.OnlineEffects`) and offline over a log (`derive`, looping it inside numba), so the two give
the same values; fitting and comparison replace its causal derivatives by zero-phase ones.
"""

from __future__ import annotations

import math
import os
from enum import IntEnum

import numpy as np
from numba import njit

from epsrig.numba_cache import bind_cache_to_sources
from estimator.friction import t_fs_linear
from estimator.layout import layout, pack

TAU_DERIV = 0.004     # s     time constant of the causal filtered derivative
#: s  the gap's second derivative (backlash): the gap is crossed in ~8 ms, faster than TAU_DERIV
TAU_GAP = 0.0005
Z_SS = 0.02           # rad   presliding angle of the friction direction (about T_fs / sigma0, eq. 2)
#: s  first-order low-pass of the speed magnitude that speed-dependent friction levels see
#: (`abs_omega_slow`, corner 10 Hz): the 1-mass model of eq. (1) holds below ~10 Hz (paper Fig. 5);
#: above it the rotor speed the ECU reports is not the sliding speed at the ball nut (belt and screw
#: compliance, the ECU and resolver filters between), so a level that follows it sample by sample
#: adds noise there. The magnitude is filtered, not the signed speed: a fast oscillation slides at
#: speed, and the signed speed low-passed would call it slow (at 20 Hz its amplitude falls to 45 %
#: and its zero crossings come 63 degrees late, when the rotor is near its peak speed)
TAU_SLOW = 1.0 / (2.0 * math.pi * 10.0)


#: the derived signals the kernel computes per sample (`derived_step`), one output row each
DERIVED_NAMES = ("T_1m", "u", "u_pos", "u_neg", "abs_omega", "abs_omega_slow", "abs_F", "domega", "ddomega",
                 "dT_sen", "dT_em", "ddgap", "x_n", "theta", "T_fs_ref")
Derived = IntEnum("Derived", DERIVED_NAMES, start=0)
N_DERIVED = len(DERIVED_NAMES)
#: what the kernel keeps between samples: its causal filters and the friction direction
DERIVED_STATE_NAMES = ("init", "phi0", "u", "omega_slow", "omega_lp", "domega", "T_sen_lp", "T_em_lp",
                       "gap_seen", "gap_lp", "dgap_lp")
DerivedState = IntEnum("DerivedState", DERIVED_STATE_NAMES, start=0)
#: its constants: the sample time, the filters' coefficients, the mechanics and eq. (3) of the
#: presliding angle z_ss = T_fs / sigma0, and the scale of the reference level T_fs_ref = z_ss sigma0_ref
DERIVED_CFG, _ = layout("DerivedCfg", tuple((n, 1) for n in (
    "dt", "a_deriv", "a_gap", "a_slow", "i_APA", "r", "x_r_max", "k0_pos", "k0_neg", "kw_pos", "kw_neg",
    "kr_pos", "kr_neg", "sigma0", "sigma0_ref")))


def derived_config(mech, dt: float, params=None) -> np.ndarray:
    """The kernel's constants for sample time `dt` (s) and the mechanics `mech`; the presliding
    angle from eq. (3) of `params` (EpsParams), or without them the fixed Z_SS (with a reference
    level of Z_SS times 4.5 Nm/rad)."""
    if params is not None:
        f = params.friction
        fric = {"k0_pos": f.k0_pos, "k0_neg": f.k0_neg, "kw_pos": f.kw_pos, "kw_neg": f.kw_neg, "kr_pos": f.kr_pos,
                "kr_neg": f.kr_neg, "sigma0": params.lugre.sigma0, "sigma0_ref": params.lugre.sigma0}
    else:
        fric = {"k0_pos": Z_SS, "k0_neg": Z_SS, "kw_pos": 0.0, "kw_neg": 0.0, "kr_pos": 0.0, "kr_neg": 0.0,
                "sigma0": 1.0, "sigma0_ref": 4.5}
    return pack(tuple((m.name, 1) for m in DERIVED_CFG), {
        "dt": dt, "a_deriv": math.exp(-dt / TAU_DERIV), "a_gap": math.exp(-dt / TAU_GAP),
        "a_slow": math.exp(-dt / TAU_SLOW), "i_APA": mech.i_APA, "r": mech.i_pi / mech.i_APA,
        "x_r_max": mech.x_r_max, **fric})


def derived_state() -> np.ndarray:
    """The kernel's state before the first sample."""
    return np.zeros(len(DERIVED_STATE_NAMES))


@njit(cache=True, inline="always")
def _lp(y, x, a):
    """One sample of the causal first-order low-pass 1 / (tau s + 1), exact discretisation
    (a = exp(-dt / tau)): the new output from the previous one `y` and the input `x`."""
    return a * y + (1.0 - a) * x


@njit(cache=True)
def _lowpass1(x, dt, tau):
    """The causal first-order low-pass over an array, started at x[0]."""
    n = x.shape[0]
    out = np.empty(n)
    if n == 0:
        return out
    a = math.exp(-dt / tau)
    y = x[0]
    out[0] = y
    for k in range(1, n):
        y = _lp(y, x[k], a)
        out[k] = y
    return out


@njit(cache=True, inline="always")
def _filtered_rate(st, i, x, a, dt):
    """One sample of the causal filtered derivative s / (tau s + 1), the rate of the low-pass whose
    output is kept in st[i]: the low-pass moves on to the input `x`."""
    y = _lp(st[i], x, a)
    rate = (y - st[i]) / dt
    st[i] = y
    return rate


@njit(cache=True, inline="always")
def _finite_or_zero(x):
    return x if math.isfinite(x) else 0.0


@njit(cache=True)
def derived_step(st, cfg, t, T_sen, T_em, omega_rot, phi_rot, F_r, x_r, temp, out, k):
    """The derived signals of one sample (see `derive`) into column k of `out` (rows DERIVED_NAMES),
    the causal filters in `st` (`derived_state()`), constants `cfg` (`derived_config`).

    A sample's NaN speed, torque or load counts as 0 (a stream not received yet); x_n falls back on
    the angle travelled since the first sample where x_r is NaN, theta on the time where temp is;
    ddgap is 0 and its filters hold where the gap phi_rot / i_APA - x_r is NaN. The filters start
    at the first sample (its derivatives 0), the friction direction at u = 0."""
    S, C = DerivedState, DERIVED_CFG
    dt = cfg[C.dt]
    w = _finite_or_zero(omega_rot)
    Ts = _finite_or_zero(T_sen)
    Te = _finite_or_zero(T_em)
    F = _finite_or_zero(F_r)
    if st[S.init] < 0.5:
        st[S.init] = 1.0
        st[S.phi0] = _finite_or_zero(phi_rot)
        st[S.u] = 0.0
        st[S.omega_slow] = abs(w)
        st[S.omega_lp] = w
        st[S.domega] = 0.0
        st[S.T_sen_lp] = Ts
        st[S.T_em_lp] = Te
        st[S.gap_seen] = 0.0
    # the friction direction u: the normalised bristle state of eq. (2a), du/dt = (w - |w| u) / z_ss,
    # with the presliding angle z_ss = T_fs(w, F) / sigma0 of this sample; exact update per sample
    T_fs = t_fs_linear(w, F, cfg[C.k0_pos], cfg[C.k0_neg], cfg[C.kw_pos], cfg[C.kw_neg], cfg[C.kr_pos],
                       cfg[C.kr_neg])
    z_ss = T_fs / cfg[C.sigma0]
    zs = z_ss if z_ss > 1e-6 else 1e-6
    u = st[S.u]
    if w > 0.0:
        u = 1.0 + (u - 1.0) * math.exp(-w * dt / zs)
    elif w < 0.0:
        u = -1.0 + (u + 1.0) * math.exp(w * dt / zs)
    st[S.u] = u
    a = cfg[C.a_deriv]
    domega = _filtered_rate(st, S.omega_lp, w, a, dt)
    ddomega = (domega - st[S.domega]) / dt
    st[S.domega] = domega
    dT_sen = _filtered_rate(st, S.T_sen_lp, Ts, a, dt)
    dT_em = _filtered_rate(st, S.T_em_lp, Te, a, dt)
    st[S.omega_slow] = _lp(st[S.omega_slow], abs(w), cfg[C.a_slow])
    # the gap's second derivative, two filtered derivatives (TAU_GAP) in a row
    i_APA = cfg[C.i_APA]
    gap = phi_rot / i_APA - x_r
    ddgap = 0.0
    if math.isfinite(gap):
        if st[S.gap_seen] < 0.5:
            st[S.gap_seen] = 1.0
            st[S.gap_lp] = gap
            st[S.dgap_lp] = 0.0
        else:
            ag = cfg[C.a_gap]
            ddgap = _filtered_rate(st, S.dgap_lp, _filtered_rate(st, S.gap_lp, gap, ag, dt), ag, dt)
    x = x_r if math.isfinite(x_r) else (phi_rot - st[S.phi0]) / i_APA
    D = Derived
    out[D.T_1m, k] = T_em + cfg[C.r] * T_sen
    out[D.u, k] = u
    out[D.u_pos, k] = u if u > 0.0 else 0.0
    out[D.u_neg, k] = u if u < 0.0 else 0.0
    out[D.abs_omega, k] = abs(w)
    out[D.abs_omega_slow, k] = abs(st[S.omega_slow])
    out[D.abs_F, k] = abs(F)
    out[D.domega, k] = domega
    out[D.ddomega, k] = ddomega
    out[D.dT_sen, k] = dT_sen
    out[D.dT_em, k] = dT_em
    out[D.ddgap, k] = ddgap
    out[D.x_n, k] = _finite_or_zero(x) / cfg[C.x_r_max]
    out[D.theta, k] = temp if math.isfinite(temp) else t
    out[D.T_fs_ref, k] = z_ss * cfg[C.sigma0_ref]


@njit(cache=True)
def _derived_run(st, cfg, t, T_sen, T_em, omega_rot, phi_rot, F_r, x_r, temp, out):
    """`derived_step` over whole arrays: out has shape (N_DERIVED, n)."""
    for k in range(t.shape[0]):
        derived_step(st, cfg, t[k], T_sen[k], T_em[k], omega_rot[k], phi_rot[k], F_r[k], x_r[k], temp[k], out, k)


# the kernels hold eq. (3) of estimator/friction.py: their cache must follow that file too
bind_cache_to_sources((derived_step, _derived_run), ("derived.py", os.path.join("..", "friction.py")),
                      os.path.dirname(os.path.abspath(__file__)))


def zero_phase_deriv(x, dt):
    """Zero-phase derivative (Savitzky-Golay, 2nd order over 9 samples): for offline fitting."""
    from scipy.signal import savgol_filter

    if len(x) < 9:
        return np.gradient(x, dt) if len(x) > 1 else np.zeros(len(x))
    return savgol_filter(x, 9, 2, deriv=1, delta=dt)


def _zero_phase_gap_accel(sig: dict, x, dt: float) -> np.ndarray:
    """d2g/dt2 of the gap g = phi_rot / i_APA - x_r (rack side minus the tie-rod end), zero phase
    (Savitzky-Golay over a gap interpolated across its NaN); zero where x_r is not logged (without
    it there is no tie-rod side to compare with)."""
    from scipy.signal import savgol_filter

    n = len(sig["t"])
    if x is None or n < 3:
        return np.zeros(n)
    g = np.asarray(sig["phi_rot"], float) / sig["i_APA"] - np.asarray(x, float)
    ok = np.isfinite(g)
    if not ok.any():
        return np.zeros(n)
    g = np.where(ok, g, np.interp(np.arange(n), np.flatnonzero(ok), g[ok]))
    out = savgol_filter(g, 5, 2, deriv=2, delta=dt) if n >= 5 else np.zeros(n)
    return np.where(ok, out, 0.0)


def _logged(signals: dict, mech) -> dict:
    """The numeric signals of one length as float64 arrays, the sample time (the median step of t)
    and the mechanics; T_sen, T_em, omega_rot, F_r default to 0, phi_rot to the integral of omega_rot."""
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
    sig["dt"] = dt if dt > 0 else 1e-3
    for k in ("i_APA", "i_pi", "J_1m", "x_r_max"):
        sig[k] = float(getattr(mech, k))
    sig["r"] = sig["i_pi"] / sig["i_APA"]
    for k in ("T_sen", "T_em", "omega_rot", "F_r"):
        sig.setdefault(k, np.zeros(n))
    if "phi_rot" not in sig:
        sig["phi_rot"] = np.concatenate([[0.0], np.cumsum(sig["omega_rot"][1:]) * sig["dt"]])[:n]
    return sig


def derive(signals: dict, mech, causal: bool = True, params=None) -> dict:
    """The signal dict the effects see: the logged signals plus derived ones.

    Logged (as available): t, T_sen, T_em, omega_rot, phi_rot, F_r, x_r, delta_sw, omega_sw, temp.
    Derived: T_1m (eq. 1a), dt, u (friction direction), u_pos = max(u,0), u_neg = min(u,0),
    abs_omega, abs_omega_slow (|omega_rot| low-passed at TAU_SLOW: causal, or forward-backward when
    not causal), abs_F = |F_r|, domega, dT_sen, dT_em (causal filtered derivatives, TAU_DERIV),
    ddomega (backward difference of domega), ddgap (d2/dt2 of the gap phi_rot/i_APA - x_r, TAU_GAP),
    x_n = x_r / x_r_max (or phi_rot / i_APA / x_r_max without x_r), theta (temp, or t without temp),
    T_fs_ref (the static friction level of the presliding angle), and the mechanics i_APA, i_pi,
    J_1m, x_r_max, r = i_pi / i_APA.
    `params` (EpsParams): the friction direction uses the load-dependent presliding angle
    T_fs/sigma0 of these parameters (else the fixed Z_SS).
    `causal=True` (estimator path, online and offline): everything from `derived_step`, sample by
    sample, exactly as the online estimator computes it one tick at a time (a sample without x_r or
    temp falls back on the angle or the time on its own); `causal=False` (fitting, comparison):
    zero-phase derivatives, so that the torque balance of eq. (1d) is not biased by the filter lag
    (J_1m tau d2omega/dt2), and a log whose x_r or temp has gaps uses the angle or the time
    throughout (one origin and one unit for the whole log).
    All arrays are float64 of one length.
    """
    sig = _logged(signals, mech)
    t, dt = sig["t"], sig["dt"]
    n = len(t)
    x_r, temp = sig.get("x_r"), sig.get("temp")
    whole = {"x_r": x_r is not None and bool(np.all(np.isfinite(x_r))),
             "temp": temp is not None and n > 0 and bool(np.all(np.isfinite(temp)))}
    nan = np.full(n, np.nan)
    side = {k: (v if v is not None and (causal or whole[k]) else nan) for k, v in (("x_r", x_r), ("temp", temp))}
    out = np.empty((N_DERIVED, n))
    c = np.ascontiguousarray
    _derived_run(derived_state(), derived_config(mech, dt, params), c(t), c(sig["T_sen"]), c(sig["T_em"]),
                 c(sig["omega_rot"]), c(sig["phi_rot"]), c(sig["F_r"]), c(side["x_r"]), c(side["temp"]), out)
    sig.update({name: out[i] for i, name in enumerate(DERIVED_NAMES)})
    sig["theta_unit"] = "degC" if whole["temp"] else "s"
    if not causal:
        w = np.nan_to_num(sig["omega_rot"])
        w_slow = _lowpass1(np.abs(w), dt, TAU_SLOW)
        sig["abs_omega_slow"] = _lowpass1(w_slow[::-1].copy(), dt, TAU_SLOW)[::-1]
        sig["domega"] = zero_phase_deriv(w, dt)
        sig["dT_sen"] = zero_phase_deriv(np.nan_to_num(sig["T_sen"]), dt)
        sig["dT_em"] = zero_phase_deriv(np.nan_to_num(sig["T_em"]), dt)
        sig["ddomega"] = np.gradient(sig["domega"], dt) if n > 1 else np.zeros(n)
        sig["ddgap"] = _zero_phase_gap_accel(sig, x_r, dt)
    return sig
