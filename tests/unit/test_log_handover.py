"""The log writer's two sides (epsrig/log/chunk_writer.py): the calling side only stores samples
and hands the rest over; encoding, chunks and the file are jobs, run at once or on the writer
thread. These tests hold that the thread changes nothing in the file, that the samples come back
in the order and with the values written, and that no job runs on the calling thread once the
writer thread is started (a realtime tick never encodes a record)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import epsrig.log.writer as writer_mod
from epsrig.errors import EpsrigError
from epsrig.log import LogReader, LogWriter
from epsrig.log.writer import BLOCK_ROWS

NAMES = ["F_r", "T_sen", "omega_rot"]
JOBS = ("_put_rows", "_put_signals", "_put_can", "_put_serial", "_put_event", "_emit_chunk", "_emit_metadata")


@pytest.fixture(autouse=True)
def fixed_clock(monkeypatch):
    monkeypatch.setattr(writer_mod, "utc_now", lambda: "2000-01-01T00:00:00Z")


def _values(k: int) -> tuple[float, float, float]:
    return (float(k), -0.5 * k, np.nan if k % 97 == 0 else 1e-3 * k)


def _write(path, threaded: bool, on_job=None) -> LogWriter:
    """Three runs' worth of 1 kHz samples with a flush interval longer than a signal block (blocks
    fill before the flush), chunks small enough to be cut inside a block, a write_block between
    single samples of the same channel, raw CAN in blocks of 8 ticks on two buses, serial chunks,
    events and metadata."""
    w = LogWriter(path, metadata={"procedure": "t", "git_commit": "y"}, chunk_size=8 << 10, flush_interval=2.0)
    if threaded:
        w.start_thread()
    if on_job is not None:
        for name in JOBS:
            setattr(w, name, on_job(getattr(w, name)))
    w.add_signals("/signals", NAMES)
    w.add_signals("/estimator", ["F_r_hat"])
    frames = []
    for k in range(3 * BLOCK_ROWS + 100):
        t = k * 1e-3
        if k == 700:  # 50 samples at once, between the single ones
            tb = (700 + np.arange(50)) * 1e-3
            w.write_block("/signals", tb, np.array([_values(700 + j) for j in range(50)]))
        if 700 <= k < 750:
            continue
        w.write("/signals", t, _values(k))
        w.write("/estimator", t, (2.0 * k,))
        frames += [("ecu" if j % 3 else "drives", t, 0x100 + j, j == 4, bytes([k % 256, j] * (j % 5)), j % 2 == 0)
                   for j in range(9)]
        if k % 8 == 7:
            w.write_can_batch(frames)
            frames = []
        w.write_serial("loadcell", t, b"\x02" + bytes([k % 256]) * 11)
        if k % 300 == 0:
            w.write_event(t, "step", f"step {k}", index=k)
        if k == 1000:
            w.add_metadata({"halfway": True})
    w.write_can_batch(frames)
    return w


def test_the_writer_thread_writes_the_synchronous_file_byte_for_byte(tmp_path):
    paths = {}
    for threaded in (False, True):
        paths[threaded] = tmp_path / f"{threaded}.mcap"
        _write(paths[threaded], threaded).close()
    assert paths[True].read_bytes() == paths[False].read_bytes()
    r = LogReader(paths[True])
    n = 3 * BLOCK_ROWS + 100
    s = r.signals(NAMES)
    np.testing.assert_array_equal(s["t"], np.arange(n) * 1e-3)
    expect = np.array([_values(k) for k in range(n)])
    for j, name in enumerate(NAMES):
        np.testing.assert_array_equal(s[name], expect[:, j])
    assert len(r.can_frames("ecu")) + len(r.can_frames("drives")) == 9 * (n - 50)
    assert [e["detail"] for e in r.events] == [f"step {k}" for k in range(0, n, 300)]
    assert r.metadata["halfway"] is True and not r.truncated


def test_no_job_runs_on_the_calling_thread_once_the_writer_thread_runs(tmp_path):
    ran_on: dict[str, set[int]] = {}

    def on_job(fn):
        def job(*a):
            ran_on.setdefault(fn.__name__, set()).add(threading.get_ident())
            return fn(*a)
        return job

    _write(tmp_path / "t.mcap", True, on_job).close()
    assert {"_put_rows", "_put_signals", "_put_can", "_put_serial", "_put_event", "_emit_chunk"} <= set(ran_on)
    threads = set().union(*ran_on.values())
    assert len(threads) == 1 and threading.get_ident() not in threads


def test_a_bad_sample_or_frame_is_refused_at_the_call_with_the_thread_running(tmp_path):
    with LogWriter(tmp_path / "bad.mcap") as w:
        w.start_thread()
        w.add_signals("/signals", NAMES)
        with pytest.raises(EpsrigError, match=r"/signals has 3 signals"):
            w.write("/signals", 0.0, (1.0, 2.0))
        with pytest.raises(EpsrigError, match=r"/signals: a value is not a number"):
            w.write("/signals", 0.0, (1.0, "x", 3.0))
        w.write("/signals", 0.0, (1.0, None, 3.0))  # None is logged as NaN
        with pytest.raises(EpsrigError, match=r"CAN frame 0x10 on ecu: 65 data bytes"):
            w.write_can_batch([("ecu", 0.0, 0x11, False, b"\x01", True), ("ecu", 0.0, 0x10, False, bytes(65), True),
                               ("ecu", 0.001, 0x12, False, b"\x02", True)])
    r = LogReader(tmp_path / "bad.mcap")
    s = r.signals(NAMES)
    assert len(s["t"]) == 1 and np.isnan(s["T_sen"][0])
    assert list(r.can_frames("ecu")["id"]) == [0x11, 0x12]  # the good frames of the batch are kept
