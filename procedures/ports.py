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

from epsrig.log.tick_rows import RowLayout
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

    def write_rows(self, layout: RowLayout, rows: bytes | bytearray | memoryview, n: int) -> None:
        """`n` tick rows of `layout` (epsrig.log.tick_rows), the samples of its channels; the buffer
        is the sink's from then on."""

    def write_can_batch(self, frames: Iterable[CanFrame]) -> None: ...

    def write_serial_batch(self, chunks: Iterable[SerialChunk]) -> None: ...

    def write_event(self, t: float, kind: str, detail: str = "", **params: Any) -> None: ...


class LiveSink(Protocol):
    """The live view: the tick rows in batches, text markers for events."""

    def start(self, layout: RowLayout, select: int) -> None:
        """The rows `add_rows` gets are of `layout`; those whose mask has a bit of `select` are
        plotted (by column name: a plotted signal the layout lacks is NaN)."""

    def add_rows(self, rows: bytes | bytearray | memoryview, n: int) -> None:
        """`n` rows, copied before it returns (the caller's buffer goes on to the log)."""

    def event(self, t: float, kind: str, detail: str = "") -> None: ...


class OnlineEstimator(Protocol):
    """The online rack-force / friction estimator: one step per tick -> (F_r_hat, T_f_hat), from the
    tick's Reading (every signal the model's effects use reaches them)."""

    def step_tick(self, rd: Reading) -> tuple[float, float]: ...
