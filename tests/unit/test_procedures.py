"""Procedure parameters and plans on plain data (no rig): defaults, --set validation, control laws,
step events with their phases, checks against the limits."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from epsrig.errors import EpsrigError
from estimator.params import Mechanics
from procedures import PROCEDURES, get, load_params
from procedures.base import Tick, chirp_phase, fade, smooth_ramp
from procedures.engine import plan_duration
from procedures.safety import LM_FORCE, ROBOT_FREE, ROBOT_VELOCITY, Demand
from procedures.session import load_rig, split_sets
from rig.sim.faults import parse_fault

MECH = Mechanics()
#: the simulated rig's limits (config/rig.sim.toml)
LIMITS = load_rig("sim").limits


def rd(**kw):
    base = dict(t=0.0, T_sen=0.0, T_em=0.0, omega_rot=0.0, phi_rot=0.0, F_r=0.0, x_r=0.0, omega_sw=0.0)
    base.update(kw)
    return SimpleNamespace(**base)


def run_law(step, t_step=0.0, **kw):
    k = Tick(t=t_step, t_step=t_step, rd=rd(**kw), cmd=Demand(), mech=MECH)
    step.law(k)
    return k.cmd


@pytest.mark.parametrize("name", list(PROCEDURES))
def test_toml_defaults_equal_model_defaults(name):
    """config/procedures/<name>.toml holds the paper defaults of the model, nothing else."""
    proc = get(name)
    assert load_params(name).model_dump() == proc.Params().model_dump()


@pytest.mark.parametrize("name", list(PROCEDURES))
def test_default_plans_fit_default_limits(name):
    proc = get(name)
    p = load_params(name)
    steps = proc.plan(p, MECH)
    assert steps and all(s.duration > 0 for s in steps)
    assert proc.check(p, LIMITS, MECH) == []
    assert plan_duration(steps) < 180.0  # moderate default run length


def test_set_overrides_validated():
    p = load_params("preload-id", ["t_measure=500 ms", "preloads=[0, 1000]", "seed=4"])
    assert p.t_measure == 0.5 and p.preloads == [0.0, 1000.0] and p.seed == 4
    with pytest.raises(EpsrigError, match="--set nope: unknown key"):
        load_params("preload-id", ["nope=1"])
    with pytest.raises(EpsrigError, match="t_measure"):
        load_params("preload-id", ["t_measure=5 N"])
    with pytest.raises(EpsrigError, match="omega_rot"):
        load_params("preload-id", ["omega_rot=[-1.0]"])
    with pytest.raises(EpsrigError, match="f1"):
        load_params("sine-sweep", ["f1=0.0"])
    with pytest.raises(EpsrigError, match="unknown procedure"):
        get("nope")


def test_split_sets_and_faults():
    proc, rig, est = split_sets(["seed=3", "rig.limits.x_r_soft=60mm", "params.friction.k0_pos=0.07"])
    assert proc == ["seed=3"] and rig == ["limits.x_r_soft=60mm"] and est == ["friction.k0_pos=0.07"]
    specs = [parse_fault(f) for f in ("ecu_silent@3.0", "estop@1", "drive_fault:steering_robot@2")]
    assert [(f.name, f.t) for f in specs] == [("ecu_silent", 3.0), ("estop", 1.0),
                                              ("drive_fault:steering_robot", 2.0)]
    for bad in ("ecu_silent", "@3", "x@y", "x@-1", "estop@inf"):
        with pytest.raises(EpsrigError, match="KIND@SECONDS"):
            parse_fault(bad)
    with pytest.raises(EpsrigError, match="unknown"):
        parse_fault("nope@1")


def test_preload_id_plan_and_laws():
    p = load_params("preload-id", ["preloads=[0, 2000]", "omega_rot=[10]", "reps=2"])
    steps = get("preload-id").plan(p, MECH)
    measures = [s for s in steps if s.phase == "measure"]
    # 2 preloads x 1 speed x 2 reps x 2 directions
    assert len(measures) == 8
    assert {(s.params["F_preload"], s.params["omega_rot_target"], s.params["rep"]) for s in measures} == {
        (F, w, r) for F in (0.0, 2000.0) for w in (10.0, -10.0) for r in (1, 2)}
    m = next(s for s in measures if s.params["F_preload"] == 2000.0 and s.params["omega_rot_target"] < 0)
    c = run_law(m)
    assert c.lm_mode == LM_FORCE and c.F_lm == -2000.0  # LM pushes towards -x_r: F_r = +2000 N
    assert c.override_enable and c.T_override == pytest.approx(2000.0 / 2400.0)  # T = F / i_APA
    assert c.robot_mode == ROBOT_VELOCITY
    assert c.omega_sw == pytest.approx(-10.0 * 125.0 / 2400.0)  # omega_rot * i_pi / i_APA
    # every measure window is preceded by a settle step at the same set-point
    i = steps.index(m)
    assert steps[i - 1].phase == "settle" and steps[i - 1].params == m.params
    # the + and - passes of a pair cover the same rack travel: net displacement ~ 0
    ret = next(s for s in steps if s.phase == "return")
    assert run_law(ret, x_r=0.01).omega_sw < 0 < run_law(ret, x_r=-0.01).omega_sw


def test_preload_id_check_against_limits():
    p = load_params("preload-id", ["preloads=[0, 6000]"])
    probs = get("preload-id").check(p, LIMITS, MECH)
    assert any("linear-motor force limit" in x for x in probs)
    p = load_params("preload-id", ["omega_rot=[400]"])
    probs = get("preload-id").check(p, LIMITS, MECH)
    assert any("omega_sw" in x for x in probs)


def test_sine_sweep_law():
    p = load_params("sine-sweep")
    steps = get("sine-sweep").plan(p, MECH)
    sweep = next(s for s in steps if s.name == "sweep")
    F = [run_law(sweep, t).F_lm for t in [i * 1e-3 for i in range(0, int(p.T_sweep * 1000), 7)]]
    assert max(abs(f) for f in F) <= p.F_amp + 1e-9
    assert max(abs(f) for f in F) > 0.95 * p.F_amp
    c = run_law(sweep, 5.0, x_r=0.01, omega_rot=0.0)
    # spring-damper through the override: rack at +10 mm → torque pushing back to -x_r
    assert c.T_override == pytest.approx(-p.k_spring * 0.01 / MECH.i_APA)
    assert c.robot_mode == ROBOT_FREE
    c = run_law(sweep, 5.0, x_r=0.0, omega_rot=24.0)  # v_r = 0.01 m/s
    assert c.T_override == pytest.approx(-p.d_damper * 0.01 / MECH.i_APA)
    c = run_law(sweep, 5.0, x_r=math.nan, omega_rot=math.nan)  # no reading yet: no spring force
    assert c.T_override == 0.0


def test_chirp_frequency_and_envelopes():
    f0, f1, T, h = 0.5, 4.0, 20.0, 1e-6
    for t in (0.0, 5.0, 19.0, 25.0):
        f = (chirp_phase(t + h, f0, f1, T) - chirp_phase(t, f0, f1, T)) / (2 * math.pi * h)
        assert f == pytest.approx(min(f0 + (f1 - f0) * t / T, f1), rel=1e-4)
    assert fade(0.0, 10, 1) == 0.0 and fade(5.0, 10, 1) == 1.0 and fade(10.0, 10, 1) == 0.0
    assert smooth_ramp(0.0, 1.0, 2.0, 4.0) == 2.0 and smooth_ramp(0.5, 1.0, 2.0, 4.0) == pytest.approx(3.0)
    assert smooth_ramp(1.0, 1.0, 2.0, 4.0) == 4.0


def test_step_plan():
    p = load_params("step", ["levels=[1000, -1000]", "t_hold=2"])
    steps = get("step").plan(p, MECH)
    holds = [s for s in steps if s.phase == "hold"]
    assert [s.params["F_level"] for s in holds] == [1000.0, -1000.0]
    assert run_law(holds[0]).F_lm == -1000.0  # F_r follows the level
    rise = steps[steps.index(holds[1]) - 1]
    assert run_law(rise, 0.0).F_lm == pytest.approx(-1000.0) and run_law(rise, 1.0).F_lm == pytest.approx(1000.0)
    assert steps[-2].name == "release"  # back to zero force before the end


def test_freq_response_law_and_amplitude():
    p = load_params("freq-response")
    sweep = next(s for s in get("freq-response").plan(p, MECH) if s.name == "sweep")
    c = run_law(sweep, 1.0, x_r=0.002, omega_rot=0.0)
    assert c.lm_mode == LM_FORCE and c.F_lm == pytest.approx(-p.k_spring * 0.002)
    T = [abs(run_law(sweep, t).T_override) for t in [i * 1e-3 for i in range(0, 40000, 3)]]
    assert max(T) <= p.T_amp + 1e-9 and max(T) > 0.9 * p.T_amp
    assert max(T[: len(T) // 10]) < 0.15 * p.T_amp  # "ramp": small amplitude at low frequency
    probs = get("freq-response").check(load_params("freq-response", ["T_amp=10"]), LIMITS, MECH)
    assert any("override torque limit" in x for x in probs)


def test_torque_injection_detection_and_result():
    proc = get("torque-injection")
    p = load_params("torque-injection", ["reps=1"])
    steps = proc.plan(p, MECH)
    inj = [s for s in steps if s.phase == "measure"]
    assert [s.params["direction"] for s in inj] == [1, -1]
    shared = {"params": p}
    for s, T_break in zip(inj, (0.07, -0.13), strict=True):
        k = Tick(rd=rd(), cmd=Demand(), mech=MECH, shared=shared)
        k.t_step = 0.2
        s.law(k)
        assert k.cmd.T_override == pytest.approx(s.params["direction"] * p.T_rate * 0.2)
        # moving at T_em = T_break: detected after n_detect ticks
        k.rd = rd(omega_rot=math.copysign(2 * p.omega_detect, T_break), T_em=T_break)
        hits = [s.until(k) for _ in range(p.n_detect)]
        assert hits == [False] * (p.n_detect - 1) + [True]
        rec = s.on_end(k)
        assert rec["detected"] and rec["why"] == "motion"
    res = proc.results(shared)
    # k0 = |T_1m| - kw |omega| (kr |F_r| = 0), prior kw from config/eps.toml
    assert res["k0_pos"] == pytest.approx(0.07 - 4.195e-4 * 2.0, rel=1e-6)
    assert res["k0_neg"] == pytest.approx(0.13 - 6.658e-5 * 2.0, rel=1e-6)
    assert res["k0_pos_prior"] == 0.056 and res["n_k0_pos"] == 1
