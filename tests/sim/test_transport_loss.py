"""The transport going away mid-run: the rig PC's CAN interface raising on send and receive, the load
cell's serial port closing. The simulated rig makes its bus endpoint or port fail as a real one does
(`--fault can_bus_error@T`, `--fault serial_closed@T`), so the real drivers and the engine handle
it: the run ends in the safe state with the log closed and readable, and one line names the
interface."""

from __future__ import annotations

import errno
import math
import re

import pytest

from epsrig.cli import main
from epsrig.log import LogReader
from procedures.engine import RunStatus
from procedures.session import load_rig, open_rig, run_procedure
from rig.rig import Command

SWEEP = {"T_sweep": 1.0, "t_fade": 0.2, "t_pre": 0.2, "t_post": 0.2}
SETS = [f"{k}={v}" for k, v in SWEEP.items()]
T_FAULT = 0.5
CAN_LABEL = "CAN bus 'drives' (interface virtual, channel rig_canopen)"


def _check_run(res, label: str) -> LogReader:
    """A transport fault: detected in the tick after it, named in one line (`label`: a regular
    expression of the interface), the safe state reached, the log complete with its events."""
    assert res.status is RunStatus.FAULT, res.reason
    assert "\n" not in res.reason, res.reason
    m = re.match(rf"fault: ({label}) failed on (send|receive|read|write): ", res.reason)
    assert m, res.reason
    label = m[1]
    assert res.fault.kind == "transport"
    assert T_FAULT <= res.t_fault <= T_FAULT + 0.003
    assert math.isfinite(res.t_safe) and res.t_safe - res.t_fault <= 0.020
    assert "safe state reached" in res.reason
    r = LogReader(res.path)
    assert not r.truncated and r.exit_reason == res.reason
    kinds = [e["kind"] for e in r.events]
    assert kinds.index("fault") < kinds.index("abort") < kinds.index("safe_state")
    # reported once per interface and direction, not once per tick
    said = [e["detail"] for e in r.events if e["kind"] == "rig_log" and e["detail"].startswith(label)]
    assert len(said) == len(set(said)) and 1 <= len(said) <= 2, said
    # the log holds the ticks after the fault too (the safe-state sequence)
    assert r.signals(["F_r"])["t"].max() > res.t_safe
    return r


@pytest.mark.parametrize("kind, label", [
    ("can_bus_error", CAN_LABEL),
    ("can_bus_error:ecu", "CAN bus 'ecu' (interface virtual, channel eps_ecu)"),
])
def test_a_can_interface_that_goes_away_ends_in_the_safe_state(sim_run, kind, label):
    res = sim_run("sine-sweep", faults=[(kind, T_FAULT)], **SWEEP)
    _check_run(res, re.escape(label))
    assert "Network is down" in res.reason


@pytest.mark.parametrize("link", ["url", "pty"])
def test_a_serial_port_that_closes_ends_in_the_safe_state(tmp_path, link):
    # 'pty': the pseudo-terminal hangs up (its master side closed), as an unplugged USB adapter does
    res = run_procedure("sine-sweep", sets=SETS, path=tmp_path / f"{link}.mcap", live=False, progress=False,
                        faults=[("serial_closed", T_FAULT)], loadcell_link=link)
    _check_run(res, r"serial port '[^']+' of the load cell")
    assert "of the load cell failed on read: SerialException" in res.reason


def test_the_cli_names_the_interface_in_one_line(capsys, tmp_path):
    log = tmp_path / "can.mcap"
    code = main(["run", "sine-sweep", "--no-live", "--log", str(log), "--fault", f"can_bus_error@{T_FAULT}",
                 *[a for s in SETS for a in ("--set", s)]])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1, err
    assert err[0].startswith(f"epsrig: error: sine-sweep: fault: {CAN_LABEL} failed on receive: "
                             "CanOperationError: Error receiving: Network is down")
    assert "; safe state reached " in err[0] and err[0].endswith(f"(log: {log})")
    assert LogReader(log).exit_reason.startswith(f"fault: {CAN_LABEL}")


def test_the_signal_level_rig_refuses_the_transport_faults(capsys):
    for kind in ("can_bus_error", "serial_closed"):
        code = main(["run", "sine-sweep", "--rig", "sim-direct", "--no-live", "--fault", f"{kind}@1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and f"--fault {kind}" in err[0] and "--rig sim" in err[0], err


def test_an_oserror_from_the_bus_is_a_transport_fault_not_an_exception():
    """What other python-can interfaces raise when the adapter is gone: an OSError on send and recv."""
    rig = open_rig(load_rig("sim"), seed=0)
    try:
        rig.start()
        bus = rig.buses["drives"]

        def gone(*_a, **_k):
            raise OSError(errno.ENODEV, "No such device")

        bus.send = bus.recv = gone
        for _ in range(20):
            rig.read()
            rig.send(Command())
            rig.advance()
        rd = rig.read()
        t = [f for f in rig.faults if f.kind == "transport"]
        assert [f.detail for f in t] == [
            f"{CAN_LABEL} failed on send: OSError: [Errno {errno.ENODEV}] No such device",
            f"{CAN_LABEL} failed on receive: OSError: [Errno {errno.ENODEV}] No such device"]
        assert rig.transport.errors[CAN_LABEL] >= 20  # every failed call counted, each said once
        assert rd.age["linear_motor"] > 0.010  # the drives' streams went stale, as they do on hardware
    finally:
        rig.close()


def test_the_python_can_virtual_bus_fails_the_same_way():
    rig = open_rig(load_rig("sim"), seed=0, faults=[("can_bus_error", 0.01)], sim_bus="python-can")
    try:
        rig.start()
        for _ in range(30):
            rig.send(Command())
            rig.advance()
        details = [f.detail for f in rig.faults if f.kind == "transport"]
        assert any(d.startswith(f"{CAN_LABEL} failed on receive: CanOperationError") for d in details), details
        assert any(d.startswith(f"{CAN_LABEL} failed on send: CanOperationError") for d in details), details
    finally:
        rig.close()
