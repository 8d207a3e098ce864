"""A friction drift against a preload schedule that runs in time order: either separated (named,
with the simulator's alpha) or reported ambiguous with the experiment that separates it, the
preload-id in a random order, which then names it on its own (signal-level rig, fixed seeds).

World (benchmarks.study_worlds.EFFECT_SETS): the gear cools from 60 degC towards 25 degC with
R_th C_th = 30 s, alpha = -0.01 /degC, so on the given schedule the temperature falls while the
preload rises. Measured with the mismatch world on (the study's standard pair, seeds 0-2): named on
the pair in 3 of 3, alpha -0.01132, -0.01132, -0.01133.
"""

from __future__ import annotations

import json

from benchmarks.study_worlds import EFFECT_SETS
from epsrig.app import diagnose_data
from epsrig.config import config_path
from estimator.params import load_params
from identification import experiment_design as X
from identification.effect_data import prepare_log

DRIFT = list(EFFECT_SETS["friction_drift"][0])
ALPHA = -0.01        # 1/degC  rig.sim.effects.friction_drift.alpha
PRE = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [2.0, 5.0, 20.0], "reps": 1, "t_settle": 0.2,
       "t_measure": 0.4, "t_return": 1.0}
SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}


def _value(v: str):
    """A `--set` value as the procedure config takes it (numbers and lists JSON, else the string)."""
    try:
        return json.loads(v)
    except ValueError:
        return v


def _decide(paths, P):
    return diagnose_data([prepare_log(p, P) for p in paths], P, quick=True)


def _alpha(res):
    return res.diagnosis.row("friction_drift")["params"]["alpha"]


def test_drift_on_a_time_ordered_schedule_is_separated_or_sent_to_a_random_schedule(sim_log):
    P = load_params(config_path("eps.toml"))
    pair = [sim_log("preload-id", rig="sim-direct", **PRE, seed=3, sets=DRIFT),
            sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=4, sets=DRIFT)]
    doc = _decide(pair, P)
    sep = [s for s in doc.advice["next_experiments"] if "friction_drift" in s["separates"]]
    grouped = any("friction_drift" in g["effects"] for g in doc.advice["ambiguous"])
    if "friction_drift" in doc.named:
        # separated: the fitted alpha is the simulator's within 25 % (the mismatch world's figures
        # are 13 % high, the eq. (3) gains absorb part of the level change)
        assert abs(_alpha(doc) - ALPHA) < 0.25 * abs(ALPHA), _alpha(doc)
        assert not grouped, doc.advice["ambiguous"]
    else:
        assert grouped and sep, doc.advice
        assert sep[0]["procedure"] == "preload-id" and sep[0]["params"]["order"] == "random"
    # the separating experiment on its own: the random order names the drift with its alpha
    proc, _, quick = X.EXPERIMENTS["friction_drift"]
    kw = {k: _value(v) for k, v in quick.items()}
    rnd = _decide([sim_log(proc, rig="sim-direct", **kw, seed=5, sets=DRIFT)], P)
    assert "friction_drift" in rnd.named, [(r["name"], r["why_not"]) for r in rnd.diagnosis.effects[:2]]
    assert abs(_alpha(rnd) - ALPHA) < 0.25 * abs(ALPHA), _alpha(rnd)


def test_a_drift_grouped_with_any_effect_gets_the_random_schedule():
    """Drift collinear with load_quadratic (no eq. 3 gain in the group): a random order still
    separates them, since it makes the temperature independent of the load."""
    amb = [{"effects": ["friction_drift", "load_quadratic"], "kind": "collinear", "reason": "test"}]
    sugg = X.next_experiments([], amb, rig="sim")
    s = next(s for s in sugg if "friction_drift" in s["separates"])
    assert s["procedure"] == "preload-id" and s["params"]["order"] == "random"
    assert set(s["separates"]) == {"friction_drift", "load_quadratic"}
