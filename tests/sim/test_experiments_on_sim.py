"""The experiments that separate what the standard pair cannot, in short runs on the simulated rig:
`low-speed-grid` holds its speeds without stick-slip (and a too-soft or oscillating loop shows it),
`centre-reversal` shows the lash it is given and only compliance without, `preload-id` with negative
preloads in a seeded random order."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from epsrig.log import LogReader
from estimator.params import Mechanics
from procedures import load_params
from procedures.preload_id import schedule
from rig.sim.config import load_sim_config

STRIBECK = ["rig.sim.effects.stribeck.enabled=true"]
GRID = {"preloads": [0.0, 3000.0], "omega_rot": [0.4, 1.5], "t_measure": 0.6}


def _measure_windows(path):
    r = LogReader(path)
    s = r.signals(["omega_rot", "F_r"])
    steps = [e for e in r.events if e["kind"] == "step"]
    out = []
    for i, e in enumerate(steps):
        if e["params"].get("phase") == "measure":
            m = (s["t"] >= e["t"]) & (s["t"] < steps[i + 1]["t"])
            out.append((e["params"], s["omega_rot"][m], s["F_r"][m]))
    return r, out


def _speed_errors(path):
    """Per measure window: (target, |mean - target|, max |20 ms mean - target|, sign change?). The
    logged speed carries 0.1 rad/s of ECU noise per sample; over 20 ms it is 0.022 rad/s."""
    _, wins = _measure_windows(path)
    out = []
    for prm, w, _ in wins:
        tgt = prm["omega_rot_target"]
        w20 = uniform_filter1d(w, 20)[10:-10]
        out.append((tgt, abs(w.mean() - tgt), float(np.abs(w20 - tgt).max()),
                    bool(np.any(np.sign(w20) != np.sign(tgt)))))
    return out


def test_low_speed_grid_holds_speed_without_stick_slip(sim_run):
    """With the Stribeck effect on (friction falling with speed up to 2 rad/s), at two preloads, the
    closed loop holds every window: mean within 2 % + 0.02 rad/s (the 0.6 s mean of the noise is
    0.004 rad/s), the 20 ms mean within 0.2 rad/s of the set-point (the sensor noise through the
    loop leaves a 20 ms mean scatter of 0.02-0.04 rad/s: 5 sigma) and never of the other sign.
    `fit friction` accepts every window."""
    res = sim_run("low-speed-grid", rig="sim-direct", sets=STRIBECK, **GRID)
    assert res.completed, res.reason
    errs = _speed_errors(res.path)
    assert len(errs) == 8
    for tgt, e_mean, e_max, flip in errs:
        assert e_mean < 0.02 * abs(tgt) + 0.02, (tgt, e_mean)
        assert e_max < 0.2, (tgt, e_max)
        assert not flip, tgt
    assert all(v == 0 for v in res.stats["clamped"].values())
    from identification.segments import log_windows

    ws, _ = log_windows(res.path, Mechanics())
    assert len(ws.windows) == 8, dict(ws.rejected)
    assert {round(w.F_target) for w in ws.windows} == {0, 3000}


def test_low_speed_grid_too_soft_loop_sticks_and_slips(sim_run):
    """The same check fails when the loop damping Kp is below the Stribeck slope (15 Hz: Kp = 0.012
    Nm s/rad against 0.026): the speed limit-cycles at 1.5 rad/s. So the test above measures the
    controller, not a lenient tolerance."""
    res = sim_run("low-speed-grid", rig="sim-direct", sets=STRIBECK, preloads=[0.0], omega_rot=[1.5], t_measure=0.6,
                  bandwidth=15.0)
    assert res.completed, res.reason
    assert max(e_max for _, _, e_max, _ in _speed_errors(res.path)) > 0.5


def test_low_speed_grid_stops_when_its_speed_loop_oscillates(sim_run):
    """A 4 ms late omega_rot on the mismatch world adds enough loop delay that the default 40 Hz loop
    oscillates under 3000 N (31 rad/s RMS speed error; the rack ran into its soft limit before the
    supervision): the run ends in the safe state with a `procedure` fault that names `bandwidth`,
    and at the bandwidth the advice suggests for the late speed the same run completes."""
    from epsrig.log import LogReader

    late = ['rig.sim.mismatch.preset="all"', "rig.sim.effects.signal_delay.enabled=true"]
    kw = {"preloads": [3000.0], "omega_rot": [0.6, 2.0]}
    res = sim_run("low-speed-grid", rig="sim-direct", sets=late, **kw)
    assert not res.completed and "bandwidth" in res.reason, res.reason
    faults = [e for e in LogReader(res.path).events if e["kind"] == "fault"]
    assert [f["params"]["fault_kind"] for f in faults] == ["procedure"], faults
    # the bandwidth `diagnose` suggests once it names the late speed (4 ms: 21 Hz) holds the loop
    from identification.experiments import lsg_bandwidth

    bw = lsg_bandwidth([{"name": "signal_delay", "named": True, "params": {"d_omega_rot": 0.004}}])
    assert sim_run("low-speed-grid", rig="sim-direct", sets=late, bandwidth=bw, **kw).completed


CR = {"n_cycles": 1, "t_hold": 0.5, "t_reverse": 1.5, "t_pre": 0.5}


def test_centre_reversal_shows_lash(sim_run):
    """Backlash on (0.3 mm at the centre, narrowing as lash exp(-(x_r/x_width)^2) away from it): the
    fitted jump of the gap phi_rot/i_APA - x_r is the lash over the rack range of the run within
    3 um. Budget: per-sample scatter 2 um over ~3000 samples (se 0.1 um), the ECU filter delay of
    phi_rot against x_r times the rack speed of the fitted samples (|omega_rot| <= 0.5 rad/s:
    0.2 mm/s x 2 ms = 0.4 um), the x_r quantisation (1 um, dithered by its noise: < 0.5 um) and the
    belt twist under the EPS spring torque (< 0.1 um)."""
    bl = load_sim_config().effects.backlash
    res = sim_run("centre-reversal", rig="sim-direct", sets=["rig.sim.effects.backlash.enabled=true"], **CR)
    assert res.completed, res.reason
    r = res.results
    x_far = max(abs(r["x_r_min"]), abs(r["x_r_max"]))
    assert x_far < 3e-3
    assert bl.lash * math.exp(-(x_far / bl.x_width) ** 2) - 3e-6 <= r["lash"] <= bl.lash + 3e-6
    r_log = LogReader(res.path)
    assert any(e["kind"] == "result" and e["detail"] == "centre-reversal" for e in r_log.events)


def test_centre_reversal_without_lash_is_compliance_only(sim_run):
    """Backlash off: no jump beyond the 3 um budget above, and the slope of the gap is the compliance
    of tie-rod joint and ball gear in series, 1/c_ti + 1/c_sc, within 2 % (the belt under the EPS
    spring adds 0.3 %, the delay of the fitted samples < 1 %)."""
    pl = load_sim_config().plant
    res = sim_run("centre-reversal", rig="sim-direct", **CR)
    assert res.completed, res.reason
    r = res.results
    assert abs(r["lash"]) < 3e-6
    assert r["compliance"] == pytest.approx(1 / pl.c_ti + 1 / pl.c_sc, rel=0.02)


def test_preload_id_negative_preloads_random_order_on_sim(sim_run):
    """Negative and positive preloads in a random order run to completion without a fault and with
    no clamped preload command (LM force, override compensation; the robot's slew limit trims a few
    ticks of the re-centring loop in any preload-id run), and the load cell reads each preload with its
    sign (force loop: F_r = -F_lm, within 2 %)."""
    res = sim_run("preload-id", rig="sim-direct", preloads=[-1500.0, 0.0, 1500.0], omega_rot=[5.0], reps=1, t_settle=0.2,
                  t_measure=0.4, t_return=1.0, order="random", seed=3)
    assert res.completed, res.reason
    assert res.stats["clamped"]["F_lm"] == 0 and res.stats["clamped"]["T_override"] == 0
    r, wins = _measure_windows(res.path)
    assert {w[0]["F_preload"] for w in wins} == {-1500.0, 0.0, 1500.0}
    for prm, _, F in wins:
        assert F.mean() == pytest.approx(prm["F_preload"], rel=0.02, abs=10.0)
    order = [e["params"]["F_preload"] for e in r.events if e["kind"] == "step" and e["detail"].startswith("preload")]
    expected = [F for F, _ in schedule(load_params("preload-id", ["preloads=[-1500, 0, 1500]", "order=random",
                                                                   "seed=3"]))]
    assert order == expected
