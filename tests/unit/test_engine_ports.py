"""What the engine needs of its collaborators (procedures/ports.py) is what they have: the rig, the
clocks, the log, the live view and the online estimator, and the test doubles of procedures.testing."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize("port, impl", [
    ("EngineRig", "rig.rig:Rig"), ("Clock", "rig.clock:VirtualClock"), ("Clock", "rig.clock:MonotonicClock"),
    ("LogSink", "epsrig.log:LogWriter"), ("LiveSink", "procedures.live:LiveView"),
    ("OnlineEstimator", "estimator.effects:EffectEstimator"),
    ("EngineRig", "procedures.testing:FakeRig"), ("LogSink", "procedures.testing:MemoryLog"),
])
def test_collaborators_implement_the_engine_ports(port, impl):
    """What the engine calls exists on the real collaborator, with the parameters the port names
    (in order, by name), so the engine needs no probing and a rename breaks here, not in a run."""
    import importlib
    import inspect

    from procedures import ports

    proto = getattr(ports, port)
    mod, _, name = impl.partition(":")
    cls = getattr(importlib.import_module(mod), name)
    members = [m for m in vars(proto) if not m.startswith("_")]
    assert members
    for m in members:
        want = vars(proto)[m]
        if isinstance(want, property):
            assert isinstance(inspect.getattr_static(cls, m), property), m
            continue
        if not callable(want):
            continue
        got = getattr(cls, m, None)
        assert callable(got), f"{name}.{m}"
        p_want = [p for p in inspect.signature(want).parameters if p != "self"]
        p_got = [p for p in inspect.signature(got).parameters if p != "self"]
        assert [p for p in p_got if p in p_want] == p_want, (m, p_want, p_got)
    if port == "Clock":  # the data attributes the port declares, on an instance
        clk = cls(1000.0)
        assert clk.fs == 1000.0 and clk.realtime is (name == "MonotonicClock")


def test_reanchor_keeps_rig_time():
    """A realtime clock re-anchored after a slow start-up keeps its tick count (rig time) and starts
    its lateness statistics over; a lockstep clock has nothing to re-anchor."""
    from rig.clock import MonotonicClock, VirtualClock

    clk = MonotonicClock(1000.0, spin=0.0)
    for _ in range(3):
        clk.tick()
    clk.lateness.append(0.5)  # a start-up backlog
    clk.reanchor()
    assert clk.now() == pytest.approx(0.003) and clk.lateness == [] and clk.lateness_p99() == 0.0
    v = VirtualClock(1000.0)
    v.tick()
    v.reanchor()
    assert v.now() == pytest.approx(0.001) and v.lateness_p99() == 0.0
