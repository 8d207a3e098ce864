"""The rack-force estimator of paper Fig. 8 as ONE compiled per-sample kernel (`_step`) used by both
the online `Estimator.step()` and the offline `estimate_log_arrays()` (which loops `_step` inside numba),
so the two give bit-identical results.

Per sample k (signals as read at tick k):
 1. time synchronisation: T_sen, T_em are delayed by `delay_torque`, omega_rot, phi_rot by
    `delay_speed` (ring buffer, linear interpolation for fractional samples) so that torque and speed
    refer to the same instant (the paper's sync block);
 2. T_1m = T_em_gain T_em + (i_pi/i_APA) T_sen (eq. 1a; T_em_gain = 1 + the motor's torque-gain
    error, identified by `fit friction` from preloads of both signs, 1 by default);
 3. acceleration: first-order low-pass (accel_cutoff) of the numerical derivative of omega_rot (eq. 4);
 4. friction model (eq. 2, T_fs from eq. 3 or the 2Q/4Q map) driven by the dead-zoned speed
    (|omega_rot| < dead_zone -> 0: the bristle state z does not drift on speed noise at standstill);
    the load in T_fs is the previous rack-force estimate (or the measured F_r in friction mode);
 5. standstill limiter eq. (4): if |omega_rot| < SP_A and |domega_rot| < SP_B:
    T_f = sign(T_f) min(|T_f|, |T_1m|); debounced (extension): only once the rotor has moved and the
    window has then held for `standstill_dwell` (a stick at a slow reversal, or while the load builds
    up at the start, is shorter); during that standstill the bristle state is frozen
    (`standstill_freeze`: real creep at constant load does not drift F_r_hat). dwell 0 = eq. (4);
 6. compensated input T_1m,c = T_1m - T_f_hat - T_extra (eq. 5b; T_extra = effect terms, Nm, motor
    side, same sign convention as T_f: J_1m domega = T_1m - F_r/i_APA - T_f - T_extra);
 7. LDO: x^-_k = A_d x_{k-1} + B_d u_{k-1}; x_k = x^-_k + K (y_k - C x^-_k) (eq. 11, discrete);
 8. output low-pass (output_cutoff) -> F_r_hat;
 9. optional error-injection adaptation of k0_pos / k0_neg (Fig. 13, see estimator/adaptation.py).

Friction re-configuration (Fig. 9, `mode="friction"`): with F_r measured, u = T_1m - F_r/i_APA - T_extra
and the observer's disturbance state is the friction torque T_f (output `T_f_obs`).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

from epsrig.errors import EpsrigError
from epsrig.numba_cache import bind_cache_to_sources
from estimator.friction import (
    FP_K0N,
    FP_K0P,
    FP_LEN,
    FP_S0,
    FP_S2,
    FP_S10,
    FP_USE_MAP,
    FP_WS1,
    friction_maps,
    friction_vector,
    lugre_update,
    t_fs,
    t_fs_linear,
)
from estimator.observer import MODE_FRICTION, MODE_RACK_FORCE, design_observer

# ---- config vector layout -----------------------------------------------------------------------
C_DT, C_MODE, C_FC, C_DZ, C_SPA, C_SPB, C_A_ACC, C_A_OUT = 0, 1, 2, 3, 4, 5, 6, 7
C_IPA, C_IPI, C_J, C_DLY_T, C_DLY_S = 8, 9, 10, 11, 12
C_ADAPT, C_TAU, C_AOMIN, C_AOMAX, C_ATSEN, C_AXR, C_K0MIN, C_K0MAX = 13, 14, 15, 16, 17, 18, 19, 20
C_LEAD = 21        # output lead (s), order-2 disturbance model only
C_DZA = 23         # half width of the creep play on the angle inside the dead zone (rad, 0 = off)
C_WSRC = 22        # speed of the friction path: 0 measured omega_rot, 1 observer omega, 2 observer angle rate
C_DWELL = 24       # standstill dwell (samples): the eq. (4) window must hold this long before the limiter acts
C_FREEZE = 25      # 1: bristles frozen (no creep play) while the debounced standstill holds
C_KTEM = 26        # T_em_gain: motor torque applied per reported T_em (eq. 1a)
C_AD = 27          # 16 entries, row-major A_d (4 x 4)
C_BD = C_AD + 16   # 4
C_K = C_BD + 4     # 8, row-major K (4 x 2)
C_FP = C_K + 8     # FP_LEN
C_MAP = C_FP + FP_LEN  # n_om, n_F, om grid, F grid, T_pos (n*m), T_neg (n*m)

# ---- state vector layout ------------------------------------------------------------------------
S_PHI, S_OMEGA, S_D, S_Z, S_U, S_OMEGA_PREV, S_ACC, S_FOUT = 0, 1, 2, 3, 4, 5, 6, 7
S_INIT, S_K, S_FFB, S_HEAD, S_K0P, S_K0N, S_DD, S_PHI_PREV, S_PLAY = 8, 9, 10, 11, 12, 13, 20, 21, 22
S_STILL = 23       # samples the eq. (4) standstill window has held without a break (debounce counter)
S_MOVED = 24       # 1 once the friction-path speed has left the standstill window (|w| >= SP_A)
S_LAST = 14        # 6 entries: last valid T_sen, T_em, omega, phi, F_meas, T_extra
S_RING = 26        # 4 * NRING: T_sen, T_em, omega, phi
NRING = 256        # power of two (index masks)
ST_LEN = S_RING + 4 * NRING

# ---- output vector layout -----------------------------------------------------------------------
OUT_NAMES = ("F_r_hat", "T_f_hat", "F_r_raw", "T_f_obs", "T_f_model", "z", "T_1m", "u", "omega_hat",
             "phi_hat", "domega_rot", "limiter", "k0_pos", "k0_neg", "adapt", "omega_sync", "phi_sync",
             "T_sen_sync", "F_r_rate")
(O_FHAT, O_TFHAT, O_FRAW, O_TFOBS, O_TFMOD, O_Z, O_T1M, O_U, O_OMH, O_PHH, O_ACC, O_LIM,
 O_K0P, O_K0N, O_ADAPT, O_OMS, O_PHS, O_TSS, O_DD) = range(len(OUT_NAMES))
N_OUT = len(OUT_NAMES)


@njit(cache=True, inline="always")
def _pick(v, last):
    """v, or the last valid value when v is NaN (scalar-only: no array refcounting in the loop)."""
    return last if v != v else v


@njit(cache=True, inline="always")
def _ring_index(head, delay):
    """Ring positions and weight of a (fractional) delay: value = (1-w) ring[i0] + w ring[i1]."""
    n0 = int(delay)            # delay >= 0: truncation is floor
    w = delay - n0
    return (head - n0) & (NRING - 1), (head - n0 - 1) & (NRING - 1), w   # NRING is a power of 2


@njit(cache=True)
def _step(st, cfg, T_sen, T_em, omega_m, phi_m, T_extra, F_meas, out, r):
    """One estimator sample (see module docstring). Updates st in place, writes column r of out.

    Only st, cfg and out are arrays; the helpers take scalars, so the compiled loop does no
    reference counting per sample."""
    # hold the last valid value of any NaN input (a sensor stream that has not updated)
    v0 = _pick(T_sen, st[S_LAST + 0])
    v1 = _pick(T_em, st[S_LAST + 1])
    v2 = _pick(omega_m, st[S_LAST + 2])
    v3 = _pick(phi_m, st[S_LAST + 3])
    Fm = _pick(F_meas, st[S_LAST + 4])
    Tx = _pick(T_extra, st[S_LAST + 5])
    st[S_LAST + 0] = v0
    st[S_LAST + 1] = v1
    st[S_LAST + 2] = v2
    st[S_LAST + 3] = v3
    st[S_LAST + 4] = Fm
    st[S_LAST + 5] = Tx
    mode = int(cfg[C_MODE])
    if st[S_INIT] < 0.5:
        if v0 != v0 or v1 != v1 or v2 != v2 or v3 != v3 or (mode == 1 and Fm != Fm):
            for i in range(N_OUT):
                out[i, r] = np.nan
            return
    if Tx != Tx:
        Tx = 0.0
    dt = cfg[C_DT]
    fs = 1.0 / dt
    i_APA = cfg[C_IPA]
    J = cfg[C_J]

    # 1. time synchronisation (ring buffer, linear interpolation for fractional delays)
    head = int(st[S_HEAD])
    if st[S_INIT] < 0.5:
        for j in range(NRING):
            st[S_RING + j] = v0
            st[S_RING + NRING + j] = v1
            st[S_RING + 2 * NRING + j] = v2
            st[S_RING + 3 * NRING + j] = v3
    head = (head + 1) & (NRING - 1)
    st[S_HEAD] = head
    st[S_RING + head] = v0
    st[S_RING + NRING + head] = v1
    st[S_RING + 2 * NRING + head] = v2
    st[S_RING + 3 * NRING + head] = v3
    ia, ib, wt = _ring_index(head, cfg[C_DLY_T])
    Ts = (1.0 - wt) * st[S_RING + ia] + wt * st[S_RING + ib]
    Te = (1.0 - wt) * st[S_RING + NRING + ia] + wt * st[S_RING + NRING + ib]
    ia, ib, ws = _ring_index(head, cfg[C_DLY_S])
    om = (1.0 - ws) * st[S_RING + 2 * NRING + ia] + ws * st[S_RING + 2 * NRING + ib]
    ph = (1.0 - ws) * st[S_RING + 3 * NRING + ia] + ws * st[S_RING + 3 * NRING + ib]

    # 2. eq. (1a)
    T1m = cfg[C_KTEM] * Te + (cfg[C_IPI] / i_APA) * Ts
    init = st[S_INIT] < 0.5
    if init:
        st[S_PHI] = ph
        st[S_OMEGA] = om
        st[S_D] = i_APA * (T1m - Tx) if mode == MODE_RACK_FORCE else T1m - Fm / i_APA - Tx
        st[S_DD] = 0.0
        st[S_U] = 0.0 if mode == MODE_RACK_FORCE else st[S_D]
        st[S_FOUT] = st[S_D]
        st[S_FFB] = st[S_D]
        st[S_Z] = 0.0
        st[S_K0P] = cfg[C_FP + FP_K0P]
        st[S_K0N] = cfg[C_FP + FP_K0N]
        st[S_INIT] = 1.0
        st[S_K] = 0.0

    # 3. LDO (eq. 11, discrete): prediction with the previous input u_{k-1}, correction with y_k.
    #    The input of this sample, u_k, only enters the next prediction, so the friction model below
    #    may use this sample's filtered speed without an algebraic loop.
    x0 = st[S_PHI]
    x1 = st[S_OMEGA]
    x2 = st[S_D]
    x3 = st[S_DD]
    up = st[S_U]
    a = C_AD
    b = C_BD
    if not init:
        p0 = cfg[a + 0] * x0 + cfg[a + 1] * x1 + cfg[a + 2] * x2 + cfg[a + 3] * x3 + cfg[b + 0] * up
        p1 = cfg[a + 4] * x0 + cfg[a + 5] * x1 + cfg[a + 6] * x2 + cfg[a + 7] * x3 + cfg[b + 1] * up
        p2 = cfg[a + 8] * x0 + cfg[a + 9] * x1 + cfg[a + 10] * x2 + cfg[a + 11] * x3 + cfg[b + 2] * up
        p3 = cfg[a + 12] * x0 + cfg[a + 13] * x1 + cfg[a + 14] * x2 + cfg[a + 15] * x3 + cfg[b + 3] * up
        e0 = ph - p0
        e1 = om - p1
        k = C_K
        x0 = p0 + cfg[k + 0] * e0 + cfg[k + 1] * e1
        x1 = p1 + cfg[k + 2] * e0 + cfg[k + 3] * e1
        x2 = p2 + cfg[k + 4] * e0 + cfg[k + 5] * e1
        x3 = p3 + cfg[k + 6] * e0 + cfg[k + 7] * e1
    st[S_PHI] = x0
    st[S_OMEGA] = x1
    st[S_D] = x2
    st[S_DD] = x3
    st[S_K] += 1.0

    # 4. output low-pass (and the order-2 lead that re-synchronises with the load cell)
    fout = st[S_FOUT] + cfg[C_A_OUT] * (x2 + cfg[C_LEAD] * x3 - st[S_FOUT])
    st[S_FOUT] = fout

    # 5. speed for the friction path: measured (paper) or the observer's filtered speed
    if cfg[C_WSRC] > 1.5:
        w = (x0 - st[S_PHI_PREV]) * fs if not init else x1
    elif cfg[C_WSRC] > 0.5:
        w = x1
    else:
        w = om
    st[S_PHI_PREV] = x0
    if init:
        st[S_OMEGA_PREV] = w
        st[S_ACC] = 0.0
    acc = st[S_ACC] + cfg[C_A_ACC] * ((w - st[S_OMEGA_PREV]) * fs - st[S_ACC])
    st[S_ACC] = acc
    st[S_OMEGA_PREV] = w

    # 6. friction model (eq. 2) on the dead-zoned speed; load = current rack-force estimate
    # dead zone: |w| < dead_zone feeds zero speed to eq. (2a), so z does not drift on speed noise.
    # With creep_play > 0 the bristles still follow real creep inside the dead zone: the friction
    # model sees the rate of a play operator (backlash of half width creep_play) on the observer
    # angle, which ignores angle noise inside the band but passes real displacement (pre-sliding:
    # z ~ displacement). Outside the dead zone the play is reset onto the angle.
    if abs(w) < cfg[C_SPA] and abs(acc) < cfg[C_SPB]:
        st[S_STILL] += 1.0
    else:
        st[S_STILL] = 0.0
        if abs(w) >= cfg[C_SPA]:
            st[S_MOVED] = 1.0
    if cfg[C_DWELL] > 0.0:
        still = st[S_STILL] > cfg[C_DWELL] and st[S_MOVED] > 0.5
    else:
        still = st[S_STILL] > 0.0
    om_fm = w
    play = st[S_PLAY]
    if init:
        play = x0
    if still and cfg[C_FREEZE] > 0.5:
        om_fm = 0.0
        play = x0
    elif abs(w) < cfg[C_DZ]:
        om_fm = 0.0
        dlt = cfg[C_DZA]
        if dlt > 0.0:
            if x0 - play > dlt:
                om_fm = (x0 - dlt - play) * fs
                play = x0 - dlt
            elif play - x0 > dlt:
                om_fm = (x0 + dlt - play) * fs
                play = x0 + dlt
    else:
        play = x0
    st[S_PLAY] = play
    F_load = fout if mode == MODE_RACK_FORCE else Fm
    f = C_FP
    if cfg[f + FP_USE_MAP] > 0.5:
        Tfs = _t_fs_map_cfg(cfg, om_fm, F_load, st[S_K0P], st[S_K0N])
    else:
        Tfs = t_fs_linear(om_fm, F_load, st[S_K0P], st[S_K0N], cfg[f + 2], cfg[f + 3], cfg[f + 4],
                          cfg[f + 5])
    z, Tf_model = lugre_update(st[S_Z], om_fm, Tfs, cfg[f + FP_S0], cfg[f + FP_S10], cfg[f + FP_WS1],
                               cfg[f + FP_S2], dt)
    st[S_Z] = z

    # 7. standstill limiter, eq. (4), debounced (`still` above): it acts only once the rotor has moved
    #    and the window |w| < SP_A, |dw| < SP_B has then held for `standstill_dwell` (C_DWELL samples;
    #    0 = eq. (4) as printed). Sticks at sine reversals (0.1-0.5 s) and the load build-up at the start
    #    of a run are shorter / come before any motion; there friction holds a changing load and
    #    |T_f| > |T_1m| is real. A true standstill (Fig. 12) lasts seconds.
    Tf = Tf_model
    lim = 0.0
    if still:
        lim = 1.0
        aT = abs(T1m)
        if abs(Tf) > aT:
            Tf = aT if Tf > 0.0 else -aT
    if cfg[C_FC] < 0.5:
        Tf = 0.0

    # 8. observer input of this sample (eq. 5b), used by the next prediction
    if mode == MODE_RACK_FORCE:
        u = T1m - Tf - Tx
    else:
        u = T1m - Fm / i_APA - Tx
    st[S_U] = u

    if mode == MODE_RACK_FORCE:
        st[S_FFB] = fout
        out[O_FHAT, r] = fout
        out[O_TFHAT, r] = Tf
        out[O_TFOBS, r] = np.nan
    else:
        out[O_FHAT, r] = Fm
        out[O_TFHAT, r] = fout
        out[O_TFOBS, r] = fout

    # 9. error-injection adaptation (Fig. 13): direction-gated integrators on k0_pos / k0_neg
    ad = 0.0
    if cfg[C_ADAPT] > 0.5:
        aom = abs(w)
        if (aom >= cfg[C_AOMIN] and aom <= cfg[C_AOMAX] and abs(Ts) <= cfg[C_ATSEN]
                and abs(ph / i_APA) <= cfg[C_AXR] and w * z > 0.0):
            err = (T1m - Tx - J * acc) - Tf_model
            if w > 0.0:
                ad = 1.0
                k0 = st[S_K0P] + err * dt / cfg[C_TAU]
                st[S_K0P] = min(max(k0, cfg[C_K0MIN]), cfg[C_K0MAX])
            else:
                ad = -1.0
                k0 = st[S_K0N] - err * dt / cfg[C_TAU]
                st[S_K0N] = min(max(k0, cfg[C_K0MIN]), cfg[C_K0MAX])

    out[O_FRAW, r] = x2
    out[O_TFMOD, r] = Tf_model
    out[O_Z, r] = z
    out[O_T1M, r] = T1m
    out[O_U, r] = u
    out[O_OMH, r] = x1
    out[O_PHH, r] = x0
    out[O_ACC, r] = acc
    out[O_LIM, r] = lim
    out[O_K0P, r] = st[S_K0P]
    out[O_K0N, r] = st[S_K0N]
    out[O_ADAPT, r] = ad
    out[O_OMS, r] = om
    out[O_PHS, r] = ph
    out[O_TSS, r] = Ts
    out[O_DD, r] = x3


@njit(cache=True)
def _run(st, cfg, T_sen, T_em, omega, phi, T_extra, F_meas, out):
    """Offline: the same `_step` over whole arrays; out has shape (N_OUT, n)."""
    for k in range(T_sen.shape[0]):
        _step(st, cfg, T_sen[k], T_em[k], omega[k], phi[k], T_extra[k], F_meas[k], out, k)


@njit(cache=True, inline="always")
def _t_fs_map_cfg(cfg, omega, F, k0p, k0n):
    """T_fs from the 2Q/4Q map stored in cfg (only called when a map is in use)."""
    fp, om_grid, F_grid, T_pos, T_neg = cfg_views(cfg)
    return t_fs(omega, F, fp, k0p, k0n, om_grid, F_grid, T_pos, T_neg)


@njit(cache=True, inline="always")
def cfg_views(cfg):
    """(fp, om_grid, F_grid, T_pos, T_neg): views of the friction vector and the map in cfg."""
    fp = cfg[C_FP:C_FP + FP_LEN]
    n_om = int(cfg[C_MAP])
    n_F = int(cfg[C_MAP + 1])
    p = C_MAP + 2
    om_grid = cfg[p:p + n_om]
    p += n_om
    F_grid = cfg[p:p + n_F]
    p += n_F
    T_pos = cfg[p:p + n_om * n_F].reshape((n_om, n_F))
    p += n_om * n_F
    T_neg = cfg[p:p + n_om * n_F].reshape((n_om, n_F))
    return fp, om_grid, F_grid, T_pos, T_neg


@njit(cache=True)
def _rts(Ad, Bd, G, u, xf, xs):
    """Steady-state RTS backward pass: xs[k] = xf[k] + G (xs[k+1] - A_d xf[k] - B_d u[k])."""
    n = xf.shape[0]
    m = xf.shape[1]
    d = np.empty(m)
    for i in range(m):
        xs[n - 1, i] = xf[n - 1, i]
    for k in range(n - 2, -1, -1):
        for i in range(m):
            pred = Bd[i] * u[k]
            for j in range(m):
                pred += Ad[i, j] * xf[k, j]
            d[i] = xs[k + 1, i] - pred
        for i in range(m):
            acc = xf[k, i]
            for j in range(m):
                acc += G[i, j] * d[j]
            xs[k, i] = acc


# ---------------------------------------------------------------------------------------------------
def _lp_alpha(cutoff_hz: float, fs: float) -> float:
    """Exact discretisation of a first-order low-pass: alpha = 1 - exp(-2 pi f_c / fs); 0 Hz -> 1 (off)."""
    return 1.0 if cutoff_hz <= 0 else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz / fs)


def build_config(params, fs: float | None = None, fc: bool = True, mode: str = "rack_force",
                 adapt: bool | None = None, settings=None):
    """Pack EpsParams (+ its [estimator] settings) into the kernel's config vector; returns (cfg, design)."""
    s = settings if settings is not None else params.estimator
    fs = float(fs if fs is not None else s.fs)
    m = {"rack_force": MODE_RACK_FORCE, "friction": MODE_FRICTION}.get(mode)
    if m is None:
        raise EpsrigError(f"estimator mode {mode!r} is not 'rack_force' or 'friction'")
    me = params.mechanics
    design = design_observer(me.J_1m, me.i_APA, fs, s.sigma_phi, s.sigma_omega, s.sigma_T, s.q_F, m,
                             s.disturbance_order, s.q_dF)
    fp = friction_vector(params, s.friction_source)
    om_g, F_g, Tp, Tn = friction_maps(params, s.friction_source)
    for name, d in (("delay_torque", s.delay_torque), ("delay_speed", s.delay_speed)):
        if d * fs > NRING - 2:
            raise EpsrigError(f"estimator.{name} = {d} s exceeds the sync buffer ({(NRING - 2) / fs} s)")
    ad = s.adaptation
    head = np.zeros(C_AD)
    head[C_DT] = 1.0 / fs
    head[C_MODE] = m
    head[C_FC] = 1.0 if fc else 0.0
    head[C_DZ] = s.dead_zone
    head[C_DZA] = s.creep_play
    head[C_SPA] = s.SP_A
    head[C_SPB] = s.SP_B
    head[C_DWELL] = s.standstill_dwell * fs
    head[C_FREEZE] = 1.0 if s.standstill_freeze else 0.0
    head[C_A_ACC] = _lp_alpha(s.accel_cutoff, fs)
    head[C_A_OUT] = _lp_alpha(s.output_cutoff, fs)
    head[C_IPA] = me.i_APA
    head[C_IPI] = me.i_pi
    head[C_J] = me.J_1m
    head[C_KTEM] = me.T_em_gain
    head[C_DLY_T] = s.delay_torque * fs
    head[C_DLY_S] = s.delay_speed * fs
    head[C_ADAPT] = 1.0 if (ad.enable if adapt is None else adapt) else 0.0
    head[C_TAU] = ad.tau
    head[C_AOMIN] = ad.omega_min
    head[C_AOMAX] = ad.omega_max
    head[C_ATSEN] = ad.T_sen_max
    head[C_AXR] = ad.x_r_max
    head[C_K0MIN] = ad.k0_min
    head[C_K0MAX] = ad.k0_max
    head[C_LEAD] = s.output_lead if s.disturbance_order == 2 else 0.0
    srcs = {"measured": 0.0, "observer": 1.0, "angle": 2.0}
    if s.friction_speed not in srcs:
        raise EpsrigError(f"estimator.friction_speed: {s.friction_speed!r} is not one of {', '.join(srcs)}")
    head[C_WSRC] = srcs[s.friction_speed]
    cfg = np.concatenate([head, design.Ad.ravel(), design.Bd.ravel(), design.K.ravel(), fp,
                          [float(om_g.size), float(F_g.size)], om_g, F_g, Tp.ravel(), Tn.ravel()])
    assert cfg[C_FP + FP_K0P] == fp[FP_K0P]
    return np.ascontiguousarray(cfg), design


class Estimator:
    """Online rack-force estimator (paper Fig. 8): one `step()` per tick.

        est = Estimator(params, fs=1000.0, fc=True)
        F_r_hat, T_f_hat = est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=0.0)

    `params`: EpsParams (its `[estimator]` section gives the settings unless `settings=` is passed).
    `fc=False` switches friction compensation off (T_f_hat = 0). `mode="friction"` is the Fig. 9
    re-configuration: pass the measured `F_r=` to step(); it returns (F_r, T_f_obs).
    `adapt=True` runs the error-injection adaptation of k0± (Fig. 13). `est.last` holds all kernel
    outputs of the last step (names in `OUT_NAMES`: F_r_raw, T_f_model, z, T_1m, u, k0_pos, ...).
    Inputs may be NaN (a stream without update yet): the last valid value is held; outputs are NaN
    until every needed input has been seen once.
    """

    def __init__(self, params, fs: float | None = None, fc: bool = True, mode: str = "rack_force",
                 adapt: bool | None = None, settings=None):
        self.params = params
        self.cfg, self.design = build_config(params, fs, fc, mode, adapt, settings)
        self.fs = 1.0 / self.cfg[C_DT]
        self.fc = fc
        self.mode = mode
        self.reset()

    def reset(self) -> None:
        self.st = np.zeros(ST_LEN)
        self.st[S_LAST:S_LAST + 6] = np.nan
        self._out = np.full((N_OUT, 1), np.nan)
        self.last = self._out[:, 0]

    def step(self, T_sen: float, T_em: float, omega_rot: float, phi_rot: float, T_extra: float = 0.0,
             F_r: float = math.nan) -> tuple[float, float]:
        """One sample: returns (F_r_hat (N), T_f_hat (Nm)); see the class docstring."""
        out = self.last
        _step(self.st, self.cfg, float(T_sen), float(T_em), float(omega_rot), float(phi_rot),
              float(T_extra), float(F_r), self._out, 0)
        return float(out[0]), float(out[1])

    def output(self, name: str) -> float:
        """A named kernel output of the last step (see OUT_NAMES)."""
        return float(self.last[OUT_NAMES.index(name)])

    @property
    def k0(self) -> tuple[float, float]:
        """(k0_pos, k0_neg) in use (adapted when adapt=True)."""
        return float(self.st[S_K0P]), float(self.st[S_K0N])


# the step kernel holds the friction kernels it calls: its cache must follow estimator/friction.py too
bind_cache_to_sources((_step, _run, _t_fs_map_cfg, cfg_views, _rts), ("core.py", "friction.py"),
                      os.path.dirname(os.path.abspath(__file__)))
