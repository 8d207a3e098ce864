"""The engine runs real procedures' plans on `procedures.testing.FakeRig` into `MemoryLog`, with the
limits and watchdogs of config/rig.sim.toml: a completed run logs its steps in plan order and what it
sent, the safety layer keeps every command inside its limit and slew rate, an injected fault or a
silent stream ends the plan in the tick it is seen, in the safe state."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SHORT

from estimator.params import Mechanics
from procedures import get, load_params
from procedures.base import Procedure, ProcedureParams, Step, Tick
from procedures.engine import SAFE_TAIL_S, Engine, RunResult, RunStatus
from procedures.testing import FakeRig, MemoryLog
from rig.backends import load_rig
from rig.command import LM_FORCE, ROBOT_VELOCITY, STREAMS, Command

CFG = load_rig("sim")
LIM = CFG.limits
WATCHDOG = CFG.watchdogs.streams()
DT = 1.0 / CFG.fs
MECH = Mechanics()
ROUNDING = 1e-9  # relative: a slew step or a tick time in floating point
T_FAULT = 1.0  # s of rig time: inside the SHORT step plan (its first rise)


def short(name: str) -> tuple[Procedure, ProcedureParams]:
    """Procedure `name` with the SHORT preset of the test suite's simulated runs."""
    return get(name), load_params(name, [f"{k}={json.dumps(v)}" for k, v in SHORT[name].items()])


def run(proc: Procedure, params: ProcedureParams, rig: FakeRig | None = None) -> tuple[RunResult, FakeRig, MemoryLog]:
    rig = rig if rig is not None else FakeRig(fs=CFG.fs)
    log = MemoryLog()
    res = Engine(proc, params, rig, fs=CFG.fs, limits=LIM, watchdog=WATCHDOG, mech=MECH, writer=log,
                 progress=False).run()
    return res, rig, log


@pytest.mark.parametrize("name", list(SHORT))
def test_a_completed_run_logs_its_steps_in_plan_order_and_what_it_sent(name):
    proc, params = short(name)
    steps = proc.plan(params, MECH)
    res, rig, log = run(proc, params)
    assert res.status is RunStatus.COMPLETED and res.reason == "completed", res.reason
    step_ev = [e for e in log.events if e["kind"] == "step"]
    assert [(e["detail"], e["params"]["phase"], e["params"]["index"]) for e in step_ev] == [
        (s.name, s.phase, i) for i, s in enumerate(steps)]
    # a step lasts its duration to the tick, one that ends on a condition at most that
    end = log.events[-1]
    assert (end["kind"], end["detail"]) == ("end", "completed")
    starts = [e["t"] for e in step_ev] + [end["t"] + DT]
    for s, t0, t1 in zip(steps, starts, starts[1:], strict=False):
        n, n_plan = round((t1 - t0) / DT), max(1, round(s.duration / DT))
        assert n == n_plan if s.until is None else 1 <= n <= n_plan, (s.name, n, n_plan)
    # what the procedure found comes just before the end; no fault, abort or safe-state event
    kinds = [e["kind"] for e in log.events]
    if res.results:
        assert kinds[-2] == "result" and log.events[-2]["params"] == res.results
    assert set(kinds) <= {"step", "step_end", "limit", "result", "end"}, set(kinds)
    # /commands holds what reached rig.send, tick by tick; /signals one row per tick of the plan
    cmd = log.columns("/commands")
    assert len(cmd["t"]) == len(rig.sent) == res.stats["ticks"]
    sent = np.array([(c.T_override, c.F_lm, c.omega_sw) for c in rig.sent]).reshape(-1, 3)
    np.testing.assert_array_equal(np.column_stack([cmd["T_override"], cmd["F_lm"], cmd["omega_sw_cmd"]]), sent)
    t = log.columns("/signals")["t"]
    np.testing.assert_array_equal(t[: len(rig.sent)], cmd["t"])
    np.testing.assert_allclose(np.diff(cmd["t"]), DT, rtol=ROUNDING)


class Demanding(Procedure):
    """Demands ten times every command limit, reversing every half second: long enough for each
    slew-limited command to reach its limit before it reverses."""

    name = "demanding"
    T_REVERSE = 0.5  # s

    def plan(self, p: ProcedureParams, mech: Mechanics) -> list[Step]:
        def law(k: Tick) -> None:
            s = 1.0 if int(k.t_step / self.T_REVERSE) % 2 == 0 else -1.0
            k.cmd.override_enable, k.cmd.T_override = True, s * 10 * LIM.T_override_max
            k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, s * 10 * LIM.F_lm_max
            k.cmd.robot_mode, k.cmd.omega_sw = ROBOT_VELOCITY, s * 10 * LIM.omega_sw_max
        return [Step("demand", "hold", 4 * self.T_REVERSE, law)]


def test_no_command_beyond_a_limit_or_a_slew_rate_reaches_the_rig():
    res, rig, log = run(Demanding(), ProcedureParams())
    assert res.status is RunStatus.COMPLETED, res.reason  # clamping is not a fault
    prev = Command()
    for cmd in rig.sent:
        T = cmd.T_override if cmd.override_enable else 0.0
        pT = prev.T_override if prev.override_enable else 0.0
        assert abs(T) <= LIM.T_override_max and abs(T - pT) <= LIM.dT_override_max * DT * (1 + ROUNDING)
        assert abs(cmd.F_lm) <= LIM.F_lm_max and abs(cmd.F_lm - prev.F_lm) <= LIM.dF_lm_max * DT * (1 + ROUNDING)
        assert abs(cmd.omega_sw) <= LIM.omega_sw_max
        assert abs(cmd.omega_sw - prev.omega_sw) <= LIM.domega_sw_max * DT * (1 + ROUNDING)
        prev = cmd
    # every command was held at its limit (the demand went through the layer, not around it) ...
    assert max(abs(c.T_override) for c in rig.sent) == LIM.T_override_max
    assert max(abs(c.F_lm) for c in rig.sent) == LIM.F_lm_max
    assert max(abs(c.omega_sw) for c in rig.sent) == LIM.omega_sw_max
    # ... and the log says so once per channel
    limits = [e["params"]["channel"] for e in log.events if e["kind"] == "limit"]
    assert sorted(limits) == ["F_lm", "T_override", "omega_sw"]


INJECTIONS = {  # what the rig reports -> the fault kind the run ends with
    "a drive's EMCY": (lambda rig: rig.fault_at(T_FAULT, "emcy", "EMCY 0x2310 (current) from linear_motor"),
                       "emcy"),
    "the e-stop": (lambda rig: rig.estop_at(T_FAULT), "estop"),
}


@pytest.mark.parametrize("what", list(INJECTIONS))
def test_an_injected_fault_ends_the_plan_in_the_safe_state(what):
    inject, kind = INJECTIONS[what]
    rig = FakeRig(fs=CFG.fs)
    inject(rig)
    res, rig, log = run(*short("step"), rig)
    assert res.status is RunStatus.FAULT and res.fault.kind == kind, res.reason
    assert res.t_fault == pytest.approx(T_FAULT, abs=DT / 2)
    # the tick that sees the fault sends nothing and latches the safe state
    assert len(rig.sent) == round(res.t_fault / DT)
    assert rig.t_latch == res.t_fault and res.t_safe == pytest.approx(res.t_fault + DT)
    after = [e for e in log.events if e["t"] >= res.t_fault]
    assert [e["kind"] for e in after] == ["fault", "abort", "safe_state"]
    assert after[0]["params"]["fault_kind"] == kind and after[2]["t"] == res.t_safe
    assert "safe state reached" in res.reason and "\n" not in res.reason
    # the safe command is held and logged for the tail after the safe state: the load is off
    sig = log.columns("/signals")
    assert sig["t"][-1] == pytest.approx(res.t_safe + SAFE_TAIL_S, abs=DT / 2)
    assert np.all(sig["F_r"][sig["t"] > res.t_safe] == 0.0)


@pytest.mark.parametrize("stream", STREAMS)
def test_a_stream_that_falls_silent_trips_its_watchdog(stream):
    rig = FakeRig(fs=CFG.fs)
    rig.stale_at(T_FAULT, stream)
    res, rig, log = run(*short("step"), rig)
    assert res.status is RunStatus.FAULT and res.fault.kind == "watchdog", res.reason
    assert res.fault.params["stream"] == stream
    # the first tick at which the stream's age is beyond its watchdog
    silent = res.t_fault - T_FAULT
    assert WATCHDOG[stream] < silent <= WATCHDOG[stream] + DT * (1 + ROUNDING)
    assert rig.t_latch == res.t_fault
    fault = next(e for e in log.events if e["kind"] == "fault")
    assert fault["params"]["stream"] == stream and fault["t"] == res.t_fault
