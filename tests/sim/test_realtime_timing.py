"""A realtime run says how well it kept time: its log's `run_end` metadata holds the tick lateness
(p50, p99, max), the overruns and the live-view batches dropped, and `epsrig info` prints them. A
short realtime sweep with every core saturated by busy-loop processes still completes, and its
figures show the load."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import time

import pytest

from epsrig.cli import main
from epsrig.log import LogReader
from procedures.session import run_procedure

#: a 2.4 s sweep (rig time, t_pre + T_sweep + t_post): a p99 over 2400 ticks
N_PLAN = 2400
SWEEP = ["T_sweep=2.0", "t_pre=0.2", "t_post=0.2", "t_fade=0.2"]


def _run(path, rt_priority: int):
    res = run_procedure("sine-sweep", sets=SWEEP, path=path, live=False, progress=False, realtime=True,
                        rt_priority=rt_priority)
    assert res.completed, res.reason  # no watchdog trip, no fault
    with LogReader(path) as r:
        return r.run_end["timing"]


@contextlib.contextmanager
def _every_core_busy():
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    try:
        time.sleep(0.3)  # the loops are running before the run starts
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def timings(tmp_path_factory):
    d = tmp_path_factory.mktemp("rt")
    # scheduler untouched (rt_priority 0) for the comparison: the busy loops then compete with
    # the tick loop on equal terms, which is what the figures must show
    out = {"idle": (d / "idle.mcap", _run(d / "idle.mcap", 0))}
    with _every_core_busy():
        out["loaded"] = (d / "loaded.mcap", _run(d / "loaded.mcap", 0))
        out["loaded, realtime priority"] = (d / "loaded-rt.mcap", _run(d / "loaded-rt.mcap", 20))
    return out


def test_a_realtime_log_records_its_timing(timings):
    path, tm = timings["idle"]
    assert tm["ticks"] >= N_PLAN
    lat = tm["lateness_ms"]
    assert 0.0 <= lat["p50"] <= lat["p99"] <= lat["max"]
    assert 0 <= tm["overruns"] <= tm["ticks"]
    assert tm["live_batches"] is None and tm["live_dropped"] is None  # run without a live view
    err = io.StringIO()
    with contextlib.redirect_stdout(err):
        assert main(["info", str(path)]) == 0
    line = [ln for ln in err.getvalue().splitlines() if ln.strip().startswith("timing")]
    assert len(line) == 1 and f"p99 {lat['p99']:.3f} ms" in line[0] and f"{tm['overruns']} overruns" in line[0]


def test_a_saturated_machine_shows_in_the_figures(timings):
    """Every core busy: the sweep completes (with and without a realtime priority), and without
    one the loop is descheduled for whole scheduler slices (a few ms each), so its p99 lateness
    exceeds a tick period. (Not compared with the "idle" run: under the suite's two workers that
    run shares the machine with the other worker's test, measured once at 22 ms p99.)"""
    loaded = timings["loaded"][1]
    assert loaded["lateness_ms"]["p99"] > 1.0  # ms: one tick period
    assert timings["loaded, realtime priority"][1]["ticks"] >= N_PLAN


def test_a_virtual_clock_run_records_no_timing(tmp_path):
    """Wall-clock figures of a lockstep simulated run say nothing about the rig: not recorded."""
    res = run_procedure("step", sets=["levels=[500.0]", "t_hold=0.2", "t_pre=0.1", "t_post=0.1"],
                        path=tmp_path / "v.mcap", live=False, progress=False)
    assert res.completed
    with LogReader(res.path) as r:
        assert "timing" not in r.run_end
