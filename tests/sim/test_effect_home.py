"""An effect carries what diagnose advises on it: a user effect file gets its excitation check and
its separating experiment into `diagnose` as a built-in effect does, a check that returns no record
is one line naming the file, and the example of docs/how-to/add-an-effect.md loads with its check
and a run that passes the plan checks. (A hook that raises: tests/sim/test_effect_user_errors.py.)"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

from epsrig.cli import main
from epsrig.config import config_path
from estimator.effects import library
from estimator.params import load_params
from identification.effect_data import prepare_log
from identification.experiment_design import LogsExcitation, excitation

PAGE = Path(__file__).resolve().parents[2] / "docs" / "how-to" / "add-an-effect.md"

#: rotor acceleration RMS in sliding that the check asks for: a constant-speed preload-id has ~40
#: rad/s^2 (the speed changes between windows), a frequency response several hundred
MIN_ACCEL = 200.0

MESH_IMPACT = f'''import numpy as np
from estimator.effects import Effect, Experiment, Param, excitation_record


def columns(sig, nl):
    return {{"c_mesh": sig["u"] * np.abs(sig["domega"])}}


def excitation(data):
    dw = data.sliding("domega")
    rms = float(np.sqrt(np.mean(dw * dw))) if len(dw) else 0.0
    return excitation_record(rms, {MIN_ACCEL}, f"rotor acceleration {{rms:.0f}} rad/s^2 RMS in sliding")


EFFECT = Effect(name="mesh_impact", summary="gear-mesh friction rising with the rotor acceleration",
                doc="-", equation="T_extra = c_mesh u |domega|", params=[Param("c_mesh", "Nm s^2", 0.0)],
                uses=("omega_rot",), columns_fn=columns, excitation_fn=excitation,
                experiment=Experiment("freq-response", {{"f1": 6.0, "T_sweep": 20.0}}))
'''


def _diagnose_json(capsys, log, effect_file) -> dict:
    argv = ["diagnose", str(log), "--params", str(config_path("eps.toml")), "--effect-file", str(effect_file),
            "--rig", "sim", "--json"]
    assert main(argv) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out)


def test_a_user_effects_check_and_experiment_reach_diagnose(preload_log, tmp_path, capsys):
    f = tmp_path / "mesh_impact.py"
    f.write_text(MESH_IMPACT)
    doc = _diagnose_json(capsys, preload_log, f)
    un = {u["effect"]: u for u in doc["unexcited"]}
    assert "mesh_impact" in un, sorted(un)
    u = un["mesh_impact"]
    assert u["excited"] is False and u["threshold"] == MIN_ACCEL and u["value"] < MIN_ACCEL, u
    assert u["figure"].startswith("rotor acceleration ") and u["figure"].endswith(" rad/s^2 RMS in sliding")
    sugg = [s for s in doc["next_experiments"] if "mesh_impact" in s["separates"]]
    assert len(sugg) == 1, doc["next_experiments"]
    s = sugg[0]
    # numbers given in the file are written as the command line takes them
    assert s["command"] == "epsrig run freq-response --rig sim --set f1=6.0 --set T_sweep=20.0", s
    assert u["figure"] in s["why"]
    assert main(shlex.split(s["command"])[1:] + ["--dry-run"]) == 0


#: a check that returns a bare number instead of its record
NO_RECORD = MESH_IMPACT.replace("    return excitation_record(", "    return rms\n    excitation_record(")


def test_a_check_that_returns_no_record_is_one_line_naming_the_file(preload_log, tmp_path, capsys):
    f = tmp_path / "mesh_impact.py"
    f.write_text(NO_RECORD)
    code = main(["diagnose", str(preload_log), "--params", str(config_path("eps.toml")), "--effect-file", str(f)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"epsrig: error: effect file {f.resolve()}: mesh_impact.excitation_fn must return a dict "
                      "with excited, value, threshold, figure, or None (got float)"), err[0]


def test_the_pages_example_loads_with_its_check_and_experiment(preload_log, tmp_path):
    """The complete example of the how-to page, as a file: the check reads the logs (the short
    preload-id turns the wheel less than the wind-up needs) and the suggested run passes the plan."""
    code = re.search(r"^```python\n(.*?)^```", PAGE.read_text(), re.S | re.M).group(1)
    f = tmp_path / "seal_friction.py"
    f.write_text(code)
    eff = library([f])["seal_windup"]
    P = load_params(config_path("eps.toml"))
    rec = eff.excitation(LogsExcitation([prepare_log(preload_log, P)], 0))
    assert rec["excited"] is False and rec["threshold"] == 2.0 and 0.1 < rec["value"] < 2.0, rec
    assert excitation([prepare_log(preload_log, P)], 0, library([f]))["seal_windup"] == rec
    x = eff.experiment
    assert (x.procedure, x.params, x.quick) == ("preload-id", {"omega_rot": "[5.0, 40.0]", "t_measure": "1.5"}, None)
    sets = [a for k, v in x.params.items() for a in ("--set", f"{k}={v}")]
    assert main(["run", x.procedure, "--rig", "sim", *sets, "--dry-run"]) == 0
