"""What the engine needs of its collaborators: a rig, its clock, a log sink, a live view and an
online estimator, as `typing.Protocol`s.

The engine relies on these methods only; `rig.rig.Rig`, `rig.clock.VirtualClock` /
`MonotonicClock`, `epsrig.log.LogWriter`, `procedures.live.LiveView` and
`estimator.effects.EffectEstimator` implement them, and so do the test doubles of
`procedures.testing` (`FakeRig`, `MemoryLog`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

from rig.command import Command, Reading

#: a raw CAN frame of `Rig.drain_raw`: (bus, t, arbitration_id, is_extended, data, is_rx)
CanFrame = tuple[str, float, int, bool, bytes, bool]
#: a raw serial chunk of `Rig.drain_raw`: (device, t, data)
SerialChunk = tuple[str, float, bytes]


class Clock(Protocol):
    """Counts ticks at `fs`; a realtime clock sleeps to each deadline and measures its lateness."""

    fs: float
    realtime: bool

    def now(self) -> float: ...

    def reanchor(self) -> None:
        """Count the deadlines of the next ticks from now (a realtime clock that fell behind during
        start-up does not spend the run catching up)."""

    def lateness_p99(self) -> float:
        """s, 99th percentile of the tick start lateness so far (0 for a lockstep clock)."""


class EngineRig(Protocol):
    """The rig as the engine drives it (one tick: read, send, advance)."""

    clock: Clock

    def start(self) -> None: ...

    def read(self) -> Reading: ...

    def send(self, cmd: Command) -> None: ...

    def advance(self) -> None: ...

    def safe_state(self, timeout: float = ...) -> float:
        """Latch the safe state; `timeout=0` returns at once (the caller ticks until `Reading.safe`)."""

    def drain_raw(self) -> tuple[list[CanFrame], list[SerialChunk]]: ...

    def close(self) -> None:
        """Release buses and ports (the session's, after the run and its safe state)."""


class LogSink(Protocol):
    """Where a run is recorded (an MCAP log)."""

    @property
    def closed(self) -> bool: ...

    @property
    def backlog(self) -> str | None:
        """Why the log's writer thread fell behind the run (a `log_backlog` fault), or None."""

    def start_thread(self, wait_when_full: bool = True) -> None:
        """Write the log from a thread of its own from now on (a full queue waits, or sets `backlog`)."""

    def add_signals(self, topic: str, names: Sequence[str], units: Mapping[str, str] | None = None) -> None: ...

    def add_metadata(self, metadata: Mapping[str, Any], name: str = "run") -> None: ...

    def write(self, topic: str, t: float, values: Sequence[float]) -> None: ...

    def write_can_batch(self, frames: Iterable[CanFrame]) -> None: ...

    def write_serial_batch(self, chunks: Iterable[SerialChunk]) -> None: ...

    def write_event(self, t: float, kind: str, detail: str = "", **params: Any) -> None: ...


class LiveSink(Protocol):
    """The live view: one row of plotted values per tick, text markers for events."""

    def add(self, t: float, values: Sequence[float]) -> None: ...

    def event(self, t: float, kind: str, detail: str = "") -> None: ...


class OnlineEstimator(Protocol):
    """The online rack-force / friction estimator: one step per tick -> (F_r_hat, T_f_hat), from the
    tick's Reading (every signal the model's effects use reaches them)."""

    def step_tick(self, rd: Reading) -> tuple[float, float]: ...
