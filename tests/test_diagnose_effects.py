"""Issue 7 acceptance on the simulated rig (full stack: engine, drivers, emulators, plant):
for each hidden simulator effect, on a preload-id run plus a sine-sweep run, `diagnose` names the
effect with error_reduction >= 0.5, and after adding it the friction-model RMSE and the rack-force RMS
error fall; with no hidden effect (several seeds) the verdict is "none". A torque-sensor offset is
found in preload-id's zero check (at rest, wheel released, no force: the true T_sen is zero).

Effects that these two procedures cannot separate (see docs/sections/80-compare-diagnose-effects.md
for the figures and the procedure that would) are checked for the weaker property that matters most:
no false attribution (the verdict is the effect itself or "none").
"""

from __future__ import annotations

import pytest

from epsrig.config import config_dir
from estimator.params import load_params
from identification.compare import compare_one
from identification.diagnose import diagnose
from identification.effect_fit import fit_effects, prepare_log

PRELOAD = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [5.0, 20.0], "reps": 1,
           "t_settle": 0.2, "t_measure": 0.4, "t_return": 1.0}
SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}

E = "rig.sim.effects"
#: effect -> (rig --set strings, preload-id parameter changes). Parameters are the simulator's
#: defaults except where a procedure setting makes the effect observable (see the README section).
CASES = {
    # low speeds in the preload grid: the Stribeck rise lives below ~3 rad/s
    "stribeck": ([f"{E}.stribeck.enabled=true"], {"omega_rot": [1.0, 2.0, 5.0, 20.0]}),
    # long strokes: the position dependence lives towards the rack ends
    "position_friction": ([f"{E}.position_friction.enabled=true"], {"omega_rot": [5.0, 40.0], "t_measure": 1.5}),
    "rotor_angle_ripple": ([f"{E}.rotor_angle_ripple.enabled=true"], {"omega_rot": [2.0, 5.0, 20.0]}),
    "signal_delay": ([f"{E}.signal_delay.enabled=true"], {}),
    # a warm gear cooling down during the runs (small thermal mass: the temperature range of a long
    # warm-up run compressed into seconds)
    "friction_drift": ([f"{E}.friction_drift.enabled=true", "rig.sim.temperature.C_th=60",
                        "rig.sim.temperature.temp_initial=60"], {}),
    "load_quadratic": ([f"{E}.load_quadratic.enabled=true"], {}),
    "inertia_error": ([f"{E}.inertia_error.enabled=true"], {}),
    "backlash": ([f"{E}.backlash.enabled=true"], {}),
    "torque_offset": ([f"{E}.torque_offset.enabled=true"], {}),
}
#: the run on which the rack-force estimate must improve: the sine sweep, except where the effect does
#: not act in it (the 0-4 Hz sweep keeps the rack within +-15 mm, where position_friction is < 3 mNm;
#: the long preload-id strokes reach +-40 mm)
VALIDATION_LOG = {"position_friction": 0}
#: not separable on these preload-id + sine-sweep runs with the logged signals (figures and the
#: separating procedure in the README section and the issue notes)
NOT_SEPARABLE = {"stribeck", "backlash"}
#: effects that act on the sensor reading only: while sliding a T_sen offset is exactly a shift of k0+
#: against k0- (the baseline absorbs it, the sliding friction fit is unchanged); the preload-id zero
#: check (at rest, wheel free, true T_sen = 0) identifies it
SENSOR_ONLY = {"torque_offset"}


@pytest.fixture(scope="module")
def base_params(sim_log):
    """The params file with the rig's output lead identified (as `fit lugre` does) on a sweep of
    the rig without hidden effect: the lead is a property of the rig, not of the paper's model."""
    from identification.output_lead import lead_from_logs

    p = load_params(config_dir() / "eps.toml")
    lead = lead_from_logs([str(sim_log("sine-sweep", **SWEEP, seed=0, sets=[]))], p).lead
    return p.model_copy(update={"estimator": p.estimator.model_copy(update={"output_lead": lead})})


def _logs(sim_log, sets, pre, params, seed=0):
    lp = sim_log("preload-id", **{**PRELOAD, **pre}, seed=seed, sets=sets, rig="sim-direct")
    ls = sim_log("sine-sweep", **SWEEP, seed=seed, sets=sets, rig="sim-direct")
    return [prepare_log(lp, params), prepare_log(ls, params)]


@pytest.mark.parametrize("name", list(CASES))
def test_hidden_effect_is_named(name, sim_log, base_params):
    sets, pre = CASES[name]
    logs = _logs(sim_log, sets, pre, base_params)
    doc = diagnose(logs, base_params)
    best = {r["name"]: r for r in doc["effects"]}[name]
    print(f"\n{name}: verdict {doc['verdict']}, error_reduction {best['error_reduction']:.3f}, "
          f"p {best['p_value']:.2g}; {doc['explanation']}")
    if name in NOT_SEPARABLE:
        assert doc["verdict"] in (name, "none"), doc["verdict"]
        before, _ = fit_effects(logs, base_params, [])
        after, _ = fit_effects(logs, base_params, [name])
        b, a = compare_one(logs[1], before), compare_one(logs[1], after)
        print(f"  (added anyway) sweep friction {b['friction']['rmse']:.4f} -> {a['friction']['rmse']:.4f} Nm, "
              f"rack force {b['rack_force']['rmse']:.1f} -> {a['rack_force']['rmse']:.1f} N")
        return
    assert doc["verdict"] == name, [(r["name"], round(r["error_reduction"], 3)) for r in doc["effects"]]
    assert best["error_reduction"] >= 0.5, best
    before, _ = fit_effects(logs, base_params, [])
    after, _ = fit_effects(logs, base_params, [name])
    assert [e.name for e in after.effects] == [name]
    pre_b, pre_a = compare_one(logs[0], before), compare_one(logs[0], after)
    sw_b, sw_a = compare_one(logs[1], before), compare_one(logs[1], after)
    print(f"  sweep friction rmse {sw_b['friction']['rmse']:.4f} -> {sw_a['friction']['rmse']:.4f} Nm, "
          f"rack force rms {sw_b['rack_force']['rmse']:.1f} -> {sw_a['rack_force']['rmse']:.1f} N; "
          f"preload sliding friction {pre_b['friction_sliding']['rmse']:.4f} -> "
          f"{pre_a['friction_sliding']['rmse']:.4f} Nm")
    # the validation run (the sine sweep unless noted): friction model and rack-force estimate improve
    i = VALIDATION_LOG.get(name, 1)
    val_b, val_a = (pre_b, pre_a) if i == 0 else (sw_b, sw_a)
    print(f"  validation run {logs[i].procedure}: friction {val_b['friction']['rmse']:.4f} -> "
          f"{val_a['friction']['rmse']:.4f} Nm, rack force {val_b['rack_force']['rmse']:.1f} -> "
          f"{val_a['rack_force']['rmse']:.1f} N")
    assert val_a["friction"]["rmse"] < val_b["friction"]["rmse"]
    assert val_a["rack_force"]["rmse"] < val_b["rack_force"]["rmse"]
    # both runs together: the friction in gross sliding (where eq. 3 holds) is modelled better
    if name in SENSOR_ONLY:
        assert best["evidence"] == "zero check", best
        assert _pooled(pre_a, sw_a) <= 1.01 * _pooled(pre_b, sw_b)
        assert abs(after.effects[0].params["T_sen_offset"] - 0.15) < 0.02, after.effects[0].params
    else:
        assert _pooled(pre_a, sw_a) < _pooled(pre_b, sw_b)


def _pooled(*models) -> float:
    n = sum(m["friction_sliding"]["n"] for m in models)
    return (sum(m["friction_sliding"]["n"] * m["friction_sliding"]["rmse"] ** 2 for m in models) / n) ** 0.5


#: seeds 6 and 16 are the two of a 40-seed study (README section) where the best candidate (backlash)
#: comes closest to the 0.5 mNm size threshold (0.483 and 0.488 mNm): a looser criterion shows there first
@pytest.mark.parametrize("seed", [0, 1, 2, 6, 16])
def test_no_hidden_effect_gives_none(seed, sim_log, base_params):
    logs = _logs(sim_log, [], {}, base_params, seed=seed)
    doc = diagnose(logs, base_params)
    assert doc["verdict"] == "none", [(r["name"], r["error_reduction"], r["p_value"]) for r in doc["effects"]]
    # the contract shape
    assert set(doc) >= {"baseline", "effects", "signals", "verdict"}
    # the preload-id zero check was found and reads no offset
    z = doc["baseline"]["zero_check"]
    assert z is not None and z["blocks"] >= 50 and abs(z["T_sen_mean"]) < 0.01, z
    assert set(doc["baseline"]) >= {"rmse", "rmse_rel_std"}
    for r in doc["effects"]:
        assert set(r) >= {"name", "error_reduction", "significant", "params"}
    assert all(set(s) >= {"name", "explained"} for s in doc["signals"])
