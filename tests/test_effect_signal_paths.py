"""Every signal an effect uses reaches it on every path: the online estimator of `run` (the log's
/estimator channel), the offline `estimate` and `compare` give the same rack-force error for the same
params on the same log, with effects that use the logged temperature and rack position."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.config import config_dir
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
    params.write_text((config_dir() / "eps.toml").read_text() + EFFECTS)
    res = sim_run("sine-sweep", rig="sim-direct", sets=WARM, params=str(params), **SWEEP)
    assert res.code == 0, res.reason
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
