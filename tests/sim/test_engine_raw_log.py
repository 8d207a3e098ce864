"""What a run hands its log in blocks: every raw CAN frame and serial chunk the protocol rig
captured reaches the log, also those of the last ticks of the safe-state tail (the engine drains
the raw traffic every few ticks and once at the end); and the rig's one `Reading`, filled in place,
still reports each new fault in exactly one reading."""

from __future__ import annotations

from epsrig.log import LogReader
from procedures import get
from procedures.engine import Engine, RunStatus
from procedures.session import open_rig, prepare
from rig.command import Command


def test_every_raw_frame_of_a_faulted_run_is_in_its_log(tmp_path):
    from epsrig.log import LogWriter

    prep = prepare("sine-sweep", sets=["T_sweep=0.6", "t_pre=0.1", "t_post=0.1", "t_fade=0.05"], rig="sim")
    rig = open_rig(prep.rig_cfg, seed=3, faults=[("ecu_silent", 0.4133)], realtime=False)
    drained = {"can": 0, "serial": 0}
    drain = rig.drain_raw

    def counted():
        frames, chunks = drain()
        drained["can"] += len(frames)
        drained["serial"] += len(chunks)
        return frames, chunks
    rig.drain_raw = counted
    path = tmp_path / "raw.mcap"
    w = LogWriter(path, metadata={"procedure": "sine-sweep"})
    try:
        res = Engine(get("sine-sweep"), prep.params, rig, fs=prep.fs, limits=prep.limits, watchdog=prep.watchdog,
                     mech=prep.mech, writer=w).run()
        left = drain()  # what the rig holds after the run: nothing, the engine took it all
    finally:
        rig.close()
        w.close()
    assert res.status is RunStatus.FAULT and res.fault.kind == "watchdog", res.reason
    assert left == ([], [])
    r = LogReader(path)
    counts = {c["topic"]: c["count"] for c in r.channels()}
    assert drained["can"] > 1000 and drained["serial"] > 500
    assert sum(n for tp, n in counts.items() if tp.startswith("/can/")) == drained["can"]
    assert sum(n for tp, n in counts.items() if tp.startswith("/serial/")) == drained["serial"]
    # the last raw frames are those of the last logged tick of the safe-state tail
    t_last = r.signals(["F_r"])["t"][-1]
    assert max(float(r.can_frames(bus)["t"].max()) for bus in ("ecu", "drives")) >= t_last - 1e-9


def test_each_new_fault_is_in_exactly_one_reading():
    prep = prepare("sine-sweep", rig="sim-direct")
    rig = open_rig(prep.rig_cfg, seed=0, faults=[("drive_fault:steering_robot", 0.05)], realtime=False)
    try:
        rig.start()
        first = rig.read()
        seen = []
        for _ in range(120):
            rig.send(Command())
            rig.advance()
            rd = rig.read()
            assert rd is first  # one Reading, filled in place
            seen += [(f.kind, f.detail) for f in rd.faults]
    finally:
        rig.close()
    assert seen and len(set(seen)) == len(seen)
    assert any(kind == "drive_fault" for kind, _d in seen)
