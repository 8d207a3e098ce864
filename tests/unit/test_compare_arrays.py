"""Model against measurement on arrays: compare metrics, regime slices, whiteness, the effect
library interface, the joint fit (built-in and user-defined effects), online == offline effect
terms. No simulated rig."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from estimator.effects import OnlineEffects, effect_terms, library
from estimator.params import EffectEntry, EpsParams
from identification import compare as C
from identification.diagnose import diagnose
from identification.effect_data import prepare
from identification.effect_fit import Problem, fit_effects

P = EpsParams()


def synth(seed=0, T=40.0, extra=None):
    """Constant-speed segments under preload (both directions) through eq. (1d) and eq. (3)."""
    rng = np.random.default_rng(seed)
    fs = 1000
    t = np.arange(int(T * fs)) / fs
    seg = 1.5
    k = (t // seg).astype(int)
    n = k.max() + 1
    w = (rng.choice([2.0, 5.0, 10.0, 20.0, 40.0], n) * rng.choice([-1.0, 1.0], n))[k]
    F = rng.choice([0.0, 750.0, 1500.0, 2250.0, 3000.0], n)[k]
    from scipy.ndimage import uniform_filter1d

    w, F = uniform_filter1d(w, 200), uniform_filter1d(F, 300)
    f = P.friction
    Tfs = np.where(w >= 0, f.k0_pos + f.kw_pos * abs(w) + f.kr_pos * abs(F), f.k0_neg + f.kw_neg * abs(w) + f.kr_neg * abs(F))
    phi = np.cumsum(w) / fs
    T_f = np.sign(w) * Tfs + (extra(w, F, phi) if extra else 0.0)
    T1m = T_f + F / 2400 + 1.32e-4 * np.gradient(w, 1 / fs)
    T_sen = 0.5 * np.sin(t)
    T_em = T1m - 125 / 2400 * T_sen
    return {"t": t, "T_sen": T_sen + rng.normal(0, 0.005, len(t)), "T_em": T_em + rng.normal(0, 0.002, len(t)),
            "omega_rot": w + rng.normal(0, 0.05, len(t)), "phi_rot": phi, "F_r": F + rng.normal(0, 2, len(t)),
            "x_r": np.clip(phi / 2400, -0.07, 0.07)}


def test_metrics_match_matlab_fit_definition():
    y = np.sin(np.linspace(0, 10, 1000))
    m = C.metrics(y, y)
    assert m["rmse"] == 0 and m["fit_pct"] == 100.0
    m = C.metrics(y, np.full_like(y, y.mean()))
    assert m["fit_pct"] == pytest.approx(0.0, abs=1e-9)
    m = C.metrics(y, y + 0.1)
    assert m["rmse"] == pytest.approx(0.1) and m["max_abs"] == pytest.approx(0.1) and m["bias"] == pytest.approx(-0.1)


def test_whiteness_band_and_ccf():
    rng = np.random.default_rng(1)
    e = rng.normal(size=5000)
    w = C.whiteness(e, {"x": rng.normal(size=5000)})
    assert w["band99"] == pytest.approx(2.576 / math.sqrt(5000))
    assert w["white"] and w["acf"][0] == pytest.approx(1.0)
    x = rng.normal(size=5000)
    e2 = np.convolve(x, np.ones(20) / 20, "same")  # coloured and driven by x
    w2 = C.whiteness(e2, {"x": x})
    assert not w2["white"] and w2["ccf"]["x"]["max_abs"] > 0.1


def test_slices_shares_sum_to_one_per_family():
    rng = np.random.default_rng(2)
    n = 2000
    b = {"omega_rot": rng.normal(0, 10, n), "F_r": rng.uniform(-3000, 3000, n), "domega": rng.normal(0, 300, n),
         "t": np.arange(n) * 0.008, "x_r": rng.uniform(-0.07, 0.07, n), "x_r_max": 0.075}
    e = rng.normal(size=n) * (1 + (b["omega_rot"] > 0))  # twice the error for omega >= 0
    rows = C.slice_table(e, C.regimes(b))
    for fam in {r["regime"] for r in rows}:
        assert sum(r["share"] for r in rows if r["regime"] == fam) == pytest.approx(1.0)
    d = {r["slice"]: r for r in rows if r["regime"] == "speed direction"}
    assert d["omega_rot >= 0"]["share"] > 0.7


def test_sweep_frequency():
    t = np.arange(0, 10, 1e-3)
    f = C.sweep_frequency(t, np.sin(2 * np.pi * 2.0 * t))
    assert np.nanmedian(f) == pytest.approx(2.0, rel=0.01)


def test_library_has_the_contract_names_and_documents_them():
    lib = library()
    for name in ("stribeck", "position_friction", "rotor_angle_ripple", "signal_delay", "friction_drift",
                 "load_quadratic", "inertia_error", "backlash", "torque_offset"):
        d = lib[name].describe()
        assert d["doc"] and d["equation"] and d["params"]
        assert all(p["unit"] for p in d["params"])


def test_joint_fit_recovers_load_quadratic_and_diagnose_names_it():
    kq = 6e-9
    sig = synth(extra=lambda w, F, phi: np.sign(w) * kq * F ** 2)
    lg = prepare(sig, P, "synth", "preload-id", ecu_delay=0.0)
    newp, fr = fit_effects([lg], P, ["load_quadratic"])
    assert fr.effect_params["load_quadratic"]["kq_pos"] == pytest.approx(kq, rel=0.1)
    assert newp.effects[0].name == "load_quadratic" and newp.estimator.friction_source == "linear"
    doc = diagnose([lg], P)
    assert doc.verdict == "load_quadratic"
    assert doc.signals[0]["name"] in ("F_r", "abs_F")


def test_no_effect_in_synthetic_data_gives_none():
    for seed in (3, 4):
        lg = prepare(synth(seed=seed), P, "synth", "preload-id", ecu_delay=0.0)
        assert diagnose([lg], P).verdict == "none"


USER_EFFECT = textwrap.dedent('''
    import numpy as np
    from estimator.effects import Effect, Param

    def columns(sig, nl):
        wind = np.abs(sig["x_r"]) / nl["x_0"]
        return {"c_seal": sig["u"] * wind / (1.0 + wind)}

    EFFECT = Effect(
        name="seal_windup", summary="boot friction growing with rack travel",
        doc="The rubber boot winds up and presses on the rack.",
        equation="T_extra = c_seal u w/(1+w), w = |x_r|/x_0",
        params=[Param("c_seal", "Nm", 0.0, "0..0.05"),
                Param("x_0", "m", 0.01, "0.005..0.05", bounds=(0.002, 0.1), linear=False,
                      grid=(0.005, 0.01, 0.02, 0.04))],
        uses=("x_r", "omega_rot"), hint="the residual grows with rack travel", columns_fn=columns)
''')


def test_user_defined_effect_goes_through_fit_diagnose_and_estimator_terms(tmp_path):
    f = tmp_path / "seal.py"
    f.write_text(USER_EFFECT)
    assert "seal_windup" in library([f])

    def extra(w, F, phi):
        x = np.abs(np.clip(phi / 2400, -0.07, 0.07)) / 0.02
        return np.sign(w) * 0.03 * x / (1 + x)

    sig = synth(seed=5, extra=extra)
    lg = prepare(sig, P, "synth", "preload-id", ecu_delay=0.0)
    doc = diagnose([lg], P, effect_files=[str(f)])
    assert doc.verdict == "seal_windup"
    newp, fr = fit_effects([lg], P, ["seal_windup"], [str(f)])
    assert fr.effect_params["seal_windup"]["c_seal"] == pytest.approx(0.03, rel=0.15)
    assert newp.effects[0].file == str(f.resolve())
    T = effect_terms(newp, sig)  # the estimator path finds the file again from the params entry
    assert np.max(np.abs(T)) > 0.01


def test_online_effect_terms_equal_offline():
    sig = synth(seed=6, T=3.0)
    # the tie-rod side crosses a 0.3 mm gap twice a second (else the backlash term is 0)
    sig["x_r"] = sig["x_r"] + 1.5e-4 * np.tanh(np.sin(2 * np.pi * sig["t"]) / 0.05)
    params = P.model_copy(update={"effects": [
        EffectEntry(name="stribeck", params={"dTs_pos": 0.03, "dTs_neg": 0.02, "omega_s": 2.0}),
        EffectEntry(name="signal_delay", params={"d_T_em": 0.004, "d_T_sen": 0.001, "d_omega_rot": 0.0}),
        EffectEntry(name="rotor_angle_ripple", params={"a_cos": 0.01, "a_sin": 0.02, "order": 6}),
        EffectEntry(name="position_friction", params={"c1": 0.01, "c2": 0.02, "c3": 0.0}),
        EffectEntry(name="friction_drift", params={"alpha": -0.01, "theta_ref": 1.0}),
        EffectEntry(name="backlash", params={"m_t": 5.76})]})
    off = effect_terms(params, sig)
    fx = OnlineEffects(params)
    names = ("T_sen", "T_em", "omega_rot", "phi_rot", "x_r")
    on = np.array([fx.step(sig["t"][k], {n: sig[n][k] for n in names}, F_r=sig["F_r"][k])
                   for k in range(len(sig["t"]))])
    assert np.max(np.abs(on - off)) < 1e-9
    lash = params.model_copy(update={"effects": params.effects[-1:]})
    assert np.max(np.abs(effect_terms(lash, sig))) > 1e-3


def test_effects_command_json():
    out = subprocess.run([sys.executable, "-m", "epsrig.cli", "effects", "--json"], capture_output=True, text=True,
                         check=True).stdout
    doc = json.loads(out)
    assert {e["name"] for e in doc["effects"]} >= {"stribeck", "backlash", "torque_offset"}


def test_problem_rejects_logs_without_sliding():
    sig = synth(T=2.0)
    sig["omega_rot"] = np.zeros_like(sig["t"])
    lg = prepare(sig, P, "still", "")
    from epsrig.errors import EpsrigError

    with pytest.raises(EpsrigError, match="no usable sliding"):
        Problem([lg], library())
