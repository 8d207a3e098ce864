"""Safety layer on plain data: limits, slew rates, watchdogs, e-stop, latching, property tests."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epsrig.errors import EpsrigError
from procedures.safety import (
    LM_FORCE,
    LM_OFF,
    ROBOT_FREE,
    ROBOT_VELOCITY,
    Demand,
    SafetyLayer,
)
from rig.config import Limits
from rig.ecu import RigFault

DT = 1e-3
REPO = Path(__file__).resolve().parents[2]
#: a complete set of limits (the values of config/rig.sim.toml, with a 12 rad/s speed trip)
BASE = dict(x_r_soft=0.070, F_r_max=5000.0, T_override_max=4.0, F_lm_max=4000.0, omega_sw_max=6.0,
            omega_sw_trip=12.0, dT_override_max=200.0, dF_lm_max=50000.0, domega_sw_max=100.0,
            F_lm_track_max=1000.0, track_ticks=5, safe_ramp_time=0.01)
WATCHDOG = {"ecu": 0.010, "loadcell": 0.010, "linear_motor": 0.010, "steering_robot": 0.010}


def limits(**kw) -> Limits:
    return Limits(**{**BASE, **kw})


def layer(lim: Limits | None = None) -> SafetyLayer:
    return SafetyLayer(lim or limits(), WATCHDOG, DT)


def reading(t=0.0, **kw):
    base = dict(t=t, T_sen=0.0, T_em=0.0, omega_rot=0.0, phi_rot=0.0, temp=25.0, F_r=0.0, x_r=0.0,
                delta_sw=0.0, omega_sw=0.0, override_active=False, ecu_fault_bits=0, drive_state={},
                estop=False, faults=[],
                age={"ecu": 0.001, "loadcell": 0.001, "linear_motor": 0.001, "steering_robot": 0.001})
    base.update(kw)
    return SimpleNamespace(**base)


def test_clamps_and_slew():
    s = layer(limits(T_override_max=2.0, dT_override_max=100.0, F_lm_max=1000.0, dF_lm_max=1e4))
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
    ({"faults": [RigFault(0.0, "can0", "rig_fault", "bus off on can0")]}, "rig_fault"),
    ({"age": {"ecu": 0.05, "loadcell": 0.0, "linear_motor": 0.0, "steering_robot": 0.0}}, "watchdog"),
    ({"age": {"ecu": 0.0, "loadcell": math.inf, "linear_motor": 0.0, "steering_robot": 0.0}}, "watchdog"),
    ({"age": {"ecu": 0.0, "loadcell": 0.0, "linear_motor": 0.0}}, "watchdog"),  # heartbeat missing
])
def test_input_faults_latch_and_release(kw, kind):
    s = layer()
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
    s = layer()
    out = s.filter(reading(), Demand(True, math.nan, LM_OFF, 0.0, ROBOT_FREE, 0.0))
    assert s.fault.kind == "control_law"
    assert not out.override_enable


def test_bad_limits_rejected():
    with pytest.raises(ValueError, match="F_lm_max"):
        limits(F_lm_max=-1.0)
    with pytest.raises(ValueError, match="dF_lm_max"):
        limits(dF_lm_max=math.inf)
    with pytest.raises(ValueError, match="loadcell"):
        SafetyLayer(limits(), {k: v for k, v in WATCHDOG.items() if k != "loadcell"}, DT)


def _rig_toml(tmp_path, edit) -> Path:
    """config/rig.sim.toml with its lines passed through `edit(lines, table)` (one line in, the
    lines to keep out), written to a file of its own."""
    out, table = [], ""
    for line in (REPO / "config" / "rig.sim.toml").read_text().splitlines():
        if line.startswith("["):
            table = line.split("]")[0].strip("[")
        out += edit(line, table)
    p = tmp_path / "rig.test.toml"
    p.write_text("\n".join(out) + "\n")
    return p


@pytest.mark.parametrize("edit, message", [
    (lambda ln, tb: [] if tb == "limits" and ln.startswith("F_lm_track_max") else [ln],
     "missing required key 'limits.F_lm_track_max'"),
    (lambda ln, tb: [] if tb == "limits" and ln.startswith("omega_sw_trip") else [ln],
     "missing required key 'limits.omega_sw_trip'"),
    (lambda ln, tb: [] if tb == "watchdogs" and ln.startswith("loadcell") else [ln],
     "missing required key 'watchdogs.loadcell'"),
    (lambda ln, tb: [ln, 'x_r_hard = "72 mm"'] if ln.startswith("[limits]") else [ln],
     "unknown key 'limits.x_r_hard'"),
])
def test_config_with_missing_or_unknown_limit_refuses(tmp_path, edit, message):
    """No limit is guessed: the rig config names every limit of the safety layer, or it does not load."""
    from procedures.session import load_rig, prepare

    path = _rig_toml(tmp_path, edit)
    for load in (lambda: load_rig(path), lambda: prepare("step", rig=str(path))):
        with pytest.raises(EpsrigError) as ei:
            load()
        assert str(ei.value) == f"{path}: {message}"


def test_cli_refuses_to_start_without_a_limit(tmp_path):
    import subprocess
    import sys

    path = _rig_toml(tmp_path, lambda ln, tb: [] if tb == "limits" and ln.startswith("dF_lm_max") else [ln])
    p = subprocess.run([sys.executable, "-m", "epsrig.cli", "run", "step", "--no-live", "--rig", str(path),
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120, cwd=REPO,
                       env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"epsrig: error: {path}: missing required key 'limits.dF_lm_max'"]
    assert not list(tmp_path.glob("*.mcap"))


def test_layer_runs_on_the_configured_limits():
    """The limits that reach the safety layer are the rig config's, value for value."""
    from procedures.session import prepare

    prep = prepare("step", sets=["rig.limits.F_lm_track_max=300 N", "rig.limits.track_ticks=2",
                                 "rig.watchdogs.loadcell=20 ms"])
    assert prep.limits is prep.rig_cfg.limits and prep.limits.F_lm_track_max == 300.0
    assert prep.watchdog == {"ecu": 0.01, "loadcell": 0.02, "linear_motor": 0.01, "steering_robot": 0.01}
    s = SafetyLayer(prep.limits, prep.watchdog, DT)
    s.filter(reading(0.0), Demand(False, 0.0, LM_FORCE, 50.0, ROBOT_FREE, 0.0))  # 50 N: one slew step
    s.filter(reading(DT, F_r=250.0), Demand(False, 0.0, LM_FORCE, 50.0, ROBOT_FREE, 0.0))
    assert s.fault is None  # |F_r + F_lm| = 300 N: at the limit
    for k in range(2):
        s.filter(reading((2 + k) * DT, F_r=260.0), Demand(False, 0.0, LM_FORCE, 50.0, ROBOT_FREE, 0.0))
    assert s.fault is not None and s.fault.kind == "lm_tracking"  # beyond it for track_ticks = 2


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
    s = layer(limits(T_override_max=T_max, F_lm_max=F_max, omega_sw_max=w_max,
                     dT_override_max=50.0, dF_lm_max=2e4, domega_sw_max=50.0))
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
    s = layer(limits(F_lm_track_max=500.0, track_ticks=5))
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


def _reference_limit(want: float, prev: float, vmax: float, step: float) -> float:
    """The documented rule: saturate to +-vmax, then to prev +- one tick of slew."""
    v = min(max(want, -vmax), vmax)
    return min(max(v, prev - step), prev + step)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-8.0, 8.0), st.floats(-6000.0, 6000.0), st.floats(-9.0, 9.0),
                          st.booleans(), st.sampled_from([LM_FORCE, LM_OFF]),
                          st.sampled_from([ROBOT_VELOCITY, ROBOT_FREE]), st.integers(0, 3)),
                min_size=1, max_size=60))
def test_filter_is_the_saturate_then_slew_rule_exactly(seq):
    """Bit for bit the saturate-then-slew rule on every channel (the fast path for demands within
    the limits included: demands exactly on a limit or one slew step away, signed zeros), with the
    clamp counts of the ticks where the rule changed the demand."""
    lim = limits(T_override_max=2.0, dT_override_max=100.0, F_lm_max=1000.0, dF_lm_max=1e4,
                 omega_sw_max=6.0, domega_sw_max=100.0)
    s = layer(lim)
    clamps = dict.fromkeys(SafetyLayer.CHANNELS, 0)
    for k, (T, F, w, en, lm, robot, snap) in enumerate(seq):
        p = s.prev
        pT = p.T_override if p.override_enable else 0.0
        if snap == 1:  # exactly on the limits
            T, F, w = math.copysign(2.0, T), math.copysign(1000.0, F), math.copysign(6.0, w)
        elif snap == 2:  # exactly one slew step away
            T, F, w = pT + 100.0 * DT, p.F_lm - 1e4 * DT, p.omega_sw + 100.0 * DT
        elif snap == 3:
            T, F, w = -0.0, -0.0, -0.0
        out = s.filter(reading(k * DT), Demand(en, T, lm, F, robot, w))
        want = {"T_override": T if en else 0.0, "F_lm": F if lm == LM_FORCE else 0.0,
                "omega_sw": w if robot == ROBOT_VELOCITY else 0.0}
        exp = {"T_override": _reference_limit(want["T_override"], pT, 2.0, 100.0 * DT),
               "F_lm": _reference_limit(want["F_lm"], p.F_lm, 1000.0, 1e4 * DT),
               "omega_sw": _reference_limit(want["omega_sw"], p.omega_sw, 6.0, 100.0 * DT)}
        for ch, v in exp.items():
            got = getattr(out, ch)
            assert math.copysign(1.0, got) == math.copysign(1.0, v) and got == v, (ch, got, v)
            clamps[ch] += v != want[ch]
        assert s.clamped == clamps
