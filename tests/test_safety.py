"""Safety layer on plain data: limits, slew rates, watchdogs, e-stop, latching, property tests."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.safety import (
    LM_FORCE,
    LM_OFF,
    ROBOT_FREE,
    ROBOT_VELOCITY,
    Demand,
    SafetyLayer,
    SafetyLimits,
)

DT = 1e-3


def reading(t=0.0, **kw):
    base = dict(t=t, T_sen=0.0, T_em=0.0, omega_rot=0.0, phi_rot=0.0, temp=25.0, F_r=0.0, x_r=0.0,
                delta_sw=0.0, omega_sw=0.0, override_active=False, ecu_fault_bits=0, drive_state={},
                estop=False, faults=[],
                age={"ecu": 0.001, "loadcell": 0.001, "linear_motor": 0.001, "steering_robot": 0.001})
    base.update(kw)
    return SimpleNamespace(**base)


def test_clamps_and_slew():
    lim = SafetyLimits(T_override_max=2.0, dT_override_max=100.0, F_lm_max=1000.0, dF_lm_max=1e4)
    s = SafetyLayer(lim, DT)
    out = s.filter(reading(), Demand(True, 10.0, LM_FORCE, 5000.0, ROBOT_FREE, 0.0))
    assert out.T_override == pytest.approx(0.1)  # 100 Nm/s * 1 ms
    assert out.F_lm == pytest.approx(10.0)
    assert set(s.new_clamps) == {"T_override", "F_lm"}
    for k in range(100):
        out = s.filter(reading(k * DT), Demand(True, 10.0, LM_FORCE, 5000.0, ROBOT_FREE, 0.0))
    assert out.T_override == 2.0 and out.F_lm == 1000.0
    assert s.fault is None
    assert s.new_clamps == []  # only the first clamp per channel is reported


@pytest.mark.parametrize("kw, kind", [
    ({"estop": True}, "estop"),
    ({"x_r": 0.0701}, "x_r_limit"),
    ({"x_r": -0.0701}, "x_r_limit"),
    ({"F_r": 6000.0}, "F_r_limit"),
    ({"omega_sw": -13.0}, "omega_sw_limit"),
    ({"ecu_fault_bits": 4}, "ecu_fault"),
    ({"drive_state": {"linear_motor": "FAULT"}}, "drive_fault"),
    ({"faults": ["bus off on can0"]}, "rig_fault"),
    ({"age": {"ecu": 0.05, "loadcell": 0.0, "linear_motor": 0.0, "steering_robot": 0.0}}, "watchdog"),
    ({"age": {"ecu": 0.0, "loadcell": math.inf, "linear_motor": 0.0, "steering_robot": 0.0}}, "watchdog"),
    ({"age": {"ecu": 0.0, "loadcell": 0.0, "linear_motor": 0.0}}, "watchdog"),  # heartbeat missing
])
def test_input_faults_latch_and_release(kw, kind):
    s = SafetyLayer(SafetyLimits(), DT)
    # a running state: override on, LM pushing, robot turning
    for k in range(50):
        s.filter(reading(k * DT), Demand(True, 1.0, LM_FORCE, 500.0, ROBOT_VELOCITY, 1.0))
    out = s.filter(reading(0.05, **kw), Demand(True, 1.0, LM_FORCE, 500.0, ROBOT_VELOCITY, 1.0))
    assert s.fault is not None and s.fault.kind == kind
    assert not out.override_enable and out.T_override == 0.0
    assert abs(out.F_lm) < 500.0  # ramping down
    # latched: a good reading later does not re-enable anything, LM force reaches zero
    for k in range(200):
        out = s.filter(reading(0.06 + k * DT), Demand(True, 1.0, LM_FORCE, 500.0, ROBOT_VELOCITY, 1.0))
    assert s.fault.kind == kind
    assert out.F_lm == 0.0 and out.lm_mode == LM_OFF and not out.override_enable
    assert out.omega_sw == 0.0


def test_nonfinite_demand_is_a_fault():
    s = SafetyLayer(SafetyLimits(), DT)
    out = s.filter(reading(), Demand(True, math.nan, LM_OFF, 0.0, ROBOT_FREE, 0.0))
    assert s.fault.kind == "control_law"
    assert not out.override_enable


def test_from_rig_config_names():
    cfg = SimpleNamespace(limits=SimpleNamespace(x_r_soft=0.06, F_lm_max=3500.0, T_override_max=3.0),
                          watchdogs={"ecu_timeout": 0.008, "loadcell": 0.012})
    lim = SafetyLimits.from_rig_config(cfg)
    assert lim.x_r_soft == 0.06 and lim.F_lm_max == 3500.0 and lim.T_override_max == 3.0
    assert lim.watchdog["ecu"] == 0.008 and lim.watchdog["loadcell"] == 0.012
    assert lim.omega_sw_trip == 2 * lim.omega_sw_max


def test_bad_limits_rejected():
    with pytest.raises(ValueError, match="F_lm_max"):
        SafetyLayer(SafetyLimits(F_lm_max=-1.0), DT)


num = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e4, 1e4))
demand = st.builds(Demand, st.booleans(), num, st.sampled_from([LM_OFF, LM_FORCE, 7]), num,
                   st.sampled_from([ROBOT_FREE, ROBOT_VELOCITY, -1]), num)
bad_input = st.sampled_from([None, "estop", "x_r", "F_r", "omega_sw", "stale", "bits", "drive"])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(demand, bad_input), min_size=1, max_size=60),
       st.floats(0.5, 5.0), st.floats(100.0, 5000.0), st.floats(1.0, 10.0))
def test_random_laws_never_exceed_limits(seq, T_max, F_max, w_max):
    """Random control laws and random input faults: whatever the law asks, every command that
    leaves the layer is within the limits and the slew rates; after a fault only safe commands."""
    lim = SafetyLimits(T_override_max=T_max, F_lm_max=F_max, omega_sw_max=w_max,
                       dT_override_max=50.0, dF_lm_max=2e4, domega_sw_max=50.0)
    s = SafetyLayer(lim, DT)
    prev = Demand()
    faulted = False
    for k, (want, bad) in enumerate(seq):
        kw = {}
        if bad == "estop":
            kw["estop"] = True
        elif bad == "x_r":
            kw["x_r"] = 0.08
        elif bad == "F_r":
            kw["F_r"] = 1e5
        elif bad == "omega_sw":
            kw["omega_sw"] = 100.0
        elif bad == "stale":
            kw["age"] = {"ecu": 1.0, "loadcell": 0.0, "linear_motor": 0.0, "steering_robot": 0.0}
        elif bad == "bits":
            kw["ecu_fault_bits"] = 1
        elif bad == "drive":
            kw["drive_state"] = {"steering_robot": "FAULT_REACTION_ACTIVE"}
        out = s.filter(reading(k * DT, **kw), want)
        for v in (out.T_override, out.F_lm, out.omega_sw):
            assert math.isfinite(v)
        assert s.within_limits(out, prev), (want, out, prev)
        assert out.lm_mode in (LM_OFF, LM_FORCE) and out.robot_mode in (ROBOT_FREE, ROBOT_VELOCITY)
        if out.lm_mode == LM_OFF:
            assert out.F_lm == 0.0
        faulted |= s.fault is not None
        if faulted:
            assert not out.override_enable and out.T_override == 0.0
            assert abs(out.F_lm) <= abs(prev.F_lm)
            assert abs(out.omega_sw) <= abs(prev.omega_sw)
        if bad is not None:
            assert s.fault is not None
        prev = out


def test_lm_force_tracking_fault():
    """In force mode the load cell sees F_r ~ -F_lm; a lasting large deviation (runaway) is a fault,
    a short one (the force loop's lag) is not."""
    lim = SafetyLimits(F_lm_track_max=500.0, track_ticks=5)
    s = SafetyLayer(lim, DT)
    for k in range(100):  # ramp to 800 N, load cell following
        s.filter(reading(k * DT, F_r=-s.prev.F_lm), Demand(False, 0.0, LM_FORCE, 800.0, ROBOT_FREE, 0.0))
    assert s.fault is None and s.prev.F_lm == 800.0
    for k in range(4):  # 4 ticks of deviation: tolerated
        s.filter(reading(0.1 + k * DT, F_r=+2000.0), Demand(False, 0.0, LM_FORCE, 800.0, ROBOT_FREE, 0.0))
    assert s.fault is None
    s.filter(reading(0.2, F_r=-800.0), Demand(False, 0.0, LM_FORCE, 800.0, ROBOT_FREE, 0.0))
    for k in range(5):
        s.filter(reading(0.3 + k * DT, F_r=+2000.0), Demand(False, 0.0, LM_FORCE, 800.0, ROBOT_FREE, 0.0))
    assert s.fault is not None and s.fault.kind == "lm_tracking"
