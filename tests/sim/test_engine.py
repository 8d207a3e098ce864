"""The engine on the simulated rig (the drivers against the emulators and the plant): completed runs,
what the log holds, the online estimator, the CLI, the live view."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHORT

from epsrig.log import LogReader
from estimator.params import Mechanics
from procedures import get, load_params
from procedures.tick_rows import COMMAND_NAMES, SIGNAL_NAMES

REPO = Path(__file__).resolve().parents[2]
EPSRIG = [sys.executable, "-m", "epsrig.cli"]


def _cli(*args, timeout=240, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([*EPSRIG, *args], capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=REPO, **kw)


#: the 40 s frequency-response sweep runs on the signal-level rig (the log of the freq_response_log
#: fixture, made once): the engine and log contract is the backend's to keep, and the other
#: procedures check it through the full protocol stack
RIG_OF = {"freq-response": "sim-direct"}


@pytest.mark.parametrize("name", list(SHORT))
def test_completed_run_log(sim_run, name):
    res = sim_run(name, rig=RIG_OF.get(name, "sim"), **SHORT[name])
    assert res.completed, res.reason
    r = LogReader(res.path)
    assert not r.truncated and r.exit_reason == "completed"
    md = r.metadata
    for key in ("procedure", "procedure_params", "rig_config", "model_params", "seed", "epsrig_version",
                "git_commit", "started_utc"):
        assert key in md, key
    assert md["procedure"] == name
    s = r.signals(list(SIGNAL_NAMES))
    steps = get(name).plan(load_params(name, [f"{k}={json.dumps(v)}" for k, v in SHORT[name].items()]), Mechanics())
    # one sample per tick: at least the fixed-length steps (steps that end on a condition: >= 1 tick)
    n_min = sum(1 if st.until is not None else max(1, round(st.duration * 1000)) for st in steps)
    n = len(s["t"])
    assert n >= n_min
    dt = np.diff(s["t"])
    assert np.allclose(dt[: n - 300], 1e-3, atol=1e-6)  # a regular 1 kHz time base (before the tail)
    for sig in ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r"):
        assert np.isfinite(s[sig][100:]).all(), sig
    ev = r.events
    kinds = [e["kind"] for e in ev]
    assert "fault" not in kinds and "abort" not in kinds
    step_ev = [e for e in ev if e["kind"] == "step"]
    assert [e["detail"] for e in step_ev] == [st.name for st in steps]
    assert all("phase" in e["params"] for e in step_ev)
    est = r.signals(["F_r_hat", "T_f_hat"])
    assert len(est["t"]) == n and np.isfinite(est["F_r_hat"][500:]).all()
    cmd = r.signals(list(COMMAND_NAMES))
    assert len(cmd["t"]) > 0.9 * n


def test_preload_id_events_and_physics(sim_run):
    res = sim_run("preload-id", **SHORT["preload-id"])
    r = LogReader(res.path)
    s = r.signals(["F_r", "omega_rot", "x_r"])
    meas = [e for e in r.events if e["kind"] == "step" and e["params"]["phase"] == "measure"]
    assert len(meas) == 3 * 2 * 2
    starts = [e["t"] for e in r.events if e["kind"] == "step"]
    for e in meas:
        p = e["params"]
        assert {"omega_rot_target", "F_preload", "rep"} <= set(p)
        t1 = min(t for t in starts if t > e["t"])
        m = (s["t"] >= e["t"]) & (s["t"] < t1)
        # the steering robot holds the rotor speed, the LM the preload (window means)
        assert np.mean(s["omega_rot"][m]) == pytest.approx(p["omega_rot_target"], rel=0.15, abs=0.5)
        assert np.mean(s["F_r"][m]) == pytest.approx(p["F_preload"], abs=60.0)
    assert np.abs(s["x_r"]).max() < 0.05


def test_online_estimator_is_logged_as_computed(sim_run):
    """/estimator holds exactly what the estimator computes from the logged /signals inputs."""
    from estimator import estimate_log_arrays
    from estimator.params import load_params as load_eps

    res = sim_run("sine-sweep", **SHORT["sine-sweep"])
    r = LogReader(res.path)
    sig = r.signals(["T_sen", "T_em", "omega_rot", "phi_rot"])
    est = r.signals(["F_r_hat", "T_f_hat"], topic="/estimator")
    n = len(est["t"])
    off = estimate_log_arrays(load_eps(REPO / "config" / "eps.toml"), {k: v[:n] for k, v in sig.items()}, fc=True)
    ok = np.isfinite(est["F_r_hat"])
    assert ok.sum() > 0.9 * n
    np.testing.assert_allclose(off["F_r_hat"][ok], est["F_r_hat"][ok], rtol=1e-9, atol=1e-6)
    # the estimate follows the measured rack force in the sweep (paper Fig. 11)
    F = r.signals(["F_r"])["F_r"][:n]
    rms = np.sqrt(np.mean((est["F_r_hat"][ok] - F[ok]) ** 2))
    assert rms < 0.35 * np.sqrt(np.mean(F[ok] ** 2))


def test_torque_injection_result(sim_run):
    res = sim_run("torque-injection", **SHORT["torque-injection"])
    assert res.completed
    out = res.results
    assert out["n_k0_pos"] >= 1 and out["n_k0_neg"] >= 1
    # the simulated EPS has the reference friction (Table 2): the adaptation finds its offsets
    assert out["k0_pos"] == pytest.approx(0.056, rel=0.3)
    assert out["k0_neg"] == pytest.approx(0.1258, rel=0.3)
    r = LogReader(res.path)
    result = [e for e in r.events if e["kind"] == "result"]
    assert len(result) == 1 and result[0]["params"]["k0_pos"] == pytest.approx(out["k0_pos"])
    assert r.metadata["results"]["k0_neg"] == pytest.approx(out["k0_neg"])


def test_cli_run_prints_log_path(tmp_path):
    p = _cli("run", "step", "--no-live", "--out", str(tmp_path), "--set", "levels=[500, 0]",
             "--set", "t_hold=0.5", "--set", "t_pre=0.2", "--set", "t_post=0.2")
    assert p.returncode == 0, p.stderr
    out = p.stdout.strip().splitlines()
    assert len(out) == 1 and out[0].endswith(".mcap") and Path(out[0]).exists()
    assert LogReader(out[0]).exit_reason == "completed"


def test_cli_dry_run_touches_nothing(tmp_path):
    p = _cli("run", "preload-id", "--dry-run", "--json", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    from procedures.engine import plan_duration

    steps = get("preload-id").plan(load_params("preload-id"), Mechanics())
    assert doc["duration"] == pytest.approx(plan_duration(steps)) and doc["problems"] == []
    assert doc["duration_max"] == pytest.approx(plan_duration(steps, worst=True))
    assert doc["n_steps"] == len(steps) and [s["phase"] for s in doc["steps"][:2]] == ["zero", "ramp"]
    assert list(tmp_path.iterdir()) == []
    p = _cli("run", "preload-id", "--dry-run")
    assert p.returncode == 0 and f"{plan_duration(steps):.1f} s of rig time" in p.stdout
    # parameters beyond the rig limits: non-zero, one line, still nothing written
    p = _cli("run", "preload-id", "--dry-run", "--set", "preloads=[0, 4500]")
    assert p.returncode == 2 and "linear-motor force limit" in p.stderr
    p = _cli("run", "sine-sweep", "--dry-run", "--set", "rig.limits.F_lm_max=500")
    assert p.returncode == 2 and "F_amp" in p.stderr


@pytest.mark.parametrize("args, needle", [
    (["--set", "bogus=1"], "--set bogus: unknown key"),
    (["--set", "T_sweep=3 N"], "T_sweep"),
    (["--set", "rig.limits.nope=1"], "nope"),
    (["--fault", "estop"], "KIND@SECONDS"),
])
def test_cli_bad_input_one_line(args, needle):
    p = _cli("run", "sine-sweep", "--no-live", *args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr


def test_live_view_writes_rrd(tmp_path):
    from procedures.session import run_procedure

    res = run_procedure("step", sets=["levels=[500]", "t_hold=0.5", "t_pre=0.2", "t_post=0.2"],
                        path=tmp_path / "live.mcap", live=None, spawn=False, progress=False)
    assert res.completed
    rrd = tmp_path / "live.rrd"
    assert rrd.exists() and rrd.stat().st_size > 10_000
    assert res.stats["live"] == str(rrd) and res.stats["live_dropped"] == 0
    assert res.stats["live_batches"] >= 10  # 1.1 s of rig time in 0.1 s batches
    rerun = Path(sys.executable).parent / "rerun"
    if rerun.exists():  # the recording loads and holds the plotted entities
        v = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
        assert v.returncode == 0, v.stderr
        pr = subprocess.run([str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60)
        for entity in ("rack_force/F_r_hat", "friction/T_f_hat", "command/F_lm", "residual/F_r_minus_F_r_hat",
                       "events"):
            assert entity in pr.stdout, entity


def test_procedures_command():
    p = _cli("procedures", "--json")
    assert p.returncode == 0
    doc = json.loads(p.stdout)["procedures"]
    assert [d["name"] for d in doc] == ["preload-id", "sine-sweep", "step", "freq-response", "torque-injection",
                                        "low-speed-grid", "centre-reversal"]
    pre = {q["name"]: q for q in doc[0]["params"]}
    assert pre["preloads"]["default"][-1] == 3000.0 and pre["preloads"]["unit"] == "N"
    assert pre["t_measure"]["unit"] == "s"
    sweep = {q["name"]: q for q in doc[1]["params"]}
    assert sweep["F_amp"]["default"] == 750.0 and sweep["f1"]["default"] == 4.0


def test_seed_determinism(sim_run):
    """Lockstep runs are deterministic per seed; `seed` changes the simulated rig's noise."""
    kw = {"levels": [800.0], "t_hold": 0.4, "t_pre": 0.2, "t_post": 0.2}
    a = LogReader(sim_run("step", seed=5, **kw).path).signals(["F_r", "T_sen", "F_r_hat"])
    b = LogReader(sim_run("step", seed=5, sets=["t_rise=0.1"], **kw).path).signals(["F_r", "T_sen", "F_r_hat"])
    c = LogReader(sim_run("step", seed=6, **kw).path).signals(["F_r", "T_sen", "F_r_hat"])
    for k in ("F_r", "T_sen", "F_r_hat"):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["T_sen"], c["T_sen"])
