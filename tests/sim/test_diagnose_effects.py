"""`diagnose` on the simulated rig (full protocol stack), the fast subset of the study in
benchmarks/bench_diagnose_study.py (figures in docs/explanation/diagnosis.md):

- no hidden effect, on the matched plant and with the mismatch world on: verdict none, and every
  candidate says why it was not named;
- a hidden effect is named, and adding it lowers the error on a run it was NOT fitted on (a second
  seed of the same rig: held out); the Stribeck rise is named from the low-speed-grid experiment;
- friction that depends on the direction of the rack force (no library effect): verdict none, the
  pointer ranks F_r or sign(F_r) first, and the effect file `effects new --from` writes loads, fits
  and lowers the held-out error;
- two hidden effects: both named, in order (forward selection).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from benchmarks.study_worlds import Case, case_logs, cases, effect_case
from epsrig.config import config_path
from estimator.params import load_params
from identification.compare import compare_one
from identification.diagnose import diagnose
from identification.effect_data import prepare_log
from identification.effect_fit import fit_effects

CASES = cases()


@pytest.fixture(scope="module")
def params():
    return load_params(config_path("eps.toml"))


@pytest.fixture(scope="module")
def study_root(tmp_path_factory):
    """The logs' folder: $EPSRIG_STUDY_LOGS (shared with the benchmark, logs made once) or a temp one."""
    d = os.environ.get("EPSRIG_STUDY_LOGS")
    return Path(d) if d else tmp_path_factory.mktemp("diagnose_study")


def _logs(root, key: str, case: Case, seed: int, params):
    return [prepare_log(p, params) for p in case_logs(key, case, seed, root, quick=True)]


def _held_out(root, key: str, case: Case, proc: str, params):
    """The run of `proc` of a second seed (1) of the same world: data the fit has not seen."""
    return prepare_log(case_logs(key, case, 1, root, quick=True, only=proc)[0], params)


def _why(doc) -> list:
    return [(r["name"], round(r["error_reduction"], 3), r["why_not"]) for r in doc.effects]


@pytest.mark.parametrize("key,seed", [("matched:none", 0), ("matched:none", 1), ("variant:all", 0)])
def test_no_hidden_effect_gives_none(key, seed, study_root, params):
    doc = diagnose(_logs(study_root, key, CASES[key], seed, params), params)
    assert doc.verdict == "none" and doc.effects_named == [], _why(doc)
    # every candidate says why it was not named
    assert all(r["why_not"] and not r["named"] for r in doc.effects)
    assert doc.test["gap_s"] > 0 and doc.test["margin"] == 0.5e-3
    z = doc.baseline["zero_check"]
    assert z is not None and z["blocks"] >= 50 and abs(z["T_sen_mean"]) < 0.01, z


#: the matched plant (the study names these; signal_delay and position_friction are not named by the
#: corrected test on these short runs: figures in docs/explanation/diagnosis.md)
NAMED = ["inertia_error", "rotor_angle_ripple", "stribeck", "friction_drift"]


@pytest.mark.parametrize("name", NAMED)
def test_hidden_effect_is_named_and_helps_held_out(name, study_root, params):
    key = f"matched:{name}"
    logs = _logs(study_root, key, CASES[key], 0, params)
    doc = diagnose(logs, params)
    assert doc.verdict == name, _why(doc)
    row = {r["name"]: r for r in doc.effects}[name]
    assert row["named"] and row["why_not"] == [] and row["flexibility"]["beats_basis"] and row["flexibility"]["beats_steps"]
    before, _ = fit_effects(logs, params, [])
    after, _ = fit_effects(logs, params, [name])
    # held out: a new run (seed 1) of the same rig, the sweep (or the low-speed grid for Stribeck)
    val = _held_out(study_root, key, CASES[key], "low-speed-grid" if name == "stribeck" else "sine-sweep", params)
    b, a = compare_one(val, before), compare_one(val, after)
    assert a["friction_sliding"]["rmse"] < 0.9 * b["friction_sliding"]["rmse"], (b["friction_sliding"],
                                                                                  a["friction_sliding"])


def test_direction_dependent_friction_points_at_the_rack_force(study_root, params, tmp_path):
    key = "variant:quadrant_friction"
    logs = _logs(study_root, key, CASES[key], 0, params)
    doc = diagnose(logs, params)
    assert doc.verdict == "none", _why(doc)
    pt = doc.pointer
    # the sweep pulls and pushes: the load-direction test finds the dependence and comes first
    assert pt["structure"] and pt["load_direction"] and pt["signal"] == "sign(F_r)", pt["text"]
    assert doc.load_direction["significant"] and pt["p_value"] == doc.load_direction["p_value"]
    # the user effect file for that signal loads, fits and lowers the held-out error
    from epsrig.cli import main

    f = tmp_path / "dirload.py"
    old = sys.argv
    try:
        sys.argv = ["epsrig", "effects", "new", "dirload", "--from", "F_r", "--out", str(f)]
        assert main() == 0
    finally:
        sys.argv = old
    before, _ = fit_effects(logs, params, [])
    after, fr = fit_effects(logs, params, ["dirload"], effect_files=[str(f)])
    assert [e.name for e in after.effects] == ["dirload"]
    val = _held_out(study_root, key, CASES[key], "sine-sweep", params)
    b, a = compare_one(val, before), compare_one(val, after)
    assert a["friction_sliding"]["rmse"] < 0.9 * b["friction_sliding"]["rmse"]


def test_two_effects_are_named_in_order(study_root, params):
    case = effect_case(("inertia_error", "rotor_angle_ripple"), mismatch=False)
    doc = diagnose(_logs(study_root, "matched:inertia+ripple", case, 0, params), params)
    assert set(doc.effects_named) == {"inertia_error", "rotor_angle_ripple"}, _why(doc)
    assert doc.verdict == doc.effects_named[0]
    assert doc.selection[0]["named"] == doc.verdict


#: the library's ripple at its true order, under another name: it explains what rotor_angle_ripple does
RIPPLE_TWIN = '''import numpy as np
from estimator.effects import Effect, Param


def columns(sig, nl):
    return {"b_cos": np.cos(6.0 * sig["phi_rot"]), "b_sin": np.sin(6.0 * sig["phi_rot"])}


EFFECT = Effect(name="ripple_twin", summary="order-6 ripple", doc="-", equation="T_extra = b_cos cos 6phi + b_sin sin 6phi",
                params=[Param("b_cos", "Nm", 0.0), Param("b_sin", "Nm", 0.0)], uses=("phi_rot",), columns_fn=columns)
'''


def test_a_candidate_that_passed_but_was_not_named_says_why(study_root, params, tmp_path):
    """Forward selection: a twin of the named effect passes the first step on its own and fails once the
    named effect is in the baseline; with max_effects=1 a second significant candidate is not tested."""
    key = "matched:rotor_angle_ripple"
    logs = _logs(study_root, key, CASES[key], 0, params)
    f = tmp_path / "ripple_twin.py"
    f.write_text(RIPPLE_TWIN)
    cands = ["rotor_angle_ripple", "ripple_twin", "backlash"]
    doc = diagnose(logs, params, effect_files=[str(f)], candidates=cands)
    rows = {r["name"]: r for r in doc.effects}
    named = doc.effects_named
    assert len(named) == 1 and named[0] in ("rotor_angle_ripple", "ripple_twin"), _why(doc)
    other = rows[({"rotor_angle_ripple", "ripple_twin"} - set(named)).pop()]
    assert other["significant"] and not other["named"]
    assert other["why_not"][0].startswith(f"not significant once {named[0]} joined the baseline: "), other["why_not"]
    one = diagnose(logs, params, effect_files=[str(f)], candidates=cands, max_effects=1)
    other = {r["name"]: r for r in one.effects}[({"rotor_angle_ripple", "ripple_twin"} - set(one.effects_named)).pop()]
    assert other["why_not"] == [f"not tested after {one.effects_named[0]}: at most 1 effects are named"]


def test_two_effects_that_hide_each_other_are_named_by_the_pair_stage(study_root, params):
    """Signal delay and temperature drift on the short runs: neither removes enough alone to pass its
    test, the two together do, and each passes given the other: the pair stage names both."""
    case = effect_case(("signal_delay", "friction_drift"), mismatch=False)
    logs = _logs(study_root, "matched:delay+drift", case, 0, params)
    cands = ["signal_delay", "friction_drift", "load_quadratic"]
    doc = diagnose(logs, params, candidates=cands)
    ps = doc.pair_stage
    assert ps is not None and ps["pairs_of_all"] == 3, _why(doc)
    # no single passes on its own: that is what the pair stage is for
    assert all(r["p_value"] >= doc.test["alpha"] / doc.test["bonferroni_m"] for r in doc.effects)
    assert set(doc.effects_named) == {"signal_delay", "friction_drift"}, ps["tried"]
    pair = next(t for t in ps["tried"] if set(t["pair"]) == set(doc.effects_named))
    assert pair["p_value"] < ps["level"] and all(not g["why_not"] for g in pair["given_other"].values())
    rows = {r["name"]: r for r in doc.effects}
    assert rows["signal_delay"]["named_with"] == "friction_drift" and rows["load_quadratic"]["why_not"]
    # the late signal is omega_rot, which the estimator's observer speed hardly leans on: the user is
    # told that the refit cannot buy much rack-force accuracy there
    assert any(c.startswith("signal_delay: omega_rot is late") for c in doc.cautions), doc.cautions


def test_refit_keeps_the_load_direction_the_diagnosis_scored(study_root, params):
    """The load-direction term in the refit: eq. (3) per quadrant, as the diagnosis' baseline fits it,
    written as a 4Q map; on the direction-dependent world (load term doubled for F_r < 0) the q4/q1
    load gains come out near the truth's 2 and the held-out friction error is lower than with eq. (3)
    alone. By default only when the starting params have a 4Q map (config/eps.toml has none)."""
    key = "variant:quadrant_friction"
    logs = _logs(study_root, key, CASES[key], 0, params)
    with_ld, fr = fit_effects(logs, params, [], load_direction=True)
    without, fr0 = fit_effects(logs, params, [])
    assert "load_direction" not in fr0.effects and without.estimator.friction_source == "linear"
    assert "load_direction" in fr.effects and with_ld.estimator.friction_source == "auto"
    assert with_ld.effects == [] and with_ld.friction_map.signed
    q = with_ld.friction_map.quadrants
    # 15 %: the quick runs' sweep is 8 s; the fitted kr's own CI is a few %. q3/q2 is not checked: the
    # one-sign preload-id leaves q3 (omega < 0, F < 0) to the short sweep's few rows (q3 kr came out 0)
    assert abs(q["q4"].kr / q["q1"].kr - 2.0) < 0.3, q
    val = _held_out(study_root, key, CASES[key], "sine-sweep", params)
    a, b = compare_one(val, with_ld)["friction_sliding"]["rmse"], compare_one(val, without)["friction_sliding"]["rmse"]
    assert a < 0.8 * b, (a, b)
    # params with a 4Q map keep it in the next refit
    _, fr2 = fit_effects(logs, with_ld, [])
    assert "load_direction" in fr2.effects


def test_unfitted_bristle_stiffness_is_a_caution(study_root, params):
    """The gross-sliding rows depend on sigma0: params without a LuGre fit say so, fitted ones do not."""
    key = "matched:none"
    logs = _logs(study_root, key, CASES[key], 0, params)
    doc = diagnose(logs, params, candidates=["torque_offset"])
    assert len(doc.cautions) == 1 and "fit lugre" in doc.cautions[0]
    fitted = params.model_copy(update={"fit": {"lugre": {"sigma0": params.lugre.sigma0}}})
    assert diagnose(logs, fitted, candidates=["torque_offset"]).cautions == []
