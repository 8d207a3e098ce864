"""Realtime tick lateness of both simulated rigs, beside the machine's own jitter.

* `realtime_lateness_p99_ms_sim`, `realtime_lateness_max_ms_sim`: a 20 s sine sweep with
  `--realtime` on the protocol rig (drivers, emulated devices, the load cell on its pty, estimator,
  MCAP logging; live view off), SCHED_FIFO priority 20 where the system grants it: p99 and maximum
  of the tick start lateness (ms, the engine's own record, relative to the earliest tick).
* `realtime_lateness_p99_ms_sim_direct`, `realtime_lateness_max_ms_sim_direct`: the same on the
  signal-level rig (`--rig sim-direct`).
* Peer of each: a bare Python 1 kHz loop on the same clock (`MonotonicClock`: absolute deadlines,
  the last 0.2 ms busy-waited) and the same priority, doing ~30 us of interpreter work per tick,
  measured for as long as the run just before it, its lateness counted as the engine counts its
  own (each tick's start against its nominal time, the earliest tick 0). Its p99 and max are what this machine gives any
  Python loop; the ratio says how much the engine adds to it. Targets (idle machine, 60 s
  sweeps): p99 <= 1 ms and max <= 10 ms, kept as ``target``. ``completed`` says the run ended
  without a fault (no watchdog trip), ``overruns`` counts ticks whose work took longer than a tick,
  ``loadavg`` is the 1 min load average before the pair.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

WORK_S = 30e-6


def _work_unit() -> int:
    """Iterations of a small arithmetic loop that take about WORK_S (best of 20)."""
    n = 2000
    best = min(_timed_work(n) for _ in range(20))
    return max(1, int(round(n * WORK_S / best)))


def _timed_work(n: int) -> float:
    t0 = time.perf_counter()
    _work(n)
    return time.perf_counter() - t0


def _work(n: int) -> float:
    x = 0.0
    for i in range(n):
        x += i * 0.5
    return x


def bare_loop(T: float, priority: int = 20) -> dict:
    """p99 and max start lateness (ms) of a bare 1 kHz loop doing ~30 us of work per tick."""
    from procedures.runtime import RealtimePriority
    from rig.clock import MonotonicClock

    n_work = _work_unit()
    n = int(T * 1000)
    clk = MonotonicClock(1000.0, keep_lateness=False)
    start = np.zeros(n)
    pc = time.perf_counter
    with RealtimePriority(priority):
        clk.reanchor()
        for k in range(n):
            start[k] = pc()
            _work(n_work)
            clk.tick()
    # as the engine counts it: the start of each tick against its nominal time, the earliest one 0
    lat = (start - start[0] - np.arange(n) * 1e-3) * 1e3
    lat -= lat.min()
    return {"p99": float(np.percentile(lat, 99)), "max": float(lat.max())}


def _sweep(tmp: Path, rig: str, T: float):
    from procedures.session import run_procedure

    return run_procedure("sine-sweep", sets=[f"T_sweep={T - 1.0}", "t_pre=0.5", "t_post=0.5", "t_fade=0.25"],
                         rig=rig, path=tmp / f"{rig}.mcap", live=False, progress=False, realtime=True)


def _rows(rig: str, res, peer: dict, load: float) -> dict:
    s = res.stats
    key = rig.replace("-", "_")
    out = {}
    for q, target in (("p99", 1.0), ("max", 10.0)):
        v = s.get(f"lateness_ms_{q}", float("nan"))
        out[f"realtime_lateness_{q}_ms_{key}"] = {
            "value": round(v, 3), "unit": "ms",
            "peer": f"bare 1 kHz loop, 30 us work: {q} {peer[q]:.3f} ms; target {target:g} ms",
            "ratio": round(v / peer[q], 3) if peer[q] > 0 else None, "target": target,
            "completed": res.completed, "exit_reason": res.reason, "overruns": int(s.get("overruns", -1)),
            "ticks": int(s.get("ticks", 0)), "loadavg": round(load, 2)}
    return out


def run(quick: bool = False) -> dict:
    from procedures.session import run_procedure

    T = 5.0 if quick else 20.0
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run_procedure("sine-sweep", sets=["T_sweep=1", "t_fade=0.25"], path=tmp / "warmup.mcap", live=False,
                      progress=False)  # imports and compiled kernels before anything is timed
        for rig in ("sim", "sim-direct"):
            load = os.getloadavg()[0]
            peer = bare_loop(T)
            out.update(_rows(rig, _sweep(tmp, rig, T), peer, load))
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=1))
