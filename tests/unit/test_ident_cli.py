"""`epsrig fit ...` on logs written through epsrig.log from synthetic arrays: the CLI contract
(JSON shape, params file validity, reports, --per-log, bad input) independent of the simulated rig."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogWriter
from estimator.params import load_params

sys.path.insert(0, str(Path(__file__).parent))
from test_ident_arrays import TRUTH, _sweep_signals, synth_preload_log  # noqa: E402


def write_log(path, sig, events=(), procedure="preload-id"):
    names = [k for k in sig if k != "t"]
    with LogWriter(path, metadata={"procedure": procedure, "seed": 0}) as w:
        w.add_signals("/signals", names)
        w.write_block("/signals", sig["t"], np.column_stack([sig[k] for k in names]))
        for e in events:
            w.write_event(e["t"], e["kind"], e.get("detail", ""), **(e.get("params") or {}))
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("identlogs")
    out = {}
    for seed in (1, 2):
        sig, ev = synth_preload_log(seed=seed)
        out[f"pre{seed}"] = write_log(d / f"pre{seed}.mcap", sig, ev)
    sig, ev = synth_preload_log(seed=3)
    out["noev"] = write_log(d / "noev.mcap", sig, (), procedure="")
    s2, _ = _sweep_signals()
    out["sweep"] = write_log(d / "sweep.mcap", s2, (), procedure="sine-sweep")
    out["dir"] = d
    return out


def run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_fit_friction_json_contract_and_params_file(logs, capsys, tmp_path):
    out = tmp_path / "fitted.toml"
    rep = tmp_path / "rep"
    code, so, se = run(["fit", "friction", str(logs["pre1"]), str(logs["pre2"]), str(logs["sweep"]),
                        "--json", "--out", str(out), "--report", str(rep)], capsys)
    assert code == 0, se
    doc = json.loads(so)
    assert set(doc["params"]) >= set(TRUTH) and set(doc["ci95"]) >= set(TRUTH)
    assert isinstance(doc["rmse"], float) and doc["rmse"] > 0
    for k, v in TRUTH.items():
        lo, hi = doc["ci95"][k]
        assert lo <= v <= hi, (k, lo, v, hi)
        if k[:2] != "kw":
            assert doc["params"][k] == pytest.approx(v, rel=0.05)
    assert doc["dynamic_logs"] == [str(logs["sweep"])]
    assert any("dynamic log" in n for n in doc["notes"])
    p = load_params(out)
    assert p.friction.k0_pos == pytest.approx(doc["params"]["k0_pos"])
    assert p.friction_map is not None and len(p.friction_map.omega) == 3
    assert p.lugre.sigma0 == 4.5  # untouched parts come from the base params
    html = (rep / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4
    assert (rep / "friction_map.png").stat().st_size > 1000


def test_fit_friction_imported_log_without_events(logs, capsys):
    code, so, se = run(["fit", "friction", str(logs["noev"]), "--json"], capsys)
    assert code == 0, se
    doc = json.loads(so)
    assert doc["logs"][0]["source"] == "signals"
    assert doc["params"]["kr_neg"] == pytest.approx(TRUTH["kr_neg"], rel=0.05)


def test_fit_friction_per_log_table(logs, capsys, tmp_path):
    # --jobs 1: the fits in this process (the Dask path and its equality with this: tests/unit/test_scale.py)
    code, so, se = run(["fit", "friction", str(logs["pre1"]), str(logs["pre2"]), "--per-log", "--jobs", "1",
                        "--out", str(tmp_path)], capsys)
    assert code == 0, se
    assert "pre1.mcap" in se and "pre2.mcap" in se and "k0_pos" in se
    assert load_params(tmp_path / "pre1.toml").friction.k0_neg == pytest.approx(TRUTH["k0_neg"], rel=0.05)
    code, so, se = run(["fit", "friction", str(logs["pre1"]), str(logs["pre2"]), "--per-log", "--jobs", "1",
                        "--json"], capsys)
    doc = json.loads(so)
    assert [Path(r["log"]).name for r in doc["logs"]] == ["pre1.mcap", "pre2.mcap"]
    assert doc["logs"][0]["params"]["k0_pos"] != doc["logs"][1]["params"]["k0_pos"]


def test_bad_input_missing_signal(logs, tmp_path):
    sig, ev = synth_preload_log(seed=4, reps=1)
    del sig["T_sen"]
    p = write_log(tmp_path / "nosen.mcap", sig, ev)
    r = subprocess.run([sys.executable, "-m", "epsrig.cli", "fit", "friction", str(p)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "T_sen" in lines[0] and "Traceback" not in r.stderr


def test_bad_input_no_usable_window(tmp_path, capsys):
    sig, ev = synth_preload_log(seed=4, speeds=(0.01,), loads=(0.0,), reps=1)
    p = write_log(tmp_path / "still.mcap", sig, ev)
    code, so, se = run(["fit", "friction", str(p)], capsys)
    assert code != 0 and so == ""
    # the CLI turns EpsrigError into one line; it says how much was found and why it was rejected
    r = subprocess.run([sys.executable, "-m", "epsrig.cli", "fit", "friction", str(p)],
                       capture_output=True, text=True)
    line = r.stderr.strip()
    assert "\n" not in line and "no usable measuring window" in line and "2 candidate" in line
    assert "standstill" in line


def test_bad_input_too_few_windows(tmp_path):
    sig, ev = synth_preload_log(seed=4, speeds=(5.0,), loads=(0.0, 1000.0), reps=1)
    p = write_log(tmp_path / "few.mcap", sig, ev)
    r = subprocess.run([sys.executable, "-m", "epsrig.cli", "fit", "friction", str(p)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    line = r.stderr.strip()
    assert "\n" not in line and "too few measuring windows" in line and "found 2 positive" in line


def test_fit_lugre_cli(logs, capsys, tmp_path):
    start = tmp_path / "start.toml"
    start.write_text("[lugre]\nsigma0 = 2.0\nsigma1_0 = 0.03\nomega_sigma1 = 1.5\n")
    out = tmp_path / "lugre.toml"
    code, so, se = run(["fit", "lugre", str(logs["sweep"]), "--params", str(start), "--json", "--out",
                        str(out), "--report", str(tmp_path / "rep")], capsys)
    assert code == 0, se
    doc = json.loads(so)
    assert doc["params"]["sigma0"] == pytest.approx(4.5, rel=0.25)
    assert load_params(out).lugre.sigma0 == pytest.approx(doc["params"]["sigma0"])
    assert (tmp_path / "rep" / "report.html").exists()


def test_fit_lugre_needs_params(logs, capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit", "lugre", str(logs["sweep"])])
    assert e.value.code != 0


def _linear_frf_signals():
    from scipy.signal import chirp

    fs, J, b, k_lm, d_lm, i = 1000.0, 1.32e-4, 2e-3, 1e5, 6000.0, 2400.0
    t = np.arange(0, 30, 1 / fs)
    T_em = chirp(t, 0.1, t[-1], 8.0)
    x = np.zeros(2)
    out = np.zeros((t.size, 3))
    for n in range(t.size):
        for _ in range(10):
            Fr = (k_lm * x[0] + d_lm * x[1]) / i
            x[1] += (T_em[n] - Fr / i - b * x[1]) / J * 1e-4
            x[0] += x[1] * 1e-4
        out[n] = x[0], x[1], (k_lm * x[0] + d_lm * x[1]) / i
    rng = np.random.default_rng(1)
    return {"t": t, "T_em": T_em + rng.normal(0, 0.003, t.size), "T_sen": rng.normal(0, 0.01, t.size),
            "omega_rot": out[:, 1] + rng.normal(0, 0.1, t.size), "F_r": out[:, 2], "x_r": out[:, 0] / i,
            "phi_rot": out[:, 0]}


def test_fit_frf_cli_and_bad_input(tmp_path, capsys, logs):
    p = write_log(tmp_path / "frf.mcap", _linear_frf_signals(), (), procedure="freq-response")
    out = tmp_path / "j.toml"
    code, so, se = run(["fit", "frf", str(p), "--json", "--out", str(out), "--report", str(tmp_path / "r")],
                       capsys)
    assert code == 0, se
    doc = json.loads(so)
    assert doc["params"]["J_1m"] == pytest.approx(1.32e-4, rel=0.05)
    assert load_params(out).mechanics.J_1m == pytest.approx(doc["params"]["J_1m"])
    assert "1-mass" in doc["model_error"] and (tmp_path / "r" / "frf_bode.png").exists()
    # a preload-id log has no coherent torque sweep: one line saying how many bins were usable
    r = subprocess.run([sys.executable, "-m", "epsrig.cli", "fit", "frf", str(logs["pre1"])],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "coherence" in r.stderr and len(r.stderr.strip().splitlines()) == 1
