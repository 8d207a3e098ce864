"""`epsrig estimate`: JSON contract, --no-fc, --smoother, --out, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from epsrig.log import LogReader, LogWriter
from estimator import estimate_log_arrays
from estimator.params import EpsParams

SIG = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r"]


def epsrig(*args):
    return subprocess.run([sys.executable, "-m", "epsrig.cli", *map(str, args)], capture_output=True, text=True)


def test_estimate_json_matches_library(step_log, tmp_path):
    out = tmp_path / "est.mcap"
    r = epsrig("estimate", step_log, "--params", "eps", "--json", "--smoother", "--out", out)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    for k in ("rmse", "rmse_rel_rms", "max_abs"):
        assert isinstance(doc[k], float) and doc[k] > 0
    s = LogReader(step_log).signals(SIG)
    lib = estimate_log_arrays(EpsParams(), s)
    e = lib["F_r_hat"] - s["F_r"]
    ok = np.isfinite(e)
    assert doc["rmse"] == pytest.approx(float(np.sqrt(np.mean(e[ok] ** 2))), rel=1e-9)
    assert doc["rmse_rel_rms"] == pytest.approx(doc["rmse"] / float(np.sqrt(np.mean(s["F_r"][ok] ** 2))), rel=1e-9)
    assert doc["smoother"]["rmse"] < doc["rmse"]
    # the written log: /estimator with F_r_hat identical to the library run
    w = LogReader(out).signals(["F_r_hat", "F_r_smooth"], topic="/estimator")
    np.testing.assert_array_equal(w["F_r_hat"], lib["F_r_hat"])
    r2 = epsrig("estimate", step_log, "--params", "eps", "--json", "--no-fc")
    assert r2.returncode == 0, r2.stderr
    assert json.loads(r2.stdout)["rmse"] > 3 * doc["rmse"]


def test_estimate_errors_are_one_line(tmp_path):
    bad = tmp_path / "nophi.mcap"
    with LogWriter(bad, metadata={"procedure": "test"}) as w:
        w.add_signals("/signals", ["T_sen", "T_em", "omega_rot"])
        w.write_block("/signals", np.arange(10) * 1e-3, np.zeros((10, 3)))
    r = epsrig("estimate", bad, "--params", "eps", "--json")
    assert r.returncode == 2 and r.stdout == ""
    assert "phi_rot" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = epsrig("estimate", bad, "--params", tmp_path / "missing.toml")
    assert r.returncode == 2 and "missing.toml" in r.stderr
    r = epsrig("estimate", bad, "--params", "eps", "--set", "estimator.q_dF=-1")
    assert r.returncode == 2 and "q_dF" in r.stderr


def test_estimate_without_F_r_reports_nulls(tmp_path):
    path = tmp_path / "noF.mcap"
    n = 500
    with LogWriter(path, metadata={"procedure": "test"}) as w:
        w.add_signals("/signals", ["T_sen", "T_em", "omega_rot", "phi_rot"])
        w.write_block("/signals", np.arange(n) * 1e-3, np.zeros((n, 4)))
    r = epsrig("estimate", path, "--params", "eps", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["rmse"] is None and doc["n"] == n
