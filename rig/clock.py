"""Rig clocks: one abstraction for lockstep simulation and for real hardware.

Both clocks count engine ticks at a fixed rate ``fs`` (1 kHz by default) and report rig time
``now()`` in seconds since the start of the run.

* :class:`VirtualClock` - lockstep: ``tick()`` advances rig time by exactly ``1/fs`` without
  sleeping.  Rig time is ``ticks / fs`` (an integer tick count, so no float drift), so a run is
  deterministic and runs as fast as the code allows.
* :class:`MonotonicClock` - real hardware and ``--realtime`` simulation: ``tick()`` sleeps until
  the next tick deadline on ``time.monotonic()`` (absolute deadlines, so lateness does not
  accumulate) and records how late each tick started (``lateness`` statistics).
"""

from __future__ import annotations

import time


class VirtualClock:
    """Deterministic lockstep clock: rig time = ticks / fs, advanced only by ``tick()``."""

    realtime = False

    def __init__(self, fs: float = 1000.0):
        if fs <= 0:
            raise ValueError("fs must be > 0")
        self.fs = float(fs)
        self.dt = 1.0 / self.fs
        self.ticks = 0

    def now(self) -> float:
        return self.ticks / self.fs

    def tick(self) -> float:
        """Advance one tick; returns the new rig time."""
        self.ticks += 1
        return self.ticks / self.fs

    def reset(self) -> None:
        self.ticks = 0

    def sleep(self, seconds: float) -> None:
        """Virtual sleep: advances whole ticks (only while nothing else steps a world)."""
        self.ticks += max(1, round(seconds * self.fs))

    def reanchor(self) -> None:
        """Nothing to do: lockstep ticks have no deadlines."""

    def lateness_p99(self) -> float:
        return 0.0


class MonotonicClock:
    """Wall-clock pacing for hardware: ``tick()`` sleeps until the next absolute deadline.

    ``now()`` is the *nominal* tick time ``ticks / fs`` so that logged time stamps are on a regular
    grid; ``wall()`` is the real elapsed time.  ``lateness`` keeps the start lateness of every tick
    (seconds, >= 0): the wake-up lateness of the sleep itself.
    """

    realtime = True

    def __init__(self, fs: float = 1000.0, spin: float = 0.0002, keep_lateness: bool = True):
        if fs <= 0:
            raise ValueError("fs must be > 0")
        self.fs = float(fs)
        self.dt = 1.0 / self.fs
        self.ticks = 0
        self.spin = spin  # busy-wait the last `spin` seconds for a precise deadline
        self.keep_lateness = keep_lateness
        self.lateness: list[float] = []
        self._t0 = time.monotonic()

    def reset(self) -> None:
        self.ticks = 0
        self.lateness.clear()
        self._t0 = time.monotonic()

    def reanchor(self) -> None:
        """Deadlines of the next ticks count from now (the tick count is kept): a start-up that took
        longer than its ticks (SDO configuration, tare) does not make the first ticks of the run
        catch up its backlog. The lateness statistics start over."""
        self._t0 = time.monotonic() - self.ticks / self.fs
        self.lateness.clear()

    def now(self) -> float:
        return self.ticks / self.fs

    def wall(self) -> float:
        return time.monotonic() - self._t0

    def tick(self) -> float:
        self.ticks += 1
        deadline = self._t0 + self.ticks / self.fs
        remaining = deadline - time.monotonic()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
        if self.keep_lateness:
            self.lateness.append(now - deadline)
        return self.ticks / self.fs

    def sleep(self, seconds: float) -> None:
        """Real sleep; rig time follows the wall clock in whole ticks."""
        time.sleep(seconds)
        self.ticks = max(self.ticks, int(self.wall() * self.fs))

    def lateness_p99(self) -> float:
        if not self.lateness:
            return 0.0
        s = sorted(self.lateness)
        return s[min(len(s) - 1, int(0.99 * len(s)))]
