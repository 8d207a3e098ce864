"""The backlash refit lowers the rack-force error on a fresh sweep (fixed seeds, signal-level rig).

Plant: 0.3 mm lash in the rack/tie-rod joint (tie rods m_t = i_ti^2 J_wh = 5.76 kg between the joint
and the load cell). The lash test of the centre-reversal names `backlash`; the refit gives the
term's tie-rod mass from the rack-force estimate of the standard sweep (the effect's refit step,
`estimator.effects.backlash`), and the estimator with it is validated on a sweep of another seed.
Measured (seeds below): 20.45 N without the term, 15.66 N with it (m_t 6.9 kg), 14.69 N on the same
fresh sweep of the plant without lash, the floor the term can reach. The old gated term fitted on
the sweep's blocks raised it to 23.4 N.
"""

from __future__ import annotations

import math

from epsrig.config import config_path
from estimator.effects.backlash import BACKLASH, with_tie_rod_mass
from estimator.params import load_params
from identification import experiment_design as X
from identification.compare import compare_one
from identification.diagnose import diagnose
from identification.effect_data import prepare_log
from identification.effect_fit import fit_effects
from identification.segments import DYNAMIC_PROCEDURES

LASH = ["rig.sim.effects.backlash.enabled=true"]
PRE = {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [2.0, 5.0, 20.0], "reps": 1, "t_settle": 0.2,
       "t_measure": 0.4, "t_return": 1.0}
SWEEP = {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}
M_T = 5.76   # kg  the simulator's tie rods (rig/sim/config.py: m_t = i_ti^2 J_wh)


def test_backlash_refit_lowers_the_fresh_sweep_rack_force_error(sim_log):
    P = load_params(config_path("eps.toml"))
    paths = [sim_log("preload-id", rig="sim-direct", **PRE, seed=10, sets=LASH),
             sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=11, sets=LASH),
             sim_log("centre-reversal", rig="sim-direct", n_cycles=2, t_hold=0.8, seed=12, sets=LASH)]
    logs = [prepare_log(p, P) for p in paths]
    doc = diagnose(logs, P)
    adv = X.advise(doc, logs, P)
    assert "backlash" in X.named(doc, adv), adv["lash_test"]
    newp, _ = fit_effects(logs, P, ["backlash"])
    step = BACKLASH.refit_step(newp, [lg for lg in logs if lg.procedure in DYNAMIC_PROCEDURES])
    tm = step.doc["backlash_mass"]
    assert tm["logs"] == [str(paths[1])] and step.params.fit["backlash_mass"] == tm
    # the mass the estimate asks for is the tie rods' (within 50 %: the estimator's own filters and
    # the ECU delay between phi_rot and x_r shift the crossing by a sample or two)
    assert 0.5 * M_T < tm["m_t"] < 1.5 * M_T, tm
    after = step.params
    assert [e.params for e in after.effects if e.name == "backlash"] == [{"m_t": tm["m_t"]}]
    fresh = prepare_log(sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=15, sets=LASH), P)
    floor = prepare_log(sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=15), P)
    e_before = compare_one(fresh, P)["rack_force"]["rmse"]
    e_after = compare_one(fresh, after)["rack_force"]["rmse"]
    e_floor = compare_one(floor, P)["rack_force"]["rmse"]
    # the lash's share of the error (in quadrature over the no-lash floor): the term removes at
    # least half of it; measured 14.2 -> 5.4 N (20.45 -> 15.66 N over a 14.69 N floor, base.toml of
    # the investigate run; eq. 3 of eps.toml here)
    excess = lambda e: math.sqrt(max(e * e - e_floor * e_floor, 0.0))  # noqa: E731
    assert e_after < e_before, (e_before, e_after)
    assert excess(e_after) < 0.5 * excess(e_before), (e_before, e_after, e_floor)


def test_backlash_term_does_no_harm_without_lash(sim_log):
    """Without lash the gap is the joint's compliance C F_r (~0.15 mm at 750 N, smooth): the term
    is then the tie rods' small compliance motion, which is physics too, so it must not raise the
    error (measured 14.76 -> 14.60 N) and cannot do much (its share is under 5 %)."""
    P = load_params(config_path("eps.toml"))
    fresh = prepare_log(sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=15), P)
    e0 = compare_one(fresh, P)["rack_force"]["rmse"]
    e1 = compare_one(fresh, with_tie_rod_mass(P, M_T))["rack_force"]["rmse"]
    assert 0.95 * e0 < e1 <= e0, (e0, e1)


def test_fit_friction_with_backlash_fits_the_tie_rod_mass(sim_log, tmp_path, capsys):
    """The command a user runs after the lash test: `fit friction LOGS --with backlash` fits m_t on
    the sweep's rack-force estimate (the block fit alone leaves it at its start value)."""
    import json
    import tomllib

    from epsrig.cli import main

    paths = [sim_log("preload-id", rig="sim-direct", **PRE, seed=10, sets=LASH),
             sim_log("sine-sweep", rig="sim-direct", **SWEEP, seed=11, sets=LASH),
             sim_log("centre-reversal", rig="sim-direct", n_cycles=2, t_hold=0.8, seed=12, sets=LASH)]
    out = tmp_path / "fixed.toml"
    assert main(["fit", "friction", *map(str, paths), "--with", "backlash", "--keep-lugre", "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    tm = doc["backlash_mass"]
    assert tm["logs"] == [str(paths[1])] and 0.5 * M_T < tm["m_t"] < 1.5 * M_T, tm
    assert tm["rack_force_rmse_with"] < tm["rack_force_rmse_without"], tm
    written = next(e for e in tomllib.loads(out.read_text())["effects"] if e["name"] == "backlash")
    assert written["params"]["m_t"] == tm["m_t"]
