"""The params' effects in the online estimator of a run: the derived signals of `derive`, one tick
at a time through the same kernel (`derived.derived_step`), and `EffectEstimator`, the estimator
the engine ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .derived import DERIVED_NAMES, N_DERIVED, derived_config, derived_state, derived_step
from .loader import entries_of
from .offline import apply_effect_params
from .signals import EFFECT_INPUTS, TickSignals, tick_signals

#: the rows of the tick's input buffer: the time, then the logged signals
INPUT_ROWS = ("t", *EFFECT_INPUTS)
_ROW = {k: i for i, k in enumerate(INPUT_ROWS)}
R_T_SEN, R_T_EM, R_OMEGA, R_PHI, R_F, R_X_R, R_TEMP = (_ROW[k] for k in (
    "T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "temp"))


class OnlineEffects:
    """Per-sample T_extra for the online estimator (procedure engine): the effects' `estimator_term`
    on the signals `derive()` gives a log, computed one tick at a time by the same kernel.

        fx = OnlineEffects(params)          # None-cost when params.effects is empty (fx.active False)
        T_extra = fx.step(t, tick_signals(rd), F_r=F_r_hat_prev)
        F_r_hat, T_f_hat = est.step(T_sen, T_em, omega_rot, phi_rot, T_extra=T_extra)
    `signals`: the tick's values by name (the EFFECT_INPUTS ones are read, a missing one is NaN;
    others are ignored, as offline); the measured F_r among them is not used: load-dependent terms
    see `F_r` (the estimate). Use `apply_effect_params(params)` for the Estimator itself
    (inertia_error changes J_1m). After `step`, `fx.signals` holds the tick's signals by name as
    `derive` has them (1-element arrays; the mechanics as numbers) and `fx.corrections` the corrected
    inputs (e.g. {"omega_rot": ...} for a late speed) to pass to `est.step` instead of the raw ones."""

    def __init__(self, params, fs: float = 1000.0):
        self.entries = entries_of(params)
        self.active = bool(self.entries)
        m = params.mechanics
        self.dt = 1.0 / fs
        self._cfg = derived_config(m, self.dt, params)
        self._st = derived_state()
        # the buffers the effects' array code reads, one row per signal, reused every tick (an
        # array per signal and tick would cost ~1 us each)
        self._in = np.full((len(INPUT_ROWS), 1), np.nan)
        self._out = np.zeros((N_DERIVED, 1))
        self.signals: dict = {"dt": self.dt, "i_APA": m.i_APA, "i_pi": m.i_pi, "J_1m": m.J_1m,
                              "x_r_max": m.x_r_max, "r": m.i_pi / m.i_APA,
                              **{k: self._in[i] for i, k in enumerate(INPUT_ROWS)},
                              **{k: self._out[i] for i, k in enumerate(DERIVED_NAMES)}}
        self.corrections: dict[str, float] = {}

    def step(self, t: float, signals: Mapping[str, float], F_r: float = 0.0) -> float:
        if not self.active:
            return 0.0
        g = signals.get
        v = [float(t), *(math.nan if (x := g(k)) is None else float(x) for k in EFFECT_INPUTS)]
        v[R_F] = float(F_r)
        self._in[:, 0] = v
        derived_step(self._st, self._cfg, v[0], v[R_T_SEN], v[R_T_EM], v[R_OMEGA], v[R_PHI], v[R_F], v[R_X_R],
                     v[R_TEMP], self._out, 0)
        sig = self.signals
        total = 0.0
        self.corrections = {}
        for eff, vals in self.entries:
            x = float(np.asarray(eff.estimator_term(sig, vals), float).reshape(-1)[0])
            if math.isfinite(x):
                total += x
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
