"""The experiment advice of `diagnose` on the simulated standard pair (identification.experiment_design):
the effects the pair cannot excite are reported unexcited with the procedure that excites them, the
centre-reversal run names backlash by the lash test, negative preloads separate a torque-gain error
from kr, and the JSON and text output carry the advice."""

from __future__ import annotations

import math

import pytest

from epsrig.cli import main
from epsrig.config import config_path
from estimator.params import load_params
from identification import experiment_design as X

PRELOAD = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [2.0, 5.0, 20.0], "reps": 1,
           "t_settle": 0.2, "t_measure": 0.4, "t_return": 1.0}
SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}


@pytest.fixture(scope="module")
def pair(sim_log):
    from identification.diagnose import diagnose
    from identification.effect_data import prepare_log

    P = load_params(config_path("eps.toml"))
    logs = [prepare_log(sim_log("preload-id", rig="sim-direct", **PRELOAD), P), prepare_log(sim_log("sine-sweep", rig="sim-direct", **SWEEP), P)]
    doc = diagnose(logs, P)
    return P, logs, doc


def test_standard_pair_reports_what_it_cannot_excite(pair):
    P, logs, doc = pair
    adv = X.advise(doc, logs, P)
    un = {u["effect"]: u for u in adv["unexcited"]}
    # preload-id at >= 2 rad/s and a sweep: no steady sliding at low speed, no rest at the centre
    # under both force signs (the sweep's negative forces keep torque_gain off this list, but its
    # column stays collinear with kr: below)
    assert {"stribeck", "backlash"} <= set(un), sorted(un)
    assert all(u["figure"] for u in un.values())
    by = {s["procedure"]: s for s in adv["next_experiments"]}
    assert "stribeck" in by["low-speed-grid"]["separates"]
    assert "backlash" in by["centre-reversal"]["separates"]
    assert "torque_gain" in by["preload-id"]["separates"]
    # the zero check of preload-id tells a sensor offset from k0+/k0-: no such group
    assert not any("torque_offset" in g["effects"] and "k0" in g["effects"] for g in adv["ambiguous"])
    # a motor torque-gain error scales like kr+ against kr- with one load sign
    assert any({"kr", "torque_gain"} <= set(g["effects"]) for g in adv["ambiguous"])
    assert adv["lash_test"] is None


def test_centre_reversal_names_backlash_by_the_lash_test(pair, sim_log):
    from identification.effect_data import prepare_log

    P, logs, doc = pair
    cr = {"n_cycles": 2, "t_hold": 0.8}
    with_lash = prepare_log(sim_log("centre-reversal", rig="sim-direct", **cr, sets=["rig.sim.effects.backlash.enabled=true"]), P)
    adv = X.advise(doc, logs + [with_lash], P)
    lt = adv["lash_test"]
    assert lt["significant"] and abs(lt["lash"] - 3e-4) < 2e-5, lt     # the configured 0.3 mm
    assert "backlash" not in {u["effect"] for u in adv["unexcited"]}
    assert X.named(doc, adv) == ["backlash"]
    without = prepare_log(sim_log("centre-reversal", rig="sim-direct", **cr), P)
    lt0 = X.advise(doc, logs + [without], P)["lash_test"]
    assert not lt0["significant"] and abs(lt0["lash"]) < 2e-5, lt0
    assert not math.isnan(lt0["compliance"])


def test_negative_preloads_separate_a_torque_gain_error_from_kr(sim_log):
    """A 3 % motor torque-constant error against the asymmetric kr+ / kr- of the plant: with one load
    sign the gain column is collinear with kr (undetermined); with both it is fitted within 1 %."""
    from identification.diagnose import diagnose
    from identification.effect_data import prepare_log

    P = load_params(config_path("eps.toml"))
    sets = ["rig.sim.mismatch.torque_constant.enabled=true", "rig.sim.mismatch.torque_constant.error=0.03"]
    kw = {"omega_rot": [5.0, 20.0], "reps": 1, "t_settle": 0.2, "t_measure": 0.4, "t_return": 1.0,
          "order": "random"}
    out = {}
    for name, pre in (("one sign", [0.0, 1500.0, 3000.0]), ("both", [-3000.0, 0.0, 3000.0])):
        logs = [prepare_log(sim_log("preload-id", rig="sim-direct", preloads=pre, **kw, sets=sets), P)]
        doc = diagnose(logs, P, candidates=["torque_offset"])
        out[name] = X.advise(doc, logs, P)
    one, both = out["one sign"], out["both"]
    assert not one["torque_gain"]["determined"]
    assert any({"kr", "torque_gain"} <= set(g["effects"]) for g in one["ambiguous"])
    assert "torque_gain" in {u["effect"] for u in one["unexcited"]}
    tg = both["torque_gain"]
    assert tg["determined"] and abs(tg["gain_error"] - 0.03) < 0.01, tg
    assert not any("torque_gain" in g["effects"] for g in both["ambiguous"])
    assert tg["kr_pos"] > 0 and tg["kr_neg"] > 0


def test_diagnose_json_and_text_carry_the_advice(sim_log, capsys):
    import json

    paths = [str(sim_log("preload-id", rig="sim-direct", **PRELOAD)), str(sim_log("sine-sweep", rig="sim-direct", **SWEEP))]
    params = str(config_path("eps.toml"))
    assert main(["diagnose", *paths, "--params", params, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"ambiguous", "unexcited", "next_experiments", "lash_test", "torque_gain"} <= set(doc)
    for s in doc["next_experiments"]:
        assert set(s) >= {"procedure", "params", "separates", "why", "command"}
    assert main(["diagnose", *paths, "--params", params]) == 0
    err = capsys.readouterr().err
    assert "next experiment (separates" in err and "epsrig run low-speed-grid" in err
