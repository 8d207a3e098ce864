"""The thread that writes a log, so that a realtime tick never encodes a record, compresses,
checksums or waits for the disk.

The tick thread hands over jobs (a block of samples to encode, raw frames, an event, a metadata
record, a flush) in the order a synchronous writer would have run them; the thread runs them in
that order, so the file is byte for byte the one a synchronous writer makes. The queue is
bounded. When it is full, a lossless writer (lockstep runs: nothing waits on the wall clock) waits
for room; otherwise the job is kept in memory behind the queue, in order, and `backlog` says so:
the engine turns that into a `log_backlog` fault, the run goes to its safe state, and `close`
still writes everything. A stall is never the answer.

The thread takes the scheduling of the thread that starts it, one SCHED_FIFO priority step lower
(or the normal scheduler when that one runs at the lowest FIFO priority): a tick loop with a
realtime priority preempts it at once, and other processes on a busy machine do not preempt it
while it holds the interpreter lock the tick loop needs next. Its own work outside the lock
(zstd, crc32, the write itself) runs beside the loop.
"""

from __future__ import annotations

import os
import queue
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

Job = tuple[Callable[..., Any], tuple]
#: queued hand-overs; a 1 kHz run hands over about one per flush (0.5 s): this is seconds of log
#: behind the disk (and the memory they hold) before a realtime run calls it a backlog
MAX_JOBS = 16


def run_jobs(jobs: list[Job]) -> None:
    """Several jobs handed over as one, in their order."""
    for fn, args in jobs:
        fn(*args)


def _one_step_below_starter() -> None:
    """Called in the new thread: it inherited its starter's policy; a FIFO one is lowered by one."""
    if not hasattr(os, "sched_getscheduler"):
        return
    try:
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        prio = os.sched_getparam(0).sched_priority
        if prio > 1:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:  # lowering is always allowed; if not, the thread keeps the starter's priority
        pass


class BackgroundWriter:
    """A bounded job queue and the thread that runs it (module docstring)."""

    def __init__(self, name: str, max_jobs: int = MAX_JOBS, wait_when_full: bool = True):
        self.max_jobs = int(max_jobs)
        self.wait_when_full = bool(wait_when_full)
        self._q: queue.Queue[Job | None] = queue.Queue(maxsize=self.max_jobs)
        self._overflow: deque[Job] = deque()  # jobs behind a full queue, in order
        self.backlog: str | None = None  # set once, when the first job did not fit
        self.error: BaseException | None = None  # the first exception of a job (no job runs after it)
        self.jobs = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run `fn(*args)` on the thread after every job submitted before it."""
        if self.error is not None:
            raise self.error
        job = (fn, args)
        self.jobs += 1
        if self._overflow:
            self._overflow.append(job)
            self._refill()
            return
        try:
            self._q.put_nowait(job)
        except queue.Full:
            if self.wait_when_full:
                self._q.put(job)
                return
            self._overflow.append(job)
            self.backlog = (f"log writer behind: {self.max_jobs} chunks waiting for the disk, the next "
                            "ones kept in memory")

    def _refill(self) -> None:
        ov = self._overflow
        while ov:
            try:
                self._q.put_nowait(ov[0])
            except queue.Full:
                return
            ov.popleft()

    def wait_idle(self) -> None:
        """Every job submitted so far done (waiting as long as that takes); re-raises a job's error."""
        while self._overflow:
            self._q.put(self._overflow.popleft())
        self._q.join()
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Every job written (waiting as long as that takes), the thread ended; re-raises a job's error."""
        while self._overflow:
            self._q.put(self._overflow.popleft())
        self._q.put(None)
        self._thread.join()
        if self.error is not None:
            raise self.error

    def _loop(self) -> None:
        _one_step_below_starter()
        get = self._q.get
        done = self._q.task_done
        while True:
            job = get()
            if job is None:
                done()
                return
            if self.error is None:  # after a failed write a file position is wrong: the rest is dropped
                fn, args = job
                try:
                    fn(*args)
                except BaseException as e:  # noqa: BLE001 - handed to the tick thread at its next submit
                    self.error = e
            done()
