"""The params' effects in the online estimator of a run: the derived signals of `derived.derive`
computed one tick at a time (causal filter states kept here), and `EffectEstimator`, the
estimator the engine ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .derived import TAU_DERIV, TAU_GAP, TAU_SLOW, presliding_angle
from .loader import entries_of
from .offline import apply_effect_params
from .signals import EFFECT_INPUTS, TickSignals, tick_signals


class OnlineEffects:
    """Per-sample T_extra for the online estimator (procedure engine): the same formulas as
    `derive()` + the effects' `estimator_term`, with the causal filter states kept here.

        fx = OnlineEffects(params)          # None-cost when params.effects is empty (fx.active False)
        T_extra = fx.step(t, tick_signals(rd), F_r=F_r_hat_prev)
        F_r_hat, T_f_hat = est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=T_extra)
    `signals`: the tick's values by name (the EFFECT_INPUTS ones are read; others are ignored, as offline);
    the measured F_r among them is not used: load-dependent terms see `F_r` (the estimate).
    Use `apply_effect_params(params)` for the Estimator itself (inertia_error changes J_1m).
    After `step`, `fx.corrections` holds corrected inputs (e.g. {"omega_rot": ...} for a late speed)
    to pass to `est.step` instead of the raw ones."""

    def __init__(self, params, fs: float = 1000.0):
        self.entries = entries_of(params)
        self.active = bool(self.entries)
        self.mech = params.mechanics
        self.params = params
        self.dt = 1.0 / fs
        self.a = math.exp(-self.dt / TAU_DERIV)
        self.a_gap = math.exp(-self.dt / TAU_GAP)
        self.a_slow = math.exp(-self.dt / TAU_SLOW)
        self._init = False
        self.u = 0.0
        self.corrections: dict[str, float] = {}
        self._bufs: dict[str, np.ndarray] = {}

    def _lowpass(self, name: str, x: float, a: float) -> tuple[float | None, float]:
        """One tick of the first-order low-pass `name` (derived._lowpass1): (previous, new) value;
        the first tick starts it at x (previous None)."""
        prev = self._xf.get(name)
        xn = x if prev is None else a * prev + (1.0 - a) * x
        self._xf[name] = xn
        return prev, xn

    def _deriv(self, name: str, x: float, a: float | None = None) -> float:
        """One tick of derived._filt_deriv: the rate of the low-pass `name`."""
        prev, xn = self._lowpass(name, x, self.a if a is None else a)
        return 0.0 if prev is None else (xn - prev) / self.dt

    def step(self, t: float, signals: Mapping[str, float], F_r: float = 0.0) -> float:
        if not self.active:
            return 0.0
        def val(k):
            x = signals.get(k)
            return math.nan if x is None else float(x)
        phi_rot = val("phi_rot")
        if not self._init:
            self._xf: dict[str, float] = {}
            self._domega_prev = 0.0
            self._phi0 = phi_rot if math.isfinite(phi_rot) else 0.0
            self._init = True
        m = self.mech
        w = 0.0 if not math.isfinite(val("omega_rot")) else val("omega_rot")
        F = 0.0 if not math.isfinite(F_r) else float(F_r)
        zs = max(float(presliding_angle(np.array([w]), np.array([F]), self.params)[0]), 1e-6)
        if w > 0:
            self.u = 1.0 + (self.u - 1.0) * math.exp(-w * self.dt / zs)
        elif w < 0:
            self.u = -1.0 + (self.u + 1.0) * math.exp(w * self.dt / zs)
        w_slow = self._lowpass("omega_slow", w, self.a_slow)[1]
        dom = self._deriv("omega", w)
        ddom = (dom - self._domega_prev) / self.dt
        self._domega_prev = dom
        Ts = 0.0 if not math.isfinite(val("T_sen")) else val("T_sen")
        Te = 0.0 if not math.isfinite(val("T_em")) else val("T_em")
        x_r, temp = val("x_r"), val("temp")
        x = x_r if math.isfinite(x_r) else (phi_rot - self._phi0) / m.i_APA
        u = self.u
        r = m.i_pi / m.i_APA
        gap = phi_rot / m.i_APA - x_r
        ddgap = (self._deriv("dgap", self._deriv("gap", gap, self.a_gap), self.a_gap)
                 if math.isfinite(gap) else 0.0)
        now = {"t": t, "T_sen": Ts, "T_em": Te, "omega_rot": w, "phi_rot": phi_rot, "F_r": F, "x_r": x,
               "temp": temp, "T_1m": Te + r * Ts, "u": u, "u_pos": max(u, 0.0), "u_neg": min(u, 0.0),
               "abs_omega": abs(w), "abs_omega_slow": abs(w_slow), "abs_F": abs(F), "domega": dom, "ddomega": ddom,
               "ddgap": ddgap, "dT_sen": self._deriv("T_sen", Ts), "dT_em": self._deriv("T_em", Te),
               "x_n": x / m.x_r_max, "T_fs_ref": zs * self.params.lugre.sigma0,
               "theta": temp if math.isfinite(temp) else t}
        # the other inputs an effect may use, as the tick has them (delta_sw, omega_sw)
        now.update({k: float(signals[k]) for k in EFFECT_INPUTS if k not in now and signals.get(k) is not None})
        # the effects' formulas are array code: each signal as a 1-element array, one buffer per name
        # reused every tick (an allocation per signal and tick cost ~1 us each)
        sig: dict = {"dt": self.dt, "i_APA": m.i_APA, "i_pi": m.i_pi, "J_1m": m.J_1m, "x_r_max": m.x_r_max, "r": r}
        for k, x1 in now.items():
            b = self._bufs.get(k)
            if b is None:
                b = self._bufs[k] = np.empty(1)
            b[0] = x1
            sig[k] = b
        total = 0.0
        self.corrections = {}
        for eff, vals in self.entries:
            v = float(np.asarray(eff.estimator_term(sig, vals), float).reshape(-1)[0])
            if math.isfinite(v):
                total += v
            if eff.corrects_signals:
                for k, arr in eff.correct_signals(sig, vals).items():
                    self.corrections[k] = float(np.asarray(arr).reshape(-1)[0])
        return total


class EffectEstimator:
    """The online estimator with the params' effects: `Estimator(apply_effect_params(params))` fed
    with `T_extra` and corrected inputs from `OnlineEffects`, the load-dependent terms evaluated at
    the previous sample's F_r_hat. With no effects it is exactly `Estimator(params, fs, fc)`.

        est = EffectEstimator(params, fs=1000.0, fc=True)
        F_r_hat, T_f_hat = est.step_tick(rd)            # rd: a tick's signals (TickSignals)
    """

    def __init__(self, params, fs: float | None = None, fc: bool = True, **kw):
        from estimator import Estimator

        self.params = params
        self.fx = OnlineEffects(params, fs=fs or params.estimator.fs)
        self.est = Estimator(apply_effect_params(params) if params.effects else params, fs=fs, fc=fc, **kw)
        self._F = 0.0

    def reset(self) -> None:
        """Back to the initial state: the estimator's and the effects' filter states."""
        self.est.reset()
        self.fx = OnlineEffects(self.params, fs=1.0 / self.fx.dt)
        self._F = 0.0

    def output(self, name: str) -> float:
        """A named kernel output of the last step (see estimator.core.OUT_NAMES)."""
        return self.est.output(name)

    @property
    def k0(self) -> tuple[float, float]:
        """(k0_pos, k0_neg) in use (adapted when adapt=True)."""
        return self.est.k0

    def step_tick(self, rd: TickSignals) -> tuple[float, float]:
        """One tick of the run: every EFFECT_INPUTS signal of `rd` reaches the effects (with no
        effects only the four the estimator uses, without building the signal dict: `step` with
        its defaults)."""
        if not self.fx.active:
            return self.est.step(rd.T_sen, rd.T_em, rd.omega_rot, rd.phi_rot)
        return self.step(rd.t, tick_signals(rd))

    def step(self, t: float, signals: Mapping[str, float], T_extra: float = 0.0, F_r: float = math.nan):
        """One sample from the signals by name (T_sen, T_em, omega_rot, phi_rot and what effects use);
        `F_r`: the measured rack force for the adaptation's centre check only (see Estimator.step)."""
        g = signals.get
        T_sen, T_em, omega_rot, phi_rot = g("T_sen", math.nan), g("T_em", math.nan), g("omega_rot", math.nan), \
            g("phi_rot", math.nan)
        if not self.fx.active:
            return self.est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=T_extra, F_r=F_r)
        Tx = self.fx.step(t, signals, F_r=self._F)
        w = self.fx.corrections.get("omega_rot", omega_rot)
        F_hat, T_hat = self.est.step(T_sen, T_em, w, phi_rot, T_extra=T_extra + Tx, F_r=F_r)
        if math.isfinite(F_hat):
            self._F = F_hat
        return F_hat, T_hat
