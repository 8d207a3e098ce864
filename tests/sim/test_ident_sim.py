"""Identification on logs of the full simulated rig (emulators, buses, drivers, engine, logging:
tests/conftest.py fixtures), through the `epsrig fit` command line.

Truth comes from the simulator's config (`[sim]` of config/rig.sim.toml, rig.sim.config). The
10-seed confidence-interval study runs on the plant directly (tests/sim/test_ident_plant.py) because ten
full-stack default preload-id runs (163 s of rig time each) cost minutes; here one default run
checks the accuracy figures end to end.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from epsrig.cli import main
from estimator.params import load_params
from identification.linear_fit import PARAM_NAMES


@pytest.fixture(scope="module")
def sim_cfg():
    from rig.sim.config import load_sim_config

    return load_sim_config()


def fit_json(argv, capsys) -> dict:
    code = main(argv + ["--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return json.loads(cap.out)


@pytest.fixture(scope="module")
def default_preload_log(sim_log):
    return sim_log("preload-id", seed=0, rig="sim-direct")  # the physics, not the protocols


@pytest.mark.slow  # one default preload-id run through the full stack: ~40 s, shared by the next test
def test_fit_friction_default_preload_run(default_preload_log, sim_cfg, capsys, tmp_path):
    doc = fit_json(["fit", "friction", str(default_preload_log), "--out", str(tmp_path / "p.toml")], capsys)
    for k in PARAM_NAMES:
        truth = getattr(sim_cfg.friction, k)
        tol = 0.30 if k.startswith("kw") else 0.05
        assert abs(doc["params"][k] / truth - 1) <= tol, (k, doc["params"][k], truth)
        lo, hi = doc["ci95"][k]
        assert lo <= truth <= hi, (k, lo, truth, hi)
    assert doc["logs"][0]["source"] == "events"
    p = load_params(tmp_path / "p.toml")
    assert p.friction_map is not None and len(p.friction_map.omega) == 5 and len(p.friction_map.F) == 5


@pytest.mark.slow
def test_fit_friction_csv_roundtrip_agrees(default_preload_log, capsys, tmp_path):
    """Export to CSV, import (no events: segments from the signals), fit: agrees with the event fit."""
    csv = tmp_path / "pre.csv"
    imp = tmp_path / "imported.mcap"
    assert main(["export", str(default_preload_log), "--out", str(csv)]) == 0
    assert main(["import", str(csv), "--out", str(imp)]) == 0
    capsys.readouterr()
    ev = fit_json(["fit", "friction", str(default_preload_log)], capsys)
    sg = fit_json(["fit", "friction", str(imp)], capsys)
    assert sg["logs"][0]["source"] == "signals"
    for k in PARAM_NAMES:  # inside the event fit's 95 % interval: the routes trim differently but share most samples
        lo, hi = ev["ci95"][k]
        assert lo <= sg["params"][k] <= hi, (k, sg["params"][k], lo, hi)


def test_fit_friction_short_preset_and_report(preload_log, capsys, tmp_path):
    doc = fit_json(["fit", "friction", str(preload_log), "--report", str(tmp_path)], capsys)
    assert doc["n_windows"] >= 8
    assert (tmp_path / "report.html").stat().st_size > 10000


def test_fit_friction_notes_dynamic_log(preload_log, sine_sweep_log, capsys):
    doc = fit_json(["fit", "friction", str(preload_log), str(sine_sweep_log)], capsys)
    assert doc["dynamic_logs"] == [str(sine_sweep_log)]


def test_fit_lugre_sine_sweep(sine_sweep_log, sim_cfg, capsys, tmp_path):
    start = tmp_path / "start.toml"
    start.write_text((Path(__file__).parents[2] / "config" / "eps.toml").read_text()
                     .replace("sigma0 = 4.5", "sigma0 = 2.0").replace("sigma1_0 = 0.075", "sigma1_0 = 0.03")
                     .replace("omega_sigma1 = 0.75", "omega_sigma1 = 1.5"))
    assert load_params(start).lugre.sigma0 == 2.0
    doc = fit_json(["fit", "lugre", str(sine_sweep_log), "--params", str(start), "--out",
                    str(tmp_path / "l.toml")], capsys)
    fr = sim_cfg.friction
    assert abs(doc["params"]["sigma0"] / fr.sigma0 - 1) <= 0.25, doc["params"]
    assert abs(doc["params"]["sigma1_0"] / fr.sigma1_0 - 1) <= 0.50, doc["params"]
    assert load_params(tmp_path / "l.toml").lugre.sigma0 == pytest.approx(doc["params"]["sigma0"])


def test_fit_frf_inertia(freq_response_log, sim_cfg, capsys, tmp_path):
    doc = fit_json(["fit", "frf", str(freq_response_log), "--report", str(tmp_path)], capsys)
    J_true = sim_cfg.plant.J_1m()
    assert abs(doc["params"]["J_1m"] / J_true - 1) <= 0.10, doc
    assert (tmp_path / "frf_bode.png").exists()
