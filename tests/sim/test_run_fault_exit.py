"""A fault on the simulated rig ends the run with `RunStatus.FAULT`, and its error is a `RigFault`
with exit code 3; a completed run is no error (the mapping on plain data:
tests/unit/test_run_status.py)."""

from __future__ import annotations

from epsrig.cli import exit_code
from epsrig.errors import RigFault
from procedures.engine import RunStatus

#: about 1 s of rig time on the signal-level rig
STEP = {"levels": [300.0, 0.0], "t_hold": 0.3, "t_pre": 0.1, "t_post": 0.1}


def test_a_fault_ends_the_run_with_status_fault_and_exit_3(sim_run):
    res = sim_run("step", rig="sim-direct", faults=[("estop", 0.5)], **STEP)
    assert res.status is RunStatus.FAULT and res.fault.kind == "estop", res.reason
    err = res.error("step")
    assert isinstance(err, RigFault) and exit_code(err) == 3 and res.reason in str(err)
    done = sim_run("step", rig="sim-direct", **STEP)
    assert done.status is RunStatus.COMPLETED and done.error("step") is None, done.reason
