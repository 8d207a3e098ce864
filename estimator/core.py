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
    FP_KRN,
    FP_KRP,
    FP_KWN,
    FP_KWP,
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
from estimator.layout import CFG_LAYOUT, N_LAST, N_OUT, NRING, OUT_NAMES, ST_LEN, Cfg, Out, State, pack
from estimator.observer import MODE_FRICTION, MODE_RACK_FORCE, design_observer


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
    v0 = _pick(T_sen, st[State.last + 0])  # the `last` block: T_sen, T_em, omega, phi, F_meas, T_extra
    v1 = _pick(T_em, st[State.last + 1])
    v2 = _pick(omega_m, st[State.last + 2])
    v3 = _pick(phi_m, st[State.last + 3])
    Fm = _pick(F_meas, st[State.last + 4])
    Tx = _pick(T_extra, st[State.last + 5])
    st[State.last + 0] = v0
    st[State.last + 1] = v1
    st[State.last + 2] = v2
    st[State.last + 3] = v3
    st[State.last + 4] = Fm
    st[State.last + 5] = Tx
    mode = int(cfg[Cfg.mode])
    if st[State.init] < 0.5:
        if v0 != v0 or v1 != v1 or v2 != v2 or v3 != v3 or (mode == 1 and Fm != Fm):
            for i in range(N_OUT):
                out[i, r] = np.nan
            return
    if Tx != Tx:
        Tx = 0.0
    dt = cfg[Cfg.dt]
    fs = 1.0 / dt
    i_APA = cfg[Cfg.i_APA]
    J = cfg[Cfg.J_1m]

    # 1. time synchronisation (ring buffer, linear interpolation for fractional delays)
    head = int(st[State.head])
    if st[State.init] < 0.5:
        for j in range(NRING):
            st[State.ring + j] = v0
            st[State.ring + NRING + j] = v1
            st[State.ring + 2 * NRING + j] = v2
            st[State.ring + 3 * NRING + j] = v3
    head = (head + 1) & (NRING - 1)
    st[State.head] = head
    st[State.ring + head] = v0
    st[State.ring + NRING + head] = v1
    st[State.ring + 2 * NRING + head] = v2
    st[State.ring + 3 * NRING + head] = v3
    ia, ib, wt = _ring_index(head, cfg[Cfg.delay_torque])
    Ts = (1.0 - wt) * st[State.ring + ia] + wt * st[State.ring + ib]
    Te = (1.0 - wt) * st[State.ring + NRING + ia] + wt * st[State.ring + NRING + ib]
    ia, ib, ws = _ring_index(head, cfg[Cfg.delay_speed])
    om = (1.0 - ws) * st[State.ring + 2 * NRING + ia] + ws * st[State.ring + 2 * NRING + ib]
    ph = (1.0 - ws) * st[State.ring + 3 * NRING + ia] + ws * st[State.ring + 3 * NRING + ib]

    # 2. eq. (1a)
    T1m = cfg[Cfg.T_em_gain] * Te + (cfg[Cfg.i_pi] / i_APA) * Ts
    init = st[State.init] < 0.5
    if init:
        st[State.phi] = ph
        st[State.omega] = om
        st[State.d] = i_APA * (T1m - Tx) if mode == MODE_RACK_FORCE else T1m - Fm / i_APA - Tx
        st[State.dd] = 0.0
        st[State.u] = 0.0 if mode == MODE_RACK_FORCE else st[State.d]
        st[State.fout] = st[State.d]
        st[State.ffb] = st[State.d]
        st[State.z] = 0.0
        st[State.k0_pos] = cfg[Cfg.fp + FP_K0P]
        st[State.k0_neg] = cfg[Cfg.fp + FP_K0N]
        st[State.init] = 1.0
        st[State.k] = 0.0

    # 3. LDO (eq. 11, discrete): prediction with the previous input u_{k-1}, correction with y_k.
    #    The input of this sample, u_k, only enters the next prediction, so the friction model below
    #    may use this sample's filtered speed without an algebraic loop.
    x0 = st[State.phi]
    x1 = st[State.omega]
    x2 = st[State.d]
    x3 = st[State.dd]
    up = st[State.u]
    a = Cfg.A_d
    b = Cfg.B_d
    if not init:
        p0 = cfg[a + 0] * x0 + cfg[a + 1] * x1 + cfg[a + 2] * x2 + cfg[a + 3] * x3 + cfg[b + 0] * up
        p1 = cfg[a + 4] * x0 + cfg[a + 5] * x1 + cfg[a + 6] * x2 + cfg[a + 7] * x3 + cfg[b + 1] * up
        p2 = cfg[a + 8] * x0 + cfg[a + 9] * x1 + cfg[a + 10] * x2 + cfg[a + 11] * x3 + cfg[b + 2] * up
        p3 = cfg[a + 12] * x0 + cfg[a + 13] * x1 + cfg[a + 14] * x2 + cfg[a + 15] * x3 + cfg[b + 3] * up
        e0 = ph - p0
        e1 = om - p1
        k = Cfg.K
        x0 = p0 + cfg[k + 0] * e0 + cfg[k + 1] * e1
        x1 = p1 + cfg[k + 2] * e0 + cfg[k + 3] * e1
        x2 = p2 + cfg[k + 4] * e0 + cfg[k + 5] * e1
        x3 = p3 + cfg[k + 6] * e0 + cfg[k + 7] * e1
    st[State.phi] = x0
    st[State.omega] = x1
    st[State.d] = x2
    st[State.dd] = x3
    st[State.k] += 1.0

    # 4. output low-pass (and the order-2 lead that re-synchronises with the load cell)
    fout = st[State.fout] + cfg[Cfg.a_out] * (x2 + cfg[Cfg.output_lead] * x3 - st[State.fout])
    st[State.fout] = fout

    # 5. speed for the friction path: measured (paper) or the observer's filtered speed
    if cfg[Cfg.friction_speed] > 1.5:
        w = (x0 - st[State.phi_prev]) * fs if not init else x1
    elif cfg[Cfg.friction_speed] > 0.5:
        w = x1
    else:
        w = om
    st[State.phi_prev] = x0
    if init:
        st[State.omega_prev] = w
        st[State.acc] = 0.0
    acc = st[State.acc] + cfg[Cfg.a_acc] * ((w - st[State.omega_prev]) * fs - st[State.acc])
    st[State.acc] = acc
    st[State.omega_prev] = w

    # 6. friction model (eq. 2) on the dead-zoned speed; load = current rack-force estimate
    # dead zone: |w| < dead_zone feeds zero speed to eq. (2a), so z does not drift on speed noise.
    # With creep_play > 0 the bristles still follow real creep inside the dead zone: the friction
    # model sees the rate of a play operator (backlash of half width creep_play) on the observer
    # angle, which ignores angle noise inside the band but passes real displacement (pre-sliding:
    # z ~ displacement). Outside the dead zone the play is reset onto the angle.
    if abs(w) < cfg[Cfg.SP_A] and abs(acc) < cfg[Cfg.SP_B]:
        st[State.still] += 1.0
    else:
        st[State.still] = 0.0
        if abs(w) >= cfg[Cfg.SP_A]:
            st[State.moved] = 1.0
    if cfg[Cfg.standstill_dwell] > 0.0:
        still = st[State.still] > cfg[Cfg.standstill_dwell] and st[State.moved] > 0.5
    else:
        still = st[State.still] > 0.0
    om_fm = w
    play = st[State.play]
    if init:
        play = x0
    if still and cfg[Cfg.standstill_freeze] > 0.5:
        om_fm = 0.0
        play = x0
    elif abs(w) < cfg[Cfg.dead_zone]:
        om_fm = 0.0
        dlt = cfg[Cfg.creep_play]
        if dlt > 0.0:
            if x0 - play > dlt:
                om_fm = (x0 - dlt - play) * fs
                play = x0 - dlt
            elif play - x0 > dlt:
                om_fm = (x0 + dlt - play) * fs
                play = x0 + dlt
    else:
        play = x0
    st[State.play] = play
    F_load = fout if mode == MODE_RACK_FORCE else Fm
    f = Cfg.fp
    if cfg[f + FP_USE_MAP] > 0.5:
        Tfs = _t_fs_map_cfg(cfg, om_fm, F_load, st[State.k0_pos], st[State.k0_neg])
    else:
        Tfs = t_fs_linear(om_fm, F_load, st[State.k0_pos], st[State.k0_neg], cfg[f + FP_KWP], cfg[f + FP_KWN], cfg[f + FP_KRP],
                          cfg[f + FP_KRN])
    z, Tf_model = lugre_update(st[State.z], om_fm, Tfs, cfg[f + FP_S0], cfg[f + FP_S10], cfg[f + FP_WS1],
                               cfg[f + FP_S2], dt)
    st[State.z] = z

    # 7. standstill limiter, eq. (4), debounced (`still` above): it acts only once the rotor has moved
    #    and the window |w| < SP_A, |dw| < SP_B has then held for `standstill_dwell` (Cfg.standstill_dwell samples;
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
    if cfg[Cfg.fc] < 0.5:
        Tf = 0.0

    # 8. observer input of this sample (eq. 5b), used by the next prediction
    if mode == MODE_RACK_FORCE:
        u = T1m - Tf - Tx
    else:
        u = T1m - Fm / i_APA - Tx
    st[State.u] = u

    if mode == MODE_RACK_FORCE:
        st[State.ffb] = fout
        out[Out.F_r_hat, r] = fout
        out[Out.T_f_hat, r] = Tf
        out[Out.T_f_obs, r] = np.nan
    else:
        out[Out.F_r_hat, r] = Fm
        out[Out.T_f_hat, r] = fout
        out[Out.T_f_obs, r] = fout

    # 9. error-injection adaptation (Fig. 13): direction-gated integrators on k0_pos / k0_neg
    ad = 0.0
    if cfg[Cfg.adapt] > 0.5:
        aom = abs(w)
        if (aom >= cfg[Cfg.omega_min] and aom <= cfg[Cfg.omega_max] and abs(Ts) <= cfg[Cfg.T_sen_max]
                and abs(ph / i_APA) <= cfg[Cfg.x_r_max] and w * z > 0.0):
            err = (T1m - Tx - J * acc) - Tf_model
            if w > 0.0:
                ad = 1.0
                k0 = st[State.k0_pos] + err * dt / cfg[Cfg.tau]
                st[State.k0_pos] = min(max(k0, cfg[Cfg.k0_min]), cfg[Cfg.k0_max])
            else:
                ad = -1.0
                k0 = st[State.k0_neg] - err * dt / cfg[Cfg.tau]
                st[State.k0_neg] = min(max(k0, cfg[Cfg.k0_min]), cfg[Cfg.k0_max])

    out[Out.F_r_raw, r] = x2
    out[Out.T_f_model, r] = Tf_model
    out[Out.z, r] = z
    out[Out.T_1m, r] = T1m
    out[Out.u, r] = u
    out[Out.omega_hat, r] = x1
    out[Out.phi_hat, r] = x0
    out[Out.domega_rot, r] = acc
    out[Out.limiter, r] = lim
    out[Out.k0_pos, r] = st[State.k0_pos]
    out[Out.k0_neg, r] = st[State.k0_neg]
    out[Out.adapt, r] = ad
    out[Out.omega_sync, r] = om
    out[Out.phi_sync, r] = ph
    out[Out.T_sen_sync, r] = Ts
    out[Out.F_r_rate, r] = x3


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
    fp = cfg[Cfg.fp:Cfg.fp + FP_LEN]
    n_om = int(cfg[Cfg.map])
    n_F = int(cfg[Cfg.map + 1])
    p = Cfg.map + 2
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
    srcs = {"measured": 0.0, "observer": 1.0, "angle": 2.0}
    if s.friction_speed not in srcs:
        raise EpsrigError(f"estimator.friction_speed: {s.friction_speed!r} is not one of {', '.join(srcs)}")
    ad = s.adaptation
    cfg = pack(CFG_LAYOUT, {
        "dt": 1.0 / fs, "mode": m, "fc": 1.0 if fc else 0.0, "dead_zone": s.dead_zone, "SP_A": s.SP_A,
        "SP_B": s.SP_B, "a_acc": _lp_alpha(s.accel_cutoff, fs), "a_out": _lp_alpha(s.output_cutoff, fs),
        "i_APA": me.i_APA, "i_pi": me.i_pi, "J_1m": me.J_1m, "T_em_gain": me.T_em_gain,
        "delay_torque": s.delay_torque * fs, "delay_speed": s.delay_speed * fs,
        "adapt": 1.0 if (ad.enable if adapt is None else adapt) else 0.0, "tau": ad.tau,
        "omega_min": ad.omega_min, "omega_max": ad.omega_max, "T_sen_max": ad.T_sen_max, "x_r_max": ad.x_r_max,
        "k0_min": ad.k0_min, "k0_max": ad.k0_max,
        "output_lead": s.output_lead if s.disturbance_order == 2 else 0.0,
        "friction_speed": srcs[s.friction_speed], "creep_play": s.creep_play,
        "standstill_dwell": s.standstill_dwell * fs, "standstill_freeze": 1.0 if s.standstill_freeze else 0.0,
        "A_d": design.Ad.ravel(), "B_d": design.Bd.ravel(), "K": design.K.ravel(), "fp": fp,
        "map": np.concatenate([[float(om_g.size), float(F_g.size)], om_g, F_g, Tp.ravel(), Tn.ravel()]),
    })
    return np.ascontiguousarray(cfg), design


def initial_state() -> np.ndarray:
    """The kernel's state before the first sample: no input seen yet (the last valid ones NaN)."""
    st = np.zeros(ST_LEN)
    st[State.last:State.last + N_LAST] = np.nan
    return st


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
        self.fs = 1.0 / self.cfg[Cfg.dt]
        self.fc = fc
        self.mode = mode
        self.reset()

    def reset(self) -> None:
        self.st = initial_state()
        self._out = np.full((N_OUT, 1), np.nan)
        self.last = self._out[:, 0]

    def step(self, T_sen: float, T_em: float, omega_rot: float, phi_rot: float, T_extra: float = 0.0,
             F_r: float = math.nan) -> tuple[float, float]:
        """One sample: returns (F_r_hat (N), T_f_hat (Nm)); see the class docstring."""
        out = self._out  # (N_OUT, 1), C order: item(0) and item(1) are the first two outputs
        _step(self.st, self.cfg, float(T_sen), float(T_em), float(omega_rot), float(phi_rot),
              float(T_extra), float(F_r), out, 0)
        return out.item(0), out.item(1)  # F_r_hat, T_f_hat

    def output(self, name: str) -> float:
        """A named kernel output of the last step (see OUT_NAMES)."""
        return float(self.last[OUT_NAMES.index(name)])

    @property
    def k0(self) -> tuple[float, float]:
        """(k0_pos, k0_neg) in use (adapted when adapt=True)."""
        return float(self.st[State.k0_pos]), float(self.st[State.k0_neg])


# the step kernel holds the friction kernels it calls and the layouts' indices as constants: its cache
# must follow estimator/friction.py and estimator/layout.py too
bind_cache_to_sources((_step, _run, _t_fs_map_cfg, cfg_views, _rts), ("core.py", "friction.py", "layout.py"),
                      os.path.dirname(os.path.abspath(__file__)))
