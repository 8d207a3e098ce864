"""The derived signals the effects see come from one kernel: the online path of a run (one tick at
a time, `OnlineEffects`) gives every derived signal and the effects' T_extra that `derive` and
`effect_terms` give over the whole log, also where a stream drops out for a while."""

from __future__ import annotations

import numpy as np
import pytest

from epsrig.log import LogReader
from estimator.effects import EFFECT_INPUTS, OnlineEffects, derive, effect_terms, log_effect_signals
from estimator.effects.derived import DERIVED_NAMES
from estimator.params import EffectEntry, EpsParams

EFFECTS = [EffectEntry(name="stribeck", params={"dTs_pos": 0.03, "dTs_neg": 0.02, "omega_s": 2.0}),
           EffectEntry(name="position_friction", params={"c1": 0.01, "c2": 0.02, "c3": 0.0}),
           EffectEntry(name="friction_drift", params={"alpha": -0.01, "theta_ref": 30.0}),
           EffectEntry(name="load_quadratic", params={"kq_pos": 1e-8, "kq_neg": 1e-8}),
           EffectEntry(name="backlash", params={"m_t": 5.76})]


def _online(params, sig: dict, F_r: np.ndarray, fs: float) -> tuple[dict, np.ndarray]:
    fx = OnlineEffects(params, fs=fs)
    n = len(sig["t"])
    derived = {k: np.empty(n) for k in DERIVED_NAMES}
    T_extra = np.empty(n)
    for k in range(n):
        T_extra[k] = fx.step(sig["t"][k], {s: sig[s][k] for s in EFFECT_INPUTS if s in sig}, F_r=F_r[k])
        for name in DERIVED_NAMES:
            derived[name][k] = fx.signals[name][0]
    return derived, T_extra


def _assert_same(online: dict, offline: dict, scale: dict):
    for name in DERIVED_NAMES:
        np.testing.assert_allclose(online[name], offline[name], rtol=1e-12, atol=1e-12 * scale[name], err_msg=name)


def test_online_derived_signals_and_terms_equal_the_offline_ones_on_a_log(sine_sweep_log):
    params = EpsParams().model_copy(update={"effects": EFFECTS})
    sig = log_effect_signals(LogReader(sine_sweep_log))
    F_hat = np.asarray(LogReader(sine_sweep_log).signals(["F_r_hat"])["F_r_hat"], float)
    F_hat = np.nan_to_num(F_hat)  # the estimate the load terms see, as the estimator feeds it back
    off = derive({**sig, "F_r": F_hat}, params.mechanics, params=params)
    on, T_on = _online(params, sig, F_hat, fs=params.estimator.fs)  # the run's tick rate, not the log's steps
    scale = {k: float(np.max(np.abs(off[k]))) or 1.0 for k in DERIVED_NAMES}
    assert scale["domega"] > 1.0 and scale["ddgap"] > 0.0 and scale["u"] == pytest.approx(1.0, abs=1e-3)
    _assert_same(on, off, scale)
    T_off = effect_terms(params, sig, F_r=F_hat)
    assert np.max(np.abs(T_off)) > 1e-3
    np.testing.assert_allclose(T_on, T_off, rtol=1e-12, atol=1e-12 * np.max(np.abs(T_off)))


def test_online_equals_offline_where_streams_drop_out():
    """NaN stretches (a stream not received for a while): the speed, torques and load count as 0,
    x_n falls back on the angle, theta on the time, the gap's filters hold; online as offline."""
    params = EpsParams().model_copy(update={"effects": EFFECTS})
    t = np.arange(3000) * 1e-3
    w = 4.0 * np.sin(2 * np.pi * 0.7 * t)
    sig = {"t": t, "T_sen": 0.3 * np.sin(t * 5), "T_em": 0.6 * np.cos(t * 3), "omega_rot": w,
           "phi_rot": np.cumsum(w) * 1e-3, "x_r": np.cumsum(w) * 1e-3 / 2400.0 + 1e-4 * np.sin(t * 40),
           "temp": 35.0 + t}
    for name, lo in (("omega_rot", 500), ("T_sen", 900), ("x_r", 1400), ("temp", 2000)):
        sig[name] = sig[name].copy()
        sig[name][lo:lo + 120] = np.nan
    F = 400.0 * np.sin(t * 2)
    off = derive({**sig, "F_r": F}, params.mechanics, params=params)
    on, _T = _online(params, sig, F, fs=1000.0)
    scale = {k: float(np.nanmax(np.abs(off[k]))) or 1.0 for k in DERIVED_NAMES}
    _assert_same(on, off, scale)
    gap = slice(1400, 1520)
    assert np.all(off["ddgap"][gap] == 0.0) and np.all(off["theta"][2000:2120] == t[2000:2120])
    assert np.all(np.isnan(off["T_1m"][900:1020]))  # eq. (1a) needs the torque it lacks
