"""Every signal an effect uses reaches it on every path: the online estimator of `run` (the log's
/estimator channel), the offline `estimate` and `compare` give the same rack-force error for the same
params on the same log, with effects that use the logged temperature and rack position."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.config import config_path
from epsrig.log import LogReader
from estimator.effects import BUILTIN, EFFECT_INPUTS

SWEEP = {"T_sweep": 6.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}
#: a warm gear cooling during the run (the temperature range of a warm-up compressed into seconds)
WARM = ["rig.sim.temperature.C_th=60", "rig.sim.temperature.temp_initial=60"]
#: theta_ref 45 degC: with the time (0..8 s) instead of the temperature the drift term is ~ 50 %
#: of the friction level, some 100 N of rack force
EFFECTS = '''
[[effects]]
name = "friction_drift"
params = { alpha = -0.01, theta_ref = 45.0 }

[[effects]]
name = "position_friction"
params = { c1 = 0.02, c2 = 0.05, c3 = 0.0 }
'''


def test_library_effects_use_only_logged_or_derived_signals():
    for e in BUILTIN:
        assert set(e.uses) <= set(EFFECT_INPUTS), e.name


@pytest.fixture(scope="module")
def effect_run(sim_run, tmp_path_factory):
    d = tmp_path_factory.mktemp("fx")
    params = d / "fx.toml"
    params.write_text((config_path("eps.toml")).read_text() + EFFECTS)
    res = sim_run("sine-sweep", rig="sim-direct", sets=WARM, params=str(params), **SWEEP)
    assert res.completed, res.reason
    return res.path, params


def _json(capsys, argv) -> dict:
    code = main(argv)
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return json.loads(cap.out)


def test_online_offline_and_compare_agree(effect_run, capsys):
    log, params = effect_run
    s = LogReader(log).signals(["F_r", "F_r_hat", "temp"])
    assert np.ptp(s["temp"]) > 2.0                      # the temperature does change in this run
    e = s["F_r_hat"] - s["F_r"]
    ok = np.isfinite(e)
    online = float(np.sqrt(np.mean(e[ok] ** 2)))
    offline = _json(capsys, ["estimate", str(log), "--params", str(params), "--json"])["rmse"]
    cmp = _json(capsys, ["compare", str(log), "--params", str(params), "--json"])
    compared = cmp["logs"][0]["models"][0]["rack_force"]["rmse"]
    assert offline == pytest.approx(online, rel=0.02)
    assert compared == pytest.approx(online, rel=0.02)


def test_stribeck_level_follows_the_slow_speed_online_and_offline():
    """At 1.5 rad/s with a 30 Hz speed oscillation of 1.2 rad/s (what the mismatch world's low-speed
    grid shows above the 1-mass band), the Stribeck term follows the 10 Hz low-passed speed: its 30 Hz
    swing is at most half of what the instantaneous speed gives (a first-order 10 Hz low-pass passes
    32 % of the speed's swing at 30 Hz; the exponential adds no more than its slope), and the online
    path (one tick at a time) gives the offline term to rounding."""
    from estimator.effects import OnlineEffects, derive, effect_terms, get_effect
    from estimator.params import EffectEntry, EpsParams

    t = np.arange(4000) * 1e-3
    w = 1.5 + 1.2 * np.sin(2 * np.pi * 30.0 * t)
    sig = {"t": t, "omega_rot": w, "phi_rot": np.cumsum(w) * 1e-3, "T_sen": np.zeros_like(t),
           "T_em": np.zeros_like(t), "F_r": np.zeros_like(t)}
    vals = {"dTs_pos": 0.05, "dTs_neg": 0.05, "omega_s": 2.0}
    p = EpsParams().model_copy(update={"effects": [EffectEntry(name="stribeck", params=vals)]})
    slow = effect_terms(p, sig)
    d = derive(sig, p.mechanics, params=p)
    fast = (d["u_pos"] * 0.05 + d["u_neg"] * 0.05) * np.exp(-(d["abs_omega"] / 2.0) ** 2) * np.abs(d["u"]) ** 8
    tail = t > 1.0
    print(f"\n30 Hz swing of the term: slow speed {np.ptp(slow[tail]):.4f} Nm, instantaneous {np.ptp(fast[tail]):.4f} Nm")
    assert np.ptp(slow[tail]) <= 0.5 * np.ptp(fast[tail])
    fx = OnlineEffects(p)
    on = np.array([fx.step(t[k], {n: sig[n][k] for n in sig if n != "t"}) for k in range(len(t))])
    assert np.allclose(on, slow, atol=1e-9)
    assert get_effect("stribeck").uses == ("omega_rot",)


#: a strong load term (0.15 Nm of friction at 3000 N, three times the study's hidden effect): the
#: estimate feeds back into the term, the case where offline passes and the online loop can part
LOAD_TERM = '''
[[effects]]
name = "load_quadratic"
params = { kq_pos = 1.67e-8, kq_neg = 1.67e-8 }
'''
PRELOAD = {"preloads": [-3000.0, 0.0, 3000.0], "omega_rot": [5.0, 20.0], "reps": 1, "t_settle": 0.2,
           "t_measure": 0.4, "t_return": 1.0}


def _online_offline(log, params, capsys) -> tuple[float, float]:
    """RMS rack-force error (N) of the log's online estimate and of `estimate` with `params` on it."""
    s = LogReader(log).signals(["F_r", "F_r_hat"])
    e = s["F_r_hat"] - s["F_r"]
    ok = np.isfinite(e)
    online = float(np.sqrt(np.mean(e[ok] ** 2)))
    return online, _json(capsys, ["estimate", str(log), "--params", str(params), "--json"])["rmse"]


def test_online_and_offline_agree_with_a_strong_load_term(sim_run, tmp_path, capsys):
    params = tmp_path / "lq.toml"
    params.write_text((config_path("eps.toml")).read_text() + LOAD_TERM)
    res = sim_run("preload-id", rig="sim-direct", params=str(params),
                  sets=["rig.sim.effects.load_quadratic.enabled=true", "rig.sim.effects.load_quadratic.dT_ref=0.15"],
                  **PRELOAD)
    assert res.completed, res.reason
    online, offline = _online_offline(res.path, params, capsys)
    assert offline == pytest.approx(online, rel=0.02)


#: a late omega_rot (corrected forward online and offline) and a low-speed rise (the slow speed's
#: filter state): the effects whose online path differs most from a plain T_extra
DELAY_STRIBECK = '''
[[effects]]
name = "signal_delay"
params = { d_T_em = 0.0, d_T_sen = 0.002, d_omega_rot = 0.003 }

[[effects]]
name = "stribeck"
params = { omega_s = 1.5, dTs_pos = 0.03, dTs_neg = 0.03 }
'''


def test_online_and_offline_agree_on_the_mismatch_world(sim_run, tmp_path, capsys):
    """Every mismatch variant on (the plant is not the estimator's model, so the estimate errs): the
    online estimator of `run` and `estimate` on its log still run the same code on the same samples,
    so their rack-force errors agree as closely as on the matched plant."""
    params = tmp_path / "ds.toml"
    params.write_text((config_path("eps.toml")).read_text() + DELAY_STRIBECK)
    res = sim_run("sine-sweep", rig="sim-direct", params=str(params), sets=["rig.sim.mismatch.preset=all"], **SWEEP)
    assert res.completed, res.reason
    online, offline = _online_offline(res.path, params, capsys)
    assert online > 5.0                     # the mismatch does cost the estimate something
    assert offline == pytest.approx(online, rel=0.02)
