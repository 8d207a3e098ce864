"""Where a realtime tick loses its deadline: a `--realtime` sine sweep with per-tick timers around
the engine's collaborators, then the ticks that made the loop late, part by part.

    python scripts/realtime_lateness.py                      # 15 s sweeps, protocol and direct rig
    python scripts/realtime_lateness.py --rig sim-direct --T 30 --top 5
    python scripts/realtime_lateness.py --live               # with the live view (.rrd) on
    python scripts/realtime_lateness.py --busy 2 --link pty  # two busy loops beside it; load cell on a pty

Per tick it records the engine's start lateness and cost, the thread's CPU time, its involuntary
context switches (getrusage: the kernel took the core away), the clock's own wake-up lateness and
the time inside each timed part. A late tick is the *previous* tick's fault: its work ran long, or
its sleep woke late, so the report ranks ticks by how much the lateness grew at the next tick and
prints where that tick's wall time went. `wall - cpu - sleep` is time the thread was runnable or
blocked but not running: another process on the core, a kernel worker it waited for (the pty), or
the GIL held by another thread.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N_MAX = 200_000
_K = [0]  # the current tick (set by the timed rig.read)
PARTS: dict[str, np.ndarray] = {}


def _timed(name: str, fn, *, starts_tick: bool = False):
    arr = PARTS.setdefault(name, np.zeros(N_MAX))
    pc = time.perf_counter

    def wrapper(*a, **kw):
        t0 = pc()
        try:
            return fn(*a, **kw)
        finally:
            arr[_K[0]] += pc() - t0
    if starts_tick:
        return _tick_start(wrapper)
    return wrapper


TICK = {name: np.zeros(N_MAX) for name in ("wall", "cpu", "ivcsw", "vcsw", "minflt", "majflt")}


def _tick_start(read):
    """rig.read opens a tick: the previous one's wall time, CPU time and preemptions are closed."""
    pc, tt, ru = time.perf_counter, time.thread_time, resource.getrusage
    who = resource.RUSAGE_THREAD

    def sample():
        r = ru(who)
        return pc(), tt(), r.ru_nivcsw, r.ru_nvcsw, r.ru_minflt, r.ru_majflt
    last = list(sample())
    names = ("wall", "cpu", "ivcsw", "vcsw", "minflt", "majflt")

    def wrapper(*a, **kw):
        now = sample()
        k = _K[0]
        for name, x, x0 in zip(names, now, last, strict=True):
            TICK[name][k] += x - x0
        last[:] = now
        if k < N_MAX - 1:
            _K[0] = k + 1
        return read(*a, **kw)
    return wrapper


def _wrap(obj, attr: str, name: str, **kw) -> None:
    if obj is not None and hasattr(obj, attr):
        setattr(obj, attr, _timed(name, getattr(obj, attr), **kw))


def instrument(eng) -> None:
    """Timers on what a tick calls (instance attributes shadow the methods)."""
    rig = eng.rig
    _wrap(rig, "read", "rig.read", starts_tick=True)
    _wrap(rig, "send", "rig.send")
    _wrap(rig, "advance", "rig.advance")
    _wrap(rig.clock, "tick", "advance > clock.tick (sleep)")
    _wrap(rig, "_pump", "advance > _pump")
    _wrap(rig, "_poll_serial", "advance > _poll_serial")
    _wrap(getattr(rig, "control", None), "apply", "advance > control.apply")
    _wrap(getattr(rig, "backend", None), "step", "advance > world.step")
    if getattr(rig, "backend", None) is None:
        _wrap(rig.world, "step", "advance > world.step")
    for dev in ("ecu", "lm", "robot"):
        _wrap(getattr(rig, dev), "transmit", "advance > drivers.transmit")
    world = rig.world if hasattr(rig, "world") else rig.backend.world
    _wrap(world.plant, "step", "advance > world > plant.step")
    for a in ("transmit", "process_rx"):
        _wrap(world.lc, a, f"advance > world > loadcell.{a}")
    if eng.est is not None:
        _wrap(eng.est, "step_tick", "estimator.step_tick")
    _wrap(eng.safety, "filter", "safety.filter")
    if eng.w is not None:
        for a in ("write_rows", "write_can_batch", "write_serial_batch", "write_event", "flush", "_write_chunk"):
            _wrap(eng.w, a, f"log.{a}")
    if eng.live is not None:
        _wrap(eng.live, "add_rows", "live.add_rows")
        _wrap(eng.live, "event", "live.event")
    _wrap(eng, "_drain_raw", "drain_raw (+log raw)")
    for s in eng.steps:
        s.law = _timed("step.law", s.law)


def _thread_policies() -> str:
    """name: policy/priority of every native thread of the process (at the end of the loop)."""
    out = []
    for tid in sorted(os.listdir("/proc/self/task")):
        try:
            name = Path(f"/proc/self/task/{tid}/comm").read_text().strip()
            pol = {os.SCHED_FIFO: "fifo", os.SCHED_OTHER: "other"}.get(os.sched_getscheduler(int(tid)), "?")
            out.append(f"{name}:{pol}/{os.sched_getparam(int(tid)).sched_priority}")
        except OSError:
            continue
    return " ".join(out)


def _run(rig: str, T: float, live: bool, tmp: Path, link: str | None = None):
    import procedures.session as session

    captured = {}
    Engine = session.Engine

    class TimedEngine(Engine):
        def run(self):
            instrument(self)
            return super().run()

        def _record_stats(self, st):
            captured["threads"] = _thread_policies()
            captured["times"] = st.times
            captured["n"] = st.k_tick
            super()._record_stats(st)

    for a in TICK.values():
        a[:] = 0
    PARTS.clear()
    _K[0] = 0
    session.Engine = TimedEngine
    try:
        res = session.run_procedure("sine-sweep", sets=[f"T_sweep={T - 1.0}", "t_pre=0.5", "t_post=0.5",
                                                        "t_fade=0.25"], rig=rig, path=tmp / f"{rig}.mcap",
                                    live=None if live else False, spawn=False, progress=False, realtime=True,
                                    loadcell_link=link)
    finally:
        session.Engine = Engine
    return res, captured


def report(rig: str, res, cap: dict, top: int) -> None:
    n = cap["n"]
    lat = cap["times"].lateness[:n] * 1e3
    lat = lat - lat.min()
    cost = cap["times"].cost[:n] * 1e3
    s = res.stats
    print(f"\n== {rig}: {res.status.value} ({res.reason}), {n} ticks, lateness p50 {s['lateness_ms_p50']:.2f} "
          f"p99 {s['lateness_ms_p99']:.2f} max {s['lateness_ms_max']:.2f} ms, {s['overruns']} overruns, "
          f"cost mean {s['tick_cost_us_mean']:.0f} us p99 {s['tick_cost_us_p99']:.0f} us")
    for w in res.warnings:
        print(f"   warning: {w}")
    print(f"   threads: {cap['threads']}")
    # timer index 1 holds the start-up after the warm-up read; engine tick j's work is index j + 2,
    # so the growth of lateness at tick i (the work or sleep of tick i - 1) is in index i + 1
    grow = np.diff(lat, prepend=lat[0])
    worst = np.argsort(grow)[::-1][:top]
    print(f"   late ticks > 1 ms: {int(np.count_nonzero(lat > 1))}, growth > 1 ms at {int(np.count_nonzero(grow > 1))} "
          f"ticks; involuntary switches {int(TICK['ivcsw'][:n + 2].sum())} in the run")
    for i in sorted(worst):
        k = i + 1
        wall, cpu, iv = TICK["wall"][k] * 1e3, TICK["cpu"][k] * 1e3, int(TICK["ivcsw"][k])
        other = "/".join(str(int(TICK[x][k])) for x in ("vcsw", "minflt", "majflt"))
        sleep = PARTS.get("advance > clock.tick (sleep)", np.zeros(N_MAX))[k] * 1e3
        print(f"   tick {i:6d}: lateness +{grow[i]:6.2f} -> {lat[i]:6.2f} ms; previous tick wall {wall:6.2f} "
              f"cpu {cpu:5.2f} sleep {sleep:5.2f} off-cpu {wall - cpu - sleep:6.2f} ms, cost {cost[i - 1]:.2f} ms, "
              f"{iv} preemptions, voluntary switches/minor/major faults {other}")
        parts = sorted(((PARTS[p][k] * 1e3, p) for p in PARTS if PARTS[p][k] > 2e-4), reverse=True)
        print("      " + ", ".join(f"{p} {v:.2f}" for v, p in parts[:6]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", action="append", help="sim, sim-direct (repeatable; default both)")
    ap.add_argument("--T", type=float, default=15.0, help="s of rig time of the sweep")
    ap.add_argument("--top", type=int, default=8, help="late ticks to break down")
    ap.add_argument("--live", action="store_true", help="live view on (saved to .rrd)")
    ap.add_argument("--link", choices=("pty", "url"), default=None,
                    help="the simulated load cell's line (default: open_rig's, the in-memory line)")
    ap.add_argument("--busy", type=int, default=0, metavar="N",
                    help="N busy-loop processes beside the runs (a loaded machine)")
    ap.add_argument("--cold", action="store_true",
                    help="no lockstep warm-up run first (what a fresh `epsrig run` process meets)")
    a = ap.parse_args()
    import procedures.session as session

    tmp = Path(tempfile.mkdtemp())
    if not a.cold:
        session.run_procedure("sine-sweep", sets=["T_sweep=1", "t_fade=0.25"], rig="sim", path=tmp / "w.mcap",
                              live=False, progress=False)  # imports, numba caches
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}, "
          f"{os.cpu_count()} cores")
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    try:
        for rig in a.rig or ["sim", "sim-direct"]:
            res, cap = _run(rig, a.T, a.live, tmp, a.link)
            report(rig, res, cap, a.top)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    print(f"load average {os.getloadavg()[0]:.2f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
