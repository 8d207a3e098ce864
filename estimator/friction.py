"""Friction model of the estimator: static level T_fs (paper eq. 3 or the measured 2Q map of Fig. 4)
and the dynamic LuGre model (eq. 2) with speed-dependent bristle damping (eq. 2c).

All kernels are numba-compiled (`cache=True`) and shared by the online estimator, the offline
whole-log run and identification (`fit lugre` fits sigma0, sigma1_0, omega_sigma1 by simulation-error
minimisation through `lugre_run` / `lugre_kernel`).

Packed friction vector `fp` (float64[FP_LEN], built by `friction_vector`):
    [k0_pos, k0_neg, kw_pos, kw_neg, kr_pos, kr_neg, sigma0, sigma1_0, omega_sigma1, sigma2, use_map,
     k0_q1, kw_q1, kr_q1, ..., k0_q4, kw_q4, kr_q4]
Map arrays (built by `friction_maps`): `om_grid` (n,), `F_grid` (m,), `T_pos`, `T_neg` (n, m):
magnitudes of T_fs at |omega_rot| x F for omega_rot >= 0 / < 0; bilinear interpolation inside
the grid. 2Q map (the paper's): F = |F_r|, every grid entry >= 0. 4Q map: the grid has negative
entries and F is the signed F_r, so the level may differ with the load direction (a grid that
starts below zero is the whole marker: no flag, no extra array, the lookup stays one bilinear).
Outside the grid the map continues with eq. (3) of its direction (2Q) or quadrant (4Q, the fp
entries from FP_Q): below the grid's first point with the eq. (3) slopes from the edge value
(4Q: beyond the most negative load it fades like beyond the largest), beyond its last point
blending from the edge value into eq. (3) over one grid cell (a sweep faster than the preload grid
follows eq. 3, never a level held flat at the last grid speed; see `t_fs_map`).

Bristle update (eq. 2a) for a speed omega held constant over one step dt is solved exactly:
    a = |omega| sigma0 / T_fs,  z_ss = omega / a = sign(omega) T_fs / sigma0,
    z(t+dt) = z_ss + (z(t) - z_ss) exp(-a dt)
which is unconditionally stable (at rotor speeds of 100 rad/s a*dt exceeds 4 at 1 kHz, where explicit
Euler diverges) and exact for piecewise-constant speed. The output (eq. 2d) uses the mean bristle rate
over the step, zdot = (z(t+dt) - z(t)) / dt (exact mean of the sigma1 term; the same convention as the
simulator's plant):  T_f = sigma0 z(t+dt) + sigma1(omega) zdot + sigma2 omega.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# indices of the packed friction vector
FP_K0P, FP_K0N, FP_KWP, FP_KWN, FP_KRP, FP_KRN = 0, 1, 2, 3, 4, 5
FP_S0, FP_S10, FP_WS1, FP_S2, FP_USE_MAP = 6, 7, 8, 9, 10
FP_Q = 11          # 12 entries: (k0, kw, kr) of q1, q2, q3, q4, the continuation of a 4Q map
FP_LEN = FP_Q + 12
QUADRANTS = ("q1", "q2", "q3", "q4")
FP_NAMES = ("k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg",
            "sigma0", "sigma1_0", "omega_sigma1", "sigma2")

_T_FS_MIN = 1e-9  # Nm, guards the division in eq. (2a)


# ---------------------------------------------------------------------------------------------------
# compiled scalar kernels
@njit(cache=True, inline="always")
def _interp_index(x, grid):
    """Cell index i and weight w so that value = (1-w)*g[i] + w*g[i+1]; held outside the grid."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return 0, 0.0
    if x >= grid[n - 1]:
        return n - 2, 1.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if grid[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - grid[lo]) / (grid[lo + 1] - grid[lo])


@njit(cache=True, inline="always")
def bilinear(x, y, xg, yg, T):
    """Bilinear interpolation of table T[i, j] at grid xg[i], yg[j]; constant beyond the edges."""
    i, wx = _interp_index(x, xg)
    j, wy = _interp_index(y, yg)
    if xg.shape[0] == 1 and yg.shape[0] == 1:
        return T[0, 0]
    if xg.shape[0] == 1:
        return (1.0 - wy) * T[0, j] + wy * T[0, j + 1]
    if yg.shape[0] == 1:
        return (1.0 - wx) * T[i, 0] + wx * T[i + 1, 0]
    return ((1.0 - wx) * ((1.0 - wy) * T[i, j] + wy * T[i, j + 1])
            + wx * ((1.0 - wy) * T[i + 1, j] + wy * T[i + 1, j + 1]))


@njit(cache=True, inline="always")
def t_fs_linear(omega, F, k0p, k0n, kwp, kwn, krp, krn):
    """Eq. (3), scalar: T_fs = k0± + kw±|omega| + kr±|F| (+ for omega >= 0), floored at 1e-9 Nm."""
    if omega >= 0.0:
        T = k0p + kwp * abs(omega) + krp * abs(F)
    else:
        T = k0n + kwn * abs(omega) + krn * abs(F)
    return T if T > _T_FS_MIN else _T_FS_MIN


@njit(cache=True, inline="always")
def _edge(x, grid, fade_below):
    """(x clamped to the grid, weight of the map's offset from eq. 3 at x): 1 inside the grid,
    falling linearly to 0 over the last cell width beyond it (a one-point grid: 1); below the grid 1,
    or (`fade_below`, the signed load axis of a 4Q map) falling over the first cell width."""
    n = grid.shape[0]
    lo, hi = grid[0], grid[n - 1]
    if lo <= x <= hi or n == 1:
        return min(max(x, lo), hi), 1.0
    if x < lo:
        if not fade_below:
            return lo, 1.0
        width = grid[1] - lo
        w = 1.0 - (lo - x) / width if width > 0.0 else 0.0
        return lo, w if w > 0.0 else 0.0
    width = hi - grid[n - 2]
    w = 1.0 - (x - hi) / width if width > 0.0 else 0.0
    return hi, w if w > 0.0 else 0.0


@njit(cache=True)
def t_fs_map(aw, F, om_grid, F_grid, T, k0, kw, kr):
    """T_fs magnitude from one direction's map at |omega| = aw and load F (|F_r| for a 2Q map, the
    signed F_r for a 4Q one; no floor, no adaptation): bilinear inside the grid; outside it eq. (3)
    (k0, kw, kr of the direction or quadrant) plus the map's offset from eq. (3) at the nearest grid
    point, that offset weighted by `_edge` (kept below the grid, faded out over one cell beyond it)."""
    signed = F_grid[0] < 0.0
    awc, wx = _edge(aw, om_grid, False)
    Fc, wy = _edge(F, F_grid, signed)
    if awc == aw and Fc == F:
        return bilinear(aw, F, om_grid, F_grid, T)
    off = bilinear(awc, Fc, om_grid, F_grid, T) - (k0 + kw * awc + kr * abs(Fc))
    return k0 + kw * aw + kr * abs(F) + wx * wy * off


@njit(cache=True)
def t_fs(omega, F, fp, k0p, k0n, om_grid, F_grid, T_pos, T_neg):
    """Static friction level T_fs(omega_rot, F_r) > 0 (Nm): eq. (3) or the 2Q/4Q map (`t_fs_map`,
    continued by eq. 3 of the direction or quadrant outside its grid).

    k0p / k0n are the offsets in use (they differ from fp when the adaptation of Fig. 13 runs); with
    the map, the adapted offset shifts the whole table of that direction by (k0 - fp[k0]).
    """
    if fp[FP_USE_MAP] > 0.5:
        aw = abs(omega)
        if F_grid[0] < 0.0:  # 4Q: the signed load, continued by the quadrant's eq. (3)
            if omega >= 0.0:
                q = FP_Q if F >= 0.0 else FP_Q + 9
            else:
                q = FP_Q + 3 if F >= 0.0 else FP_Q + 6
            T = t_fs_map(aw, F, om_grid, F_grid, T_pos if omega >= 0.0 else T_neg, fp[q], fp[q + 1], fp[q + 2])
        elif omega >= 0.0:
            T = t_fs_map(aw, abs(F), om_grid, F_grid, T_pos, fp[FP_K0P], fp[FP_KWP], fp[FP_KRP])
        else:
            T = t_fs_map(aw, abs(F), om_grid, F_grid, T_neg, fp[FP_K0N], fp[FP_KWN], fp[FP_KRN])
        T += (k0p - fp[FP_K0P]) if omega >= 0.0 else (k0n - fp[FP_K0N])
        return T if T > _T_FS_MIN else _T_FS_MIN
    return t_fs_linear(omega, F, k0p, k0n, fp[FP_KWP], fp[FP_KWN], fp[FP_KRP], fp[FP_KRN])


@njit(cache=True, inline="always")
def lugre_update(z, omega, Tfs, sigma0, sigma1_0, omega_sigma1, sigma2, dt):
    """One exact bristle step of eq. (2a) at constant omega and T_fs; returns (z_new, T_f) (eq. 2d)."""
    a = abs(omega) * sigma0 / Tfs
    adt = a * dt
    if adt < 1e-12:
        z_new = z + omega * dt
    else:
        z_ss = omega / a
        z_new = z_ss + (z - z_ss) * math.exp(-adt)
    zdot = (z_new - z) / dt
    r2 = (omega / omega_sigma1) ** 2
    T = sigma0 * z_new + sigma2 * omega
    if r2 < 60.0:              # eq. (2c); beyond, sigma1 < 1e-26 sigma1_0: the term is below rounding
        T += sigma1_0 * math.exp(-r2) * zdot
    return z_new, T


@njit(cache=True)
def lugre_step(z, omega, Tfs, fp, dt):
    """`lugre_update` with the parameters from the packed vector fp."""
    return lugre_update(z, omega, Tfs, fp[FP_S0], fp[FP_S10], fp[FP_WS1], fp[FP_S2], dt)


@njit(cache=True)
def lugre_kernel(omega, F_r, dt, fp, z0, om_grid, F_grid, T_pos, T_neg, T_f, z):
    """Whole-array LuGre run (eq. 2 with T_fs of eq. 3 / map): fills T_f[k] and z[k]; returns final z."""
    zk = z0
    k0p, k0n = fp[FP_K0P], fp[FP_K0N]
    kwp, kwn, krp, krn = fp[FP_KWP], fp[FP_KWN], fp[FP_KRP], fp[FP_KRN]
    s0, s10, ws1, s2 = fp[FP_S0], fp[FP_S10], fp[FP_WS1], fp[FP_S2]
    use_map = fp[FP_USE_MAP] > 0.5
    for k in range(omega.shape[0]):
        if use_map:
            Tfs = t_fs(omega[k], F_r[k], fp, k0p, k0n, om_grid, F_grid, T_pos, T_neg)
        else:
            Tfs = t_fs_linear(omega[k], F_r[k], k0p, k0n, kwp, kwn, krp, krn)
        zk, T_f[k] = lugre_update(zk, omega[k], Tfs, s0, s10, ws1, s2, dt)
        z[k] = zk
    return zk


# ---------------------------------------------------------------------------------------------------
# Python-side packing and array functions
_EMPTY1 = np.zeros(1)
_EMPTY2 = np.zeros((1, 1))


def friction_vector(params, source: str = "auto", **overrides: float) -> np.ndarray:
    """Pack EpsParams (friction, lugre, friction_map presence) into fp; `overrides` by FP_NAMES."""
    fr, lg = params.friction, params.lugre
    vals = {"k0_pos": fr.k0_pos, "k0_neg": fr.k0_neg, "kw_pos": fr.kw_pos, "kw_neg": fr.kw_neg,
            "kr_pos": fr.kr_pos, "kr_neg": fr.kr_neg, "sigma0": lg.sigma0, "sigma1_0": lg.sigma1_0,
            "omega_sigma1": lg.omega_sigma1, "sigma2": lg.sigma2}
    for k, v in overrides.items():
        if k not in vals:
            raise KeyError(f"unknown friction parameter {k!r} (known: {', '.join(FP_NAMES)})")
        vals[k] = float(v)
    fp = np.zeros(FP_LEN)
    for i, name in enumerate(FP_NAMES):
        fp[i] = vals[name]
    fp[FP_USE_MAP] = 1.0 if _use_map(params, source) else 0.0
    quads = params.friction_map.quadrants if params.friction_map is not None else None
    for i, q in enumerate(QUADRANTS):  # without a 4Q fit: the eq. (3) of the quadrant's direction
        d = "pos" if q in ("q1", "q4") else "neg"
        k = (quads[q].k0, quads[q].kw, quads[q].kr) if quads else (vals[f"k0_{d}"], vals[f"kw_{d}"], vals[f"kr_{d}"])
        fp[FP_Q + 3 * i:FP_Q + 3 * i + 3] = k
    return fp


def _use_map(params, source: str) -> bool:
    if source == "linear":
        return False
    if source == "map":
        if params.friction_map is None:
            from epsrig.errors import EpsrigError

            raise EpsrigError("friction_source = 'map' but the params file has no [friction_map]")
        return True
    if source == "auto":
        return params.friction_map is not None
    from epsrig.errors import EpsrigError

    raise EpsrigError(f"estimator.friction_source: {source!r} is not 'linear', 'map' or 'auto'")


def friction_maps(params, source: str = "auto"):
    """(om_grid, F_grid, T_pos, T_neg) float64 arrays of the 2Q map, or 1-element dummies when unused."""
    if not _use_map(params, source):
        return _EMPTY1, _EMPTY1, _EMPTY2, _EMPTY2
    m = params.friction_map
    om, F = np.asarray(m.omega, float), np.asarray(m.F, float)
    Tp, Tn = np.asarray(m.T_pos, float), np.asarray(m.T_neg, float)
    o1, o2 = np.argsort(om), np.argsort(F)
    return (np.ascontiguousarray(om[o1]), np.ascontiguousarray(F[o2]),
            np.ascontiguousarray(Tp[o1][:, o2]), np.ascontiguousarray(Tn[o1][:, o2]))


def static_friction_linear(omega, F_r, k0_pos, k0_neg, kw_pos, kw_neg, kr_pos, kr_neg):
    """Paper eq. (3): T_fs = k0± + kw±|omega_rot| + kr±|F_r| (+ for omega_rot >= 0). Arrays broadcast."""
    omega = np.asarray(omega, float)
    F = np.abs(np.asarray(F_r, float))
    aw = np.abs(omega)
    return np.where(omega >= 0.0, k0_pos + kw_pos * aw + kr_pos * F, k0_neg + kw_neg * aw + kr_neg * F)


def static_friction(omega, F_r, params, source: str = "auto") -> np.ndarray:
    """T_fs (Nm, > 0) from params: the 2Q map (bilinear, per direction) or eq. (3). Arrays broadcast."""
    om_b, F_b = np.broadcast_arrays(np.asarray(omega, float), np.asarray(F_r, float))
    fp = friction_vector(params, source)
    maps = friction_maps(params, source)
    out = np.empty(om_b.shape)
    _t_fs_array(om_b.ravel(), F_b.ravel(), fp, *maps, out.reshape(-1))
    return out


@njit(cache=True)
def _t_fs_array(omega, F, fp, om_grid, F_grid, T_pos, T_neg, out):
    for k in range(omega.shape[0]):
        out[k] = t_fs(omega[k], F[k], fp, fp[FP_K0P], fp[FP_K0N], om_grid, F_grid, T_pos, T_neg)


def lugre_run(omega, F_r, params, dt: float, *, z0: float = 0.0, source: str | None = None,
              return_z: bool = False, **overrides: float):
    """LuGre friction torque T_f (Nm) for a speed record omega (rad/s) and rack force F_r (N).

    `params`: EpsParams, or an already packed fp vector (then the linear eq. 3 is used unless
    fp[use_map] is set and the map arrays are passed via `maps=`). `source`: the static friction
    ("linear", "map", "auto"); default the params' `estimator.friction_source`, what the estimator
    uses (a map left in the file unused after `fit friction --with` stays unused here too).
    `overrides`: any of FP_NAMES, e.g.
    `lugre_run(w, F, p, 1e-3, sigma0=5.0, sigma1_0=0.05)` for simulation-error fits (identification/lugre_fit.py).
    For the tightest loop, pack once with `friction_vector` and call `lugre_kernel` directly.
    """
    maps = overrides.pop("maps", None)
    if isinstance(params, np.ndarray):
        fp = params.astype(float).copy()
        for k, v in overrides.items():
            fp[FP_NAMES.index(k)] = float(v)
        if maps is None:
            fp[FP_USE_MAP] = 0.0
            maps = (_EMPTY1, _EMPTY1, _EMPTY2, _EMPTY2)
    else:
        src = params.estimator.friction_source if source is None else source
        fp = friction_vector(params, src, **overrides)
        maps = friction_maps(params, src)
    omega = np.ascontiguousarray(omega, dtype=float)
    F = np.ascontiguousarray(np.broadcast_to(np.asarray(F_r, float), omega.shape))
    T_f = np.empty_like(omega)
    z = np.empty_like(omega)
    lugre_kernel(omega, F, float(dt), fp, float(z0), *maps, T_f, z)
    return (T_f, z) if return_z else T_f
