"""Simulated runs checked before they are pooled (identification/pooling.py): two simulated units'
preload runs pooled in `fit friction` stop with one line naming the log of the other unit; a faulted
sweep is left out of `compare` and `diagnose` with a note, a faulted preload run keeps its windows
before the fault."""

from __future__ import annotations

import json

import pytest
from conftest import SHORT

from epsrig.cli import main
from epsrig.errors import EpsrigError
from identification import pooling

OTHER_UNIT = ["rig.sim.friction.k0_pos=0.075", "rig.sim.friction.k0_neg=0.15"]  # Table 2: 0.056, 0.1258
SHORT_SWEEP = SHORT["sine-sweep"]


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def two_units(sim_log):
    a = sim_log("preload-id", rig="sim-direct", **SHORT["preload-id"])
    b = sim_log("preload-id", rig="sim-direct", sets=OTHER_UNIT, **SHORT["preload-id"])
    return a, b


@pytest.fixture(scope="module")
def faulted_sweep(sim_log):
    return sim_log("sine-sweep", rig="sim-direct", faults=[("loadcell_dropout", 5.0)], **SHORT_SWEEP)


def test_two_units_preload_runs_stop_naming_the_other_unit(two_units, tmp_path, capsys):
    a, b = two_units
    out = tmp_path / "p.toml"
    code, stdout, err = run_cli(capsys, "fit", "friction", a, b, "--out", out)
    assert code == 2 and stdout == "" and not out.exists()
    assert err == (f"epsrig: error: {b}: another unit than {a}: metadata rig_config.sim.friction.k0_pos = 0.075 "
                   "there 0.056 (+1 more) (--force pools them anyway)\n")
    code, stdout, err = run_cli(capsys, "fit", "friction", a, b, "--force", "--json")
    assert code == 0, err
    assert f"epsrig: warning: {b}: another unit than {a}" in err
    # the per-log maps disagree as well: k0_neg differs by 0.024 Nm, many times its interval
    assert f"epsrig: warning: {b}: its static friction map disagrees with {a}'s beyond their intervals" in err
    doc = json.loads(stdout)
    assert doc["pooling"]["disagreeing"] == str(b)


def test_a_faulted_sweep_is_left_out_of_compare_with_a_note(sine_sweep_log, faulted_sweep, capsys):
    code, out, err = run_cli(capsys, "compare", sine_sweep_log, faulted_sweep, "--params", "eps", "--json")
    assert code == 0, err
    assert f"note: {faulted_sweep}: left out: faulted run (fault: no data from loadcell" in err
    doc = json.loads(out)
    assert [L["log"] for L in doc["logs"]] == [str(sine_sweep_log)] and len(doc["left_out"]) == 1
    code, out, err = run_cli(capsys, "compare", faulted_sweep, "--params", "eps")
    assert code == 2 and err.startswith(f"epsrig: error: {faulted_sweep}: no log left to use (faulted run")


def test_a_faulted_sweep_is_left_out_of_diagnose_with_a_note(preload_log, faulted_sweep, monkeypatch, capsys):
    import epsrig.app._diagnose as D
    import identification.experiment_design as X

    seen = []

    def fake_diagnose(logs, params, effect_files=(), **options):  # the pool diagnose gets, not its statistics
        seen.extend(lg.name for lg in logs)
        raise EpsrigError("stop here")

    monkeypatch.setattr(D, "diagnose_logs", fake_diagnose)
    monkeypatch.setattr(X, "advise", lambda *a, **k: {})
    code, out, err = run_cli(capsys, "diagnose", preload_log, faulted_sweep, "--params", "eps")
    assert code == 2 and err.endswith("epsrig: error: stop here\n")
    assert f"note: {faulted_sweep}: left out: faulted run (fault: no data from loadcell" in err
    assert seen == [str(preload_log)]


def test_fit_friction_keeps_a_faulted_preload_before_its_fault(two_units, sim_log, capsys):
    a, _ = two_units
    cut = sim_log("preload-id", rig="sim-direct", faults=[("loadcell_dropout", 9.0)], **SHORT["preload-id"])
    facts = pooling.log_facts(cut)
    assert facts.faulted and facts.t_fault == pytest.approx(9.0, abs=0.05)
    kept, notes, _ = pooling.screen([a, cut], "static")
    assert list(map(str, kept)) == [str(a), str(cut)] and notes == [f"{cut}: faulted run ({facts.exit_reason}): only its windows before "
                                          f"t = {facts.t_fault:.3f} s are used"]
    kept, notes, _ = pooling.screen([a, cut], "compare")
    assert list(map(str, kept)) == [str(a)] and notes[0].startswith(f"{cut}: left out: faulted run")
