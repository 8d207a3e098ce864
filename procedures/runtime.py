"""Process-level helpers of a run: signals to an abort flag, the progress bar, the realtime
scheduler priority and CPU affinity, the garbage collector kept out of the loop, driver log records
as run events, and the per-tick timing record with its verdict."""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Protocol

import numpy as np

from epsrig.progress import on_terminal


class StopSignals:
    """SIGINT / SIGTERM → a flag checked once per tick (handlers restored on exit)."""

    def __init__(self):
        self.reason: str | None = None
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # second Ctrl-C: give up waiting
        self.reason = signal.Signals(signum).name

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


class Progress:
    """Step name, percent and ETA on stderr (tqdm; off when stderr is not a terminal)."""

    def __init__(self, total_s: float, enabled: bool | None):
        self.bar = None
        if enabled is False or (enabled is None and not on_terminal()):
            return
        import shutil

        from tqdm import tqdm

        wide = shutil.get_terminal_size((0, 0)).columns >= 40
        self.bar = tqdm(total=round(total_s, 3), unit="s", file=sys.stderr, dynamic_ncols=wide,
                        ncols=None if wide else 100,
                        bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s rig "
                                   "[{elapsed}<{remaining}]", leave=False, mininterval=0.2)
        self._shown = 0.0

    def step(self, i: int, n: int, name: str) -> None:
        if self.bar is not None:
            self.bar.set_description_str(f"[{i + 1}/{n}] {name}", refresh=False)

    def update(self, t_plan: float) -> None:
        if self.bar is not None and t_plan - self._shown >= 0.05:
            self.bar.update(round(t_plan - self._shown, 3))
            self._shown = t_plan

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class TickTimes:
    """Wall-clock cost and start lateness of every tick (s), preallocated for the plan's worst case:
    recording a tick is two array stores."""

    def __init__(self, n_max: int):
        self.n_max = int(n_max)
        self.cost = np.zeros(self.n_max)
        self.lateness = np.zeros(self.n_max)

    def stats(self, n_ticks: int, period: float, realtime: bool = True) -> dict:
        """Mean and p99 tick cost (us); for a realtime run also p50, p99 and max lateness (ms;
        relative to the earliest tick, so a constant offset of the start does not count) and the
        overruns: ticks whose work took longer than the tick `period` (s), so that the next tick
        could not start on time. A lockstep run has no deadlines: its lateness would only say how
        far the simulation ran ahead of the wall clock, so it gets none."""
        n = min(n_ticks, self.n_max)
        cost = self.cost[:n]
        out = {"tick_cost_us_mean": float(cost.mean() * 1e6) if n else math.nan,
               "tick_cost_us_p99": float(np.percentile(cost, 99) * 1e6) if n else math.nan}
        if not realtime:
            return out
        lat = self.lateness[:n] - (self.lateness[:n].min() if n else 0.0)
        out.update({
            "lateness_ms_p50": float(np.percentile(lat, 50) * 1e3) if n else math.nan,
            "lateness_ms_p99": float(np.percentile(lat, 99) * 1e3) if n else math.nan,
            "lateness_ms_max": float(lat.max() * 1e3) if n else math.nan,
            "overruns": int(np.count_nonzero(cost > period)),
        })
        return out


def late_ticks(stats: dict, period: float) -> str | None:
    """One line when a realtime run did not keep its tick: p99 or max start lateness beyond one
    tick `period` (s), or ticks whose work took longer than it (overruns); None when it kept time
    (and for a lockstep run, which has no lateness figures). A tick late by a whole period means
    a command reached the devices a cycle late; the devices' own watchdogs (ECU override timeout,
    drive SYNC watchdog) are a few periods, so this is the first sign before they trip."""
    if "lateness_ms_p99" not in stats:
        return None
    p99, mx, over = stats["lateness_ms_p99"], stats["lateness_ms_max"], int(stats.get("overruns", 0))
    per_ms = period * 1e3
    if not (p99 > per_ms or mx > per_ms or over > 0):
        return None
    return (f"realtime ticks late: lateness p99 {p99:.2f} ms, max {mx:.2f} ms, {over} overruns in "
            f"{int(stats.get('ticks', 0))} ticks (tick period {per_ms:g} ms)")


def run_timing(stats: dict, live_batches: int | None, live_dropped: int | None) -> dict:
    """How well a realtime run kept time, as its log's ``run_end`` metadata records it (``timing``)
    and `epsrig info` prints it: tick lateness (ms), overruns, ticks, and the live-view batches
    dropped because the viewer could not keep up (None without a live view)."""
    return {"ticks": int(stats.get("ticks", 0)),
            "lateness_ms": {q: stats.get(f"lateness_ms_{q}", math.nan) for q in ("p50", "p99", "max")},
            "overruns": int(stats.get("overruns", 0)),
            "tick_cost_us": {"mean": stats.get("tick_cost_us_mean", math.nan),
                             "p99": stats.get("tick_cost_us_p99", math.nan)},
            "live_batches": live_batches, "live_dropped": live_dropped}


class RealtimePriority:
    """SCHED_FIFO and CPU affinity for the tick loop of a realtime run (Linux; restored afterwards).

    On a shared or busy machine the default scheduler deschedules the loop for several ms at a time,
    which is what makes realtime ticks late; a FIFO priority keeps the 1 kHz loop on schedule (the
    loop sleeps between ticks, and the kernel's RT throttling bounds it). `cpus` pins the loop to
    those cores (a core the lab keeps free of other work, e.g. with `isolcpus`). Both apply to the
    calling thread and the threads it starts later: the engine starts the log writer's thread
    inside, which lowers itself one FIFO step (epsrig/log/background.py). What the system refuses (no CAP_SYS_NICE, a core that does not
    exist) leaves the setting as it was and is one line in `warnings`."""

    def __init__(self, priority: int, cpus: tuple[int, ...] | list[int] = ()):
        self.priority = int(priority)
        self.cpus = tuple(int(c) for c in cpus)
        self.applied = False
        self.pinned = False
        self.warnings: list[str] = []
        self._old = None
        self._old_cpus: set[int] | None = None

    def __enter__(self):
        if self.priority > 0:
            if not hasattr(os, "sched_setscheduler"):
                self.warnings.append(f"realtime priority {self.priority}: SCHED_FIFO does not exist on "
                                     f"{sys.platform}; the tick loop runs with the default scheduler")
            else:
                try:
                    self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
                    self.applied = True
                except OSError as e:
                    self.warnings.append(f"realtime priority {self.priority}: SCHED_FIFO refused "
                                         f"({e.strerror or e}; needs CAP_SYS_NICE or an rtprio limit); "
                                         "the tick loop runs with the default scheduler")
        if self.cpus:
            if not hasattr(os, "sched_setaffinity"):
                self.warnings.append(f"CPU affinity {list(self.cpus)}: not supported on {sys.platform}")
            else:
                try:
                    self._old_cpus = os.sched_getaffinity(0)
                    os.sched_setaffinity(0, self.cpus)
                    self.pinned = True
                except OSError as e:
                    self.warnings.append(f"CPU affinity {list(self.cpus)}: refused ({e.strerror or e}; "
                                         f"this machine has cores {sorted(os.sched_getaffinity(0))}); "
                                         "the tick loop runs on any core")
        return self

    def __exit__(self, *exc):
        if self.applied and self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            except OSError:
                pass
        if self.pinned and self._old_cpus is not None:
            try:
                os.sched_setaffinity(0, self._old_cpus)
            except OSError:
                pass
        return False


class LoopCollector:
    """No full garbage collection inside a run's tick loop.

    On entry everything allocated so far (imports, configs, drivers, compiled kernels) is collected
    once and frozen out of the collector's view, and the automatic collector is switched off: a
    collection of the older generations walks every tracked object and takes milliseconds, a whole
    tick and more. The loop's garbage is freed by reference counting (its records are bytes and
    floats, which are not even tracked); only reference cycles wait, and `__exit__` collects them
    between procedures, where a pause costs nothing."""

    def __enter__(self):
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        return self

    def __exit__(self, *exc):
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        gc.collect()
        return False


class RigMessageSink(Protocol):
    def rig_message(self, message: str, level: str, logger: str) -> None: ...


class _RigLogToEvents(logging.Handler):
    """Driver log records (logger "rig", WARNING and up) become `rig_log` events of the run."""

    def __init__(self, target: Callable[[], RigMessageSink | None]):
        super().__init__(logging.WARNING)
        self._target = target

    def emit(self, record: logging.LogRecord) -> None:
        sink = self._target()
        if sink is None:
            return
        try:
            sink.rig_message(record.getMessage(), record.levelname, record.name)
        except Exception:  # noqa: BLE001 - logging must never break the run
            pass


@contextmanager
def rig_log_as_events(target: Callable[[], RigMessageSink | None]) -> Iterator[None]:
    """While inside: warnings of the "rig" logger go to `target().rig_message` (the run's log)
    instead of stderr, so stderr keeps the one-line exit reason."""
    handler = _RigLogToEvents(target)
    rig_logger = logging.getLogger("rig")
    old_propagate = rig_logger.propagate
    rig_logger.addHandler(handler)
    rig_logger.propagate = False
    try:
        yield
    finally:
        rig_logger.removeHandler(handler)
        rig_logger.propagate = old_propagate
