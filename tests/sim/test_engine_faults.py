"""Reliability on the simulated rig: for every fault kind of the simulator the run ends
non-zero with a one-line reason, the safe state is reached within 20 ms of rig time, and the log is
readable with every sample up to the fault and the fault / abort / safe_state events. Plus Ctrl-C /
SIGTERM and the safety limits at the Rig.send boundary (hypothesis, random control laws)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epsrig.log import LogReader
from procedures.engine import RunStatus

REPO = Path(__file__).resolve().parents[2]
FAULT_KINDS = ["ecu_silent", "ecu_bad_crc", "drive_fault", "loadcell_dropout", "loadcell_garbage", "estop",
               "bus_off", "end_stop", "can_bus_error", "serial_closed"]
T_FAULT = 1.5



def _watchdog_max() -> float:
    """s, the longest stream watchdog of config/rig.sim.toml (the detection bound of a stale stream)."""
    from procedures.session import load_rig

    return max(load_rig("sim").watchdogs.streams().values())
# a short sine sweep: the rack moves, the estimator runs, every actuator is commanded
SWEEP = {"T_sweep": 4.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5}


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_fault_reaches_safe_state(sim_run, kind):
    res = sim_run("sine-sweep", faults=[(kind, T_FAULT)], **SWEEP)
    assert res.status is RunStatus.FAULT, res.reason
    assert "\n" not in res.reason and res.reason.startswith("fault: ")
    assert res.fault is not None
    # detected after the injection, at the latest when a watchdog runs out (stale streams) ...
    assert T_FAULT <= res.t_fault + 1e-9
    assert res.t_fault - T_FAULT <= _watchdog_max() + 0.002, (res.t_fault, res.reason)
    # ... and the safe state, confirmed by the rig, within 20 ms of rig time of the fault
    assert res.t_safe - res.t_fault <= 0.020 + 1e-9, (res.t_fault, res.t_safe, res.reason)
    r = LogReader(res.path)
    assert not r.truncated and r.exit_reason.startswith("fault: ")
    kinds = [e["kind"] for e in r.events]
    for k in ("fault", "abort", "safe_state"):
        assert k in kinds, (k, kinds)
    assert kinds.index("fault") < kinds.index("abort") < kinds.index("safe_state")
    # every sample up to the fault, on the regular tick grid
    s = r.signals(["T_sen", "F_r"])
    t = s["t"]
    upto = t[t <= res.t_fault + 1e-9]
    assert len(upto) == int(round(res.t_fault * 1000)) + 1
    assert np.allclose(np.diff(upto), 1e-3, atol=1e-6)
    # no actuator command after the fault: the rig's safe-state sequence took over
    cmd = r.signals(["T_override", "F_lm"], topic="/commands")
    assert cmd["t"].max() < res.t_fault + 1e-9


def test_cli_fault_exit_one_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-m", "epsrig.cli", "run", "sine-sweep", "--no-live", "--out",
                        str(tmp_path), "--fault", "estop@1.0", *[f"--set={k}={v}" for k, v in SWEEP.items()]],
                       capture_output=True, text=True, timeout=240, env=env, cwd=REPO)
    assert p.returncode == 3
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and "fault" in err[0] and "Traceback" not in p.stderr
    log = Path(p.stdout.strip())
    assert log.exists() and LogReader(log).exit_reason.startswith("fault")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_aborts_to_safe_state(tmp_path, sig, code):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = tmp_path / "run.mcap"
    p = subprocess.Popen([sys.executable, "-m", "epsrig.cli", "run", "sine-sweep", "--no-live", "--realtime",
                          "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, cwd=REPO)
    # wait until the run is under way (the log has data), then interrupt
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and (not log.exists() or log.stat().st_size < 20_000):
        time.sleep(0.1)
    time.sleep(0.5)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    # one error line; a loaded test machine may also be told that its realtime ticks were late
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("epsrig: warning: realtime ticks late")]
    assert len(lines) == 1 and "aborted by" in lines[0], err
    r = LogReader(log)
    kinds = [e["kind"] for e in r.events]
    assert "abort" in kinds and "safe_state" in kinds
    assert r.exit_reason.startswith("aborted by")


# ---------------------------------------------------------------------------------------------------
# hypothesis at the Rig.send boundary: random control laws on the real simulated rig
class _Spy:
    """Wraps the real rig; records every Command that reaches rig.send (not a fake rig)."""

    def __init__(self, rig):
        self._rig = rig
        self.sent = []

    def send(self, cmd):
        self.sent.append(cmd)
        return self._rig.send(cmd)

    def __getattr__(self, name):
        return getattr(self._rig, name)


segment = st.tuples(st.floats(-50, 50, allow_nan=False), st.floats(-2e4, 2e4), st.floats(-100, 100),
                    st.booleans(), st.sampled_from([0, 1]), st.floats(0.5, 200.0))


@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(segment, min_size=1, max_size=4), st.booleans())
def test_random_laws_never_exceed_limits_at_send(segments, nan_law):
    from procedures.base import Procedure, ProcedureParams, Step
    from procedures.engine import Engine
    from procedures.safety import LM_FORCE, SafetyLayer
    from procedures.session import open_rig, prepare

    class Random(Procedure):
        name = "random"
        Params = ProcedureParams

        def plan(self, p, mech):
            steps = []
            for i, (T, F, w, en, robot, f) in enumerate(segments):
                def law(k, T=T, F=F, w=w, en=en, robot=robot, f=f, i=i):
                    s = math.sin(2 * math.pi * f * k.t_step)
                    k.cmd.override_enable, k.cmd.T_override = en, T * s
                    k.cmd.lm_mode, k.cmd.F_lm = LM_FORCE, F * s
                    k.cmd.robot_mode, k.cmd.omega_sw = robot, w * s
                    if nan_law and k.t_step > 0.1 and i == len(segments) - 1:
                        k.cmd.T_override = math.nan
                steps.append(Step(f"seg {i}", "measure", 0.15, law))
            return steps

    prep = prepare("step")  # the sim rig's limits
    lim = prep.limits
    rig = _Spy(open_rig(prep.rig_cfg, seed=1, faults=[], realtime=False))
    try:
        eng = Engine(Random(), ProcedureParams(), rig, fs=prep.fs, limits=lim, watchdog=prep.watchdog, mech=prep.mech)
        res = eng.run()
    finally:
        rig.close()
    # faults are allowed (a random law may push the rack into its soft limit); limits never broken
    assert rig.sent, res.reason
    check = SafetyLayer(lim, prep.watchdog, 1.0 / prep.fs)
    from procedures.safety import Demand

    prev = Demand()
    for c in rig.sent:
        d = Demand(bool(c.override_enable), float(c.T_override), int(c.lm_mode), float(c.F_lm),
                   int(c.robot_mode), float(c.omega_sw))
        assert check.within_limits(d, prev), (d, prev)
        prev = d
    if nan_law:
        assert res.status is RunStatus.FAULT


def test_override_frames_on_the_bus_within_limits(tmp_path):
    """The actual EPS_OverrideCmd CAN frames in the log (decoded with the DBC) never carry a torque
    beyond the limit or a step beyond the slew rate, whatever the control law demands."""
    import cantools

    from epsrig.log import LogWriter
    from procedures.base import Procedure, ProcedureParams, Step
    from procedures.engine import Engine
    from procedures.session import open_rig, prepare

    class Greedy(Procedure):
        name = "greedy"
        Params = ProcedureParams

        def plan(self, p, mech):
            def law(k):  # +-50 Nm square wave at 20 Hz, far beyond every limit
                k.cmd.override_enable = True
                k.cmd.T_override = 50.0 if int(k.t_step * 40) % 2 == 0 else -50.0
            return [Step("greedy", "measure", 0.3, law)]

    prep = prepare("step", sets=["rig.limits.T_override_max=1.0"])  # the wheel is free: keep it slow
    lim = prep.limits
    assert lim.T_override_max == 1.0
    path = tmp_path / "greedy.mcap"
    w = LogWriter(path, metadata={"procedure": "greedy"})
    rig = open_rig(prep.rig_cfg, seed=2, faults=[], realtime=False)
    try:
        res = Engine(Greedy(), ProcedureParams(), rig, fs=prep.fs, limits=lim, watchdog=prep.watchdog, mech=prep.mech, writer=w).run()
    finally:
        rig.close()
        w.close()
    db = cantools.database.load_file(str(REPO / "config" / prep.rig_cfg.ecu.dbc))
    msg = db.get_message_by_name(prep.rig_cfg.ecu.msg_override)
    f = LogReader(path).can_frames("ecu")
    tx = f[(f["id"] == msg.frame_id) & ~f["is_rx"]]
    assert res.completed, res.reason
    assert len(tx) >= 300
    dec = [msg.decode(bytes(d[:8]), decode_choices=False) for d in tx["data"]]
    T = np.array([m["T_override"] for m in dec])
    en = np.array([bool(m["OverrideEnable"]) for m in dec])
    q = msg.get_signal_by_name("T_override").scale
    assert np.abs(T).max() <= lim.T_override_max + q
    assert np.abs(T).max() >= lim.T_override_max - q  # the demand did reach the clamp
    both = en[1:] & en[:-1]  # releasing the override (safe state) is a step to 0 by design
    assert both.sum() > 250
    assert np.abs(np.diff(T))[both].max() <= lim.dT_override_max / prep.fs + 2 * q
