"""The log's writer thread (epsrig/log/background.py): the same file, byte for byte, as a
synchronous writer; and a writer that cannot keep up is a `log_backlog` fault of the run, not a
stalled tick, with nothing lost from the log. No timing is asserted: the full queue is made
deterministic with a queue of one job and a writer thread held on an event."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import epsrig.log.writer as writer_mod
from epsrig.log import LogReader, LogWriter
from procedures.engine import RunStatus


def _write_run(path, threaded: bool, hold: threading.Event | None = None, max_jobs: int = 256):
    """A small run's worth of records: signals, raw CAN, serial, events, metadata in the middle;
    64 kB chunks, so that many chunks are cut and handed over."""
    w = LogWriter(path, metadata={"procedure": "t", "started_utc": "x", "git_commit": "y"},
                  chunk_size=64 << 10, flush_interval=0.05)
    if threaded:
        w.start_thread(wait_when_full=hold is None, max_jobs=max_jobs)
    if hold is not None:
        emit_chunk = w._emit_chunk

        def held(*a):
            hold.wait()
            emit_chunk(*a)
        w._emit_chunk = held
    w.add_signals("/signals", ["F_r", "T_sen"])
    backlog_at = None
    for k in range(3000):
        t = k * 1e-3
        w.write("/signals", t, (float(k), -0.5 * k))
        w.write_can_batch([("ecu", t, 0x100 + k % 7, False, bytes([k % 256] * 8), True)])
        if k % 10 == 0:
            w.write_serial("loadcell", t, b"\x02abc" + bytes([k % 256]))
        if k % 500 == 0:
            w.write_event(t, "step", f"step {k}", index=k)
        if k == 1500:
            w.add_metadata({"halfway": True})
        if backlog_at is None and w.backlog is not None:
            backlog_at = k
    return w, backlog_at


@pytest.fixture
def fixed_clock(monkeypatch):
    monkeypatch.setattr(writer_mod, "utc_now", lambda: "2000-01-01T00:00:00Z")


def test_threaded_log_is_byte_identical_and_in_order(tmp_path, fixed_clock):
    paths = {}
    for threaded in (False, True):
        p = paths[threaded] = tmp_path / f"{threaded}.mcap"
        w, backlog_at = _write_run(p, threaded)
        assert backlog_at is None
        w.close()
    assert paths[True].read_bytes() == paths[False].read_bytes()
    r = LogReader(paths[True])
    s = r.signals(["F_r", "T_sen"])
    np.testing.assert_array_equal(s["F_r"], np.arange(3000.0))
    assert [e["detail"] for e in r.events] == [f"step {k}" for k in range(0, 3000, 500)]
    assert len(r.can_frames("ecu")) == 3000
    assert r.metadata["halfway"] is True and r.exit_reason == "completed"


def test_a_full_queue_sets_the_backlog_and_loses_nothing(tmp_path, fixed_clock):
    hold = threading.Event()
    p = tmp_path / "held.mcap"
    w, backlog_at = _write_run(p, True, hold=hold, max_jobs=1)
    try:
        # the thread holds one chunk and the queue one more: the third chunk cut finds it full
        assert backlog_at is not None and backlog_at < 3000
        assert w.backlog.startswith("log writer behind")
    finally:
        hold.set()
    w.close()
    ref = tmp_path / "ref.mcap"
    wr, _ = _write_run(ref, False)
    wr.close()
    assert p.read_bytes() == ref.read_bytes()


def test_a_log_writer_that_falls_behind_is_a_log_backlog_fault(tmp_path):
    """The engine checks the writer once per tick: a realtime writer whose queue is full ends the
    run with fault kind `log_backlog`, the safe state is reached, and the log is complete."""
    from procedures import get
    from procedures.engine import Engine
    from procedures.session import open_rig, prepare

    prep = prepare("sine-sweep", sets=["T_sweep=2.0", "t_pre=0.2", "t_post=0.2", "t_fade=0.2"], rig="sim-direct")
    path = tmp_path / "backlog.mcap"
    w = LogWriter(path, metadata={"procedure": "sine-sweep"})
    w.start_thread(wait_when_full=False, max_jobs=1)  # as a realtime run starts it; the engine keeps it
    hold = threading.Event()
    emit_chunk = w._emit_chunk

    def held(*a):
        hold.wait()
        emit_chunk(*a)
    w._emit_chunk = held
    rig = open_rig(prep.rig_cfg, seed=1, faults=[], realtime=False)
    res = None
    try:
        res = Engine(get("sine-sweep"), prep.params, rig, fs=prep.fs, limits=prep.limits, watchdog=prep.watchdog,
                     mech=prep.mech, writer=w).run()
    finally:
        hold.set()
        rig.close()
        w.close(res.reason if res is not None else "error")
    assert res.status is RunStatus.FAULT and res.fault.kind == "log_backlog", res.reason
    assert res.t_safe >= res.t_fault
    r = LogReader(path)
    assert not r.truncated
    kinds = [e["kind"] for e in r.events]
    assert kinds.index("fault") < kinds.index("safe_state")
    t = r.signals(["F_r"])["t"]
    assert len(t[t <= res.t_fault + 1e-9]) == int(round(res.t_fault * prep.fs)) + 1
