"""The LuGre fit sees the logs as the estimator does, on the simulated mismatch world
(`preset = "all"`) and short runs:

- a late omega_rot (the `signal_delay` world) does not bend the LuGre parameters: the bristles are
  the same, only a sensor is late, and the estimator's friction speed follows the angle;
- `fit friction --with EFFECT` refits the LuGre parameters with the effect on the logs they were
  fitted on, and the held-out rack-force error is lower than with the LuGre parameters that were
  fitted without it (`--keep-lugre`).
"""

from __future__ import annotations

import contextlib
import io
import json

import pytest
from conftest import SHORT

from epsrig.cli import main
from estimator.params import load_params

ALL = 'rig.sim.mismatch.preset="all"'
BOTH_SIGNS = [-3000.0, -1500.0, 0.0, 1500.0, 3000.0]
LATE_OMEGA = ("rig.sim.effects.signal_delay.enabled=true",)  # omega_rot 4 ms late (config/rig.sim.toml)
INERTIA = ("rig.sim.effects.inertia_error.enabled=true",)     # true J_1m 20 % above the nominal


def _cli(*args) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main([*map(str, args), "--json"])
    assert code == 0, buf.getvalue()
    return json.loads(buf.getvalue())


def _runs(sim_log, sets, seed_sweep=1):
    sets = [ALL, *sets]
    pre = sim_log("preload-id", rig="sim-direct", sets=sets, **{**SHORT["preload-id"], "preloads": BOTH_SIGNS})
    sweep = sim_log("sine-sweep", rig="sim-direct", sets=sets, seed=seed_sweep, **SHORT["sine-sweep"])
    return pre, sweep


def test_late_speed_does_not_bend_the_lugre_parameters(sim_log, tmp_path):
    """sigma1_0 fitted with omega_rot 4 ms late within 10 % of the one fitted without the delay, from
    the same static params (measured on the full-length runs: 0.0186 against 0.0186; fitted on
    omega_rot as the model's speed it came out 0.029 against 0.021, and the rack-force error on a
    fresh sweep doubled). 10 %: the two sweeps differ only in the sensor delay, so the interval of
    each fit (about +-1 %) leaves the difference to the delay."""
    pre, sweep = _runs(sim_log, ())
    _, sweep_late = _runs(sim_log, LATE_OMEGA)
    _cli("fit", "friction", pre, "--out", tmp_path / "f.toml")
    s1 = {}
    for label, log in (("on time", sweep), ("late", sweep_late)):
        s1[label] = _cli("fit", "lugre", log, "--params", tmp_path / "f.toml")["params"]["sigma1_0"]
    print(f"\nsigma1_0: {s1}")
    assert s1["late"] == pytest.approx(s1["on time"], rel=0.10)


def test_refit_with_an_effect_refits_lugre_and_lowers_the_held_out_error(sim_log, tmp_path):
    """Hidden inertia error: fit friction + fit lugre, then fit friction --with inertia_error. The
    refit that also refits LuGre with the effect estimates a held-out sweep better than the one that
    keeps the LuGre parameters fitted without it (measured on the full-length runs: 17.2 against
    39.3 N). The bound asks for 10 % less: a held-out sweep's RMS varies by a few % from seed to
    seed, the refit's gain is larger than that."""
    pre, sweep = _runs(sim_log, INERTIA)
    _, held_out = _runs(sim_log, INERTIA, seed_sweep=2)
    _cli("fit", "friction", pre, "--out", tmp_path / "f.toml")
    _cli("fit", "lugre", sweep, "--params", tmp_path / "f.toml", "--out", tmp_path / "base.toml")
    doc = _cli("fit", "friction", pre, sweep, "--with", "inertia_error", "--params", tmp_path / "base.toml",
               "--out", tmp_path / "fix.toml")
    assert doc["lugre_refit"]["logs"] == [str(sweep)]
    _cli("fit", "friction", pre, sweep, "--with", "inertia_error", "--params", tmp_path / "base.toml",
         "--keep-lugre", "--out", tmp_path / "keep.toml")
    assert load_params(tmp_path / "keep.toml").lugre == load_params(tmp_path / "base.toml").lugre
    err = {k: _cli("estimate", held_out, "--params", tmp_path / f"{k}.toml")["rmse"] for k in ("base", "keep", "fix")}
    print(f"\nheld-out sweep rack-force RMS (N): {err}")
    assert err["fix"] < 0.9 * err["keep"]


def test_refit_without_the_lugre_logs_says_how_to_refit_it(sim_log, tmp_path, capsys):
    """The LuGre parameters were fitted on a sweep that is not among the refit's logs: they stay, and
    the text says which command refits them."""
    pre, sweep = _runs(sim_log, INERTIA)
    _cli("fit", "friction", pre, "--out", tmp_path / "f.toml")
    _cli("fit", "lugre", sweep, "--params", tmp_path / "f.toml", "--out", tmp_path / "base.toml")
    code = main(["fit", "friction", str(pre), "--with", "inertia_error", "--params", str(tmp_path / "base.toml"),
                 "--out", str(tmp_path / "fix.toml")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"epsrig fit lugre {sweep}" in err
    assert load_params(tmp_path / "fix.toml").lugre == load_params(tmp_path / "base.toml").lugre


def test_lugre_fit_uses_the_static_friction_the_estimator_uses(sim_log, tmp_path):
    """After `fit friction --with EFFECT` on one-sign logs the measured map stays in the params file,
    unused (`friction_source = "linear"`). The LuGre fit must then see eq. (3), as the estimator
    does: with the map in the file but switched off it gives the same parameters as with no map at
    all. (It used the map; after a Stribeck refit that put the rise in twice, and `investigate`'s
    fresh-sweep friction RMSE rose from 7.0 to 9.5 mNm.)"""
    import tomllib

    pre, sweep = _runs(sim_log, ())
    _cli("fit", "friction", pre, "--out", tmp_path / "f.toml")
    doc = tomllib.loads((tmp_path / "f.toml").read_text())
    assert "friction_map" in doc
    # a map 0.03 Nm above eq. (3) everywhere: used, it would move the LuGre fit
    doc["friction_map"]["T_pos"] = [[v + 0.03 for v in row] for row in doc["friction_map"]["T_pos"]]
    doc["friction_map"]["T_neg"] = [[v + 0.03 for v in row] for row in doc["friction_map"]["T_neg"]]
    from epsrig.app import write_params

    linear = {**doc, "estimator": {**doc.get("estimator", {}), "friction_source": "linear"}}
    write_params(tmp_path / "off.toml", linear)
    write_params(tmp_path / "none.toml", {k: v for k, v in linear.items() if k != "friction_map"})
    write_params(tmp_path / "on.toml", {**doc, "estimator": {**doc.get("estimator", {}), "friction_source": "map"}})
    fit = {k: _cli("fit", "lugre", sweep, "--params", tmp_path / f"{k}.toml")["params"] for k in ("off", "none", "on")}
    for name, v in fit["none"].items():
        assert fit["off"][name] == pytest.approx(v, rel=1e-9), (name, fit)
    assert any(fit["on"][n] != pytest.approx(v, rel=0.01) for n, v in fit["none"].items()), fit
