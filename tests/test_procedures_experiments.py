"""The experiments that separate what the standard pair cannot: `low-speed-grid` (closed-loop speed
control at low speed), `centre-reversal` (lash from the gap rack / tie rod) and `preload-id` with
negative preloads and a seeded random schedule. Plain-data tests of laws, schedules and checks,
then short runs on the simulated rig."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from epsrig.errors import EpsrigError
from epsrig.log import LogReader
from estimator.params import Mechanics
from procedures import get, load_params
from procedures.base import Tick
from procedures.centre_reversal import fit_lash
from procedures.low_speed_grid import SpeedPI, pi_gains
from procedures.preload_id import schedule
from procedures.safety import LM_FORCE, ROBOT_FREE, Demand
from procedures.session import load_rig
from rig.sim.config import load_sim_config

LIMITS = load_rig("sim").limits
MECH = Mechanics()


def rd(**kw):
    base = dict(t=0.0, T_sen=0.0, T_em=0.0, omega_rot=0.0, phi_rot=0.0, F_r=0.0, x_r=0.0, omega_sw=0.0)
    base.update(kw)
    return SimpleNamespace(**base)


def tick(t_step=0.0, shared=None, **kw):
    return Tick(t=t_step, t_step=t_step, rd=rd(**kw), cmd=Demand(), mech=MECH, shared={} if shared is None
                else shared)


# ---- low-speed-grid: controller, plan, checks -----------------------------------------------------
def test_speed_pi_gains_from_inertia():
    Kp, Ki = pi_gains(MECH.J_1m, 40.0, 5.0)
    w_c = 2 * math.pi * 40.0
    assert Kp == pytest.approx(MECH.J_1m * w_c)  # proportional loop Kp / (J_1m w) = 1 at f_c
    assert Ki == pytest.approx(Kp * w_c / 5.0)  # PI zero a factor 5 below f_c
    # the default bandwidth gives the rotor more damping than the steepest Stribeck slope of the sim's
    # default effect, sqrt(2/e) rise / omega_s (eq. 2b): the condition against stick-slip
    st = load_sim_config().effects.stribeck
    p = load_params("low-speed-grid")
    assert pi_gains(MECH.J_1m, p.bandwidth, p.zero_ratio)[0] > 1.2 * math.sqrt(2 / math.e) * st.rise / st.omega_s


def test_speed_pi_anti_windup_and_missing_reading():
    pi = SpeedPI(0.02, 2.0, u_max=0.5)
    for _ in range(20000):  # 20 s with the rotor blocked: the output sits at the clamp
        u = pi.update(1.0, 0.0, 1e-3)
    assert u == 0.5 and pi.I <= 0.5
    # no wound-up integrator: as soon as the speed overshoots, the output leaves the clamp
    assert pi.update(1.0, 1.5, 1e-3) < 0.5
    I = pi.I
    assert pi.update(1.0, math.nan, 1e-3) == pytest.approx(I) and pi.I == I  # NaN holds


def test_low_speed_grid_plan_and_laws():
    p = load_params("low-speed-grid", ["preloads=[0, 2000]", "omega_rot=[0.5, 2]"])
    steps = get("low-speed-grid").plan(p, MECH)
    measures = [s for s in steps if s.phase == "measure"]
    assert {(s.params["F_preload"], s.params["omega_rot_target"]) for s in measures} == {
        (F, w) for F in (0.0, 2000.0) for w in (0.5, -0.5, 2.0, -2.0)}
    for m in measures:  # the `preload-id` event convention: a settle step at the same set-point first
        i = steps.index(m)
        assert steps[i - 1].phase == "settle" and steps[i - 1].params == m.params
    m = next(s for s in measures if s.params["F_preload"] == 2000.0 and s.params["omega_rot_target"] == -2.0)
    k = tick(omega_rot=-2.0)
    m.law(k)
    c = k.cmd
    assert c.lm_mode == LM_FORCE and c.F_lm == -2000.0 and c.robot_mode == ROBOT_FREE
    assert c.override_enable and c.T_override == pytest.approx(2000.0 / MECH.i_APA)  # on target: no PI
    k2 = tick(shared=k.shared, omega_rot=-1.0)  # too slow in the - direction: more - torque
    m.law(k2)
    assert k2.cmd.T_override < 2000.0 / MECH.i_APA
    ret = next(s for s in steps if s.phase == "return")
    k3 = tick(x_r=0.01)
    ret.law(k3)
    assert k3.cmd.T_override < 0  # re-centring: drives the rack towards -x_r


def test_low_speed_grid_checks():
    proc = get("low-speed-grid")
    probs = proc.check(load_params("low-speed-grid", ["preloads=[0, -4500]"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
    probs = proc.check(load_params("low-speed-grid", ["preloads=[3000]", "T_pi_max=3"]), LIMITS, MECH)
    assert any("override torque limit" in x for x in probs)
    probs = proc.check(load_params("low-speed-grid", ["omega_rot=[40]", "t_settle_max=10"]), LIMITS, MECH)
    assert any("soft limit" in x for x in probs)
    with pytest.raises(EpsrigError, match="omega_rot"):
        load_params("low-speed-grid", ["omega_rot=[0.2]"])


# ---- centre-reversal: fit, plan, checks -----------------------------------------------------------
def test_fit_lash_recovers_jump_and_slope():
    F = 300.0 * np.sin(np.linspace(0, 6 * np.pi, 6000))
    C, lash = 2.2e-7, 3e-4
    rng = np.random.default_rng(1)
    gap = 5e-3 + C * F + 0.5 * lash * np.sign(F) + 1e-6 * rng.standard_normal(F.size)
    r = fit_lash(F, gap, 90.0)
    assert r["lash"] == pytest.approx(lash, abs=5 * r["lash_se"]) and r["lash_se"] < 1e-6
    assert r["compliance"] == pytest.approx(C, rel=0.02)
    r0 = fit_lash(F, 5e-3 + C * F, 90.0)
    assert abs(r0["lash"]) < 1e-12
    assert math.isnan(fit_lash(np.abs(F), gap, 90.0)["lash"])  # one load sign only: no jump to fit


def test_centre_reversal_plan_and_checks():
    p = load_params("centre-reversal", ["n_cycles=2"])
    steps = get("centre-reversal").plan(p, MECH)
    rev = [s for s in steps if s.name.startswith("reverse")]
    assert [s.params["F_level"] for s in rev] == [-p.F_amp, p.F_amp] * 2
    k = tick(x_r=0.002)
    rev[0].law(k)
    assert k.cmd.F_lm == pytest.approx(-p.F_amp)  # starts at +F_amp: F_r = -F_lm
    assert k.cmd.T_override == pytest.approx(-p.k_spring * 0.002 / MECH.i_APA)  # EPS spring
    k = tick(t_step=p.t_reverse, shared=k.shared)
    rev[0].law(k)
    assert k.cmd.F_lm == pytest.approx(p.F_amp) and len(k.shared["gap"]) == 2
    probs = get("centre-reversal").check(load_params("centre-reversal", ["F_amp=4500"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
    probs = get("centre-reversal").check(load_params("centre-reversal", ["t_reverse=0.01"]), LIMITS, MECH)
    assert any("slew limit" in x for x in probs)


# ---- preload-id: negative preloads and the random schedule ----------------------------------------
def test_preload_id_random_schedule_is_seeded_permutation():
    base = ["preloads=[-3000, -1500, 0, 1500, 3000]", "omega_rot=[2, 5, 10, 20, 40]"]
    given = schedule(load_params("preload-id", base))
    assert given == [(F, [2.0, 5.0, 10.0, 20.0, 40.0]) for F in (-3000.0, -1500.0, 0.0, 1500.0, 3000.0)]
    runs = {s: schedule(load_params("preload-id", [*base, "order=random", f"seed={s}"])) for s in range(4)}
    for sch in runs.values():
        assert sorted(F for F, _ in sch) == [F for F, _ in given]
        assert all(sorted(ws) == given[0][1] for _, ws in sch)
    assert schedule(load_params("preload-id", [*base, "order=random", "seed=2"])) == runs[2]  # seeded
    assert len({tuple(F for F, _ in sch) for sch in runs.values()}) > 1  # the seed matters
    assert schedule(load_params("preload-id", [*base, "order=random", "seed=3", "order_seed=2"])) == runs[2]
    # the plan visits the same (preload, speed) pairs in either order
    pg = get("preload-id").plan(load_params("preload-id", base), MECH)
    pr = get("preload-id").plan(load_params("preload-id", [*base, "order=random", "seed=1"]), MECH)
    key = [(s.params["F_preload"], s.params["omega_rot_target"]) for s in pg if s.phase == "measure"]
    keyr = [(s.params["F_preload"], s.params["omega_rot_target"]) for s in pr if s.phase == "measure"]
    assert sorted(key) == sorted(keyr) and key != keyr
    with pytest.raises(EpsrigError, match="order"):
        load_params("preload-id", ["order=shuffled"])


def test_preload_id_negative_preload_checks():
    proc = get("preload-id")
    assert proc.check(load_params("preload-id", ["preloads=[-3000, 0, 3000]"]), LIMITS, MECH) == []
    probs = proc.check(load_params("preload-id", ["preloads=[-4500, 0]"]), LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)


# ---- on the simulated rig -------------------------------------------------------------------------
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
