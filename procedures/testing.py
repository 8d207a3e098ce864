"""Test doubles of the engine's collaborators: a procedure's plan runs through the real engine and
safety layer without a simulated rig, in a few milliseconds per simulated second.

* `FakeRig` is an `EngineRig` with a lockstep clock of its own. What it reads is a plain function of
  the last command sent and the rig time (`follow` by default: an ideal rig that obeys its
  command); it records every command sent (`sent`), injects faults at a rig time (a driver's fault
  message, the e-stop, a stream that falls silent) and reaches its safe state one tick after it is
  asked to.
* `MemoryLog` is a `LogSink` that keeps what the engine writes: signal rows per topic, events,
  metadata, raw CAN frames and serial chunks.

    from procedures.engine import Engine
    from procedures.testing import FakeRig, MemoryLog
    from rig.backends import load_rig

    cfg = load_rig("sim")                          # the limits and watchdogs a run has
    rig, log = FakeRig(fs=cfg.fs), MemoryLog()
    rig.stale_at(0.5, "loadcell")                  # the load cell falls silent at t = 0.5 s
    res = Engine(proc, params, rig, fs=cfg.fs, limits=cfg.limits, watchdog=cfg.watchdogs.streams(),
                 mech=mech, writer=log, progress=False).run()
    res.status, rig.sent, log.events, log.columns("/signals")["F_r"]

The real rig's physics, protocols and timing are the simulated rig's to test (`tests/conftest.py`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log.tick_rows import RowLayout
from estimator.params import Mechanics
from rig.cia402_states import OE
from rig.clock import VirtualClock
from rig.command import LM_FORCE, ROBOT_VELOCITY, STREAMS, Command, Reading
from rig.ecu import RigFault

from .ports import CanFrame, SerialChunk

#: the drives of `Reading.drive_state` and `Reading.heartbeat_age`
DRIVES = ("linear_motor", "steering_robot")
#: a Reading from the last command and the rig time (s)
Respond = Callable[[Command, float], Reading]

_MECH = Mechanics()


def follow(cmd: Command, t: float, mech: Mechanics = _MECH) -> Reading:
    """An ideal rig that obeys `cmd`: the load cell reads the linear motor's force as the safety
    layer's force-tracking check expects it (F_r = -F_lm in force mode), the wheel turns at the
    robot's speed command and the rotor with it (omega_rot = omega_sw i_APA / i_pi), the EPS motor
    gives the override torque. A function of the command alone has no travel to integrate: the rack
    stays at the centre. Every stream is fresh, both drives are in OPERATION ENABLED, no fault."""
    F_lm = cmd.F_lm if cmd.lm_mode == LM_FORCE else 0.0
    omega_sw = cmd.omega_sw if cmd.robot_mode == ROBOT_VELOCITY else 0.0
    override = bool(cmd.override_enable)
    return Reading(t=t, T_sen=0.0, T_em=cmd.T_override if override else 0.0,
                   omega_rot=omega_sw * mech.i_APA / mech.i_pi, phi_rot=0.0, temp=25.0, F_r=-F_lm, x_r=0.0,
                   delta_sw=0.0, omega_sw=omega_sw, age=dict.fromkeys((*STREAMS, "ecu_status"), 0.0),
                   override_active=override, ecu_fault_bits=0, drive_state=dict.fromkeys(DRIVES, OE),
                   estop=False, faults=[], heartbeat_age=dict.fromkeys(DRIVES, 0.0),
                   override_state=1 if override else 0, F_lm_actual=F_lm)


class FakeRig:
    """An `EngineRig` whose readings are `respond(last command, rig time)`, with injected faults on
    top. Rig time is `clock.now()` (0 at construction, one `1/fs` per `advance`).

    `sent` holds a copy of every command sent, in order. Once the safe state is latched
    (`safe_state`, or `close` of a started rig), later commands are recorded but not obeyed: the
    rig reads `respond(Command(), t)` (override released, linear motor off, wheel free), and from
    the next tick on `Reading.safe` is True."""

    def __init__(self, respond: Respond = follow, *, fs: float = 1000.0):
        self.clock = VirtualClock(fs)
        self.respond = respond
        self.sent: list[Command] = []
        self.started = False
        self.closed = False
        self.t_latch = math.nan  # s, rig time the safe state was latched
        self._cmd = Command()
        self._faults: list[RigFault] = []  # injected, not read yet
        self._t_estop = math.inf
        self._t_stale: dict[str, float] = {}

    # ---- what a test injects -------------------------------------------------------------------
    def fault_at(self, t: float, kind: str, detail: str, source: str = "linear_motor") -> None:
        """A driver's fault message (`Reading.faults`, as `rig.ecu.RigFault`) in the first reading at
        or after rig time `t` (s)."""
        self._faults.append(RigFault(t, source, kind, detail))

    def estop_at(self, t: float) -> None:
        """The e-stop chain opens at rig time `t` (s) and stays open."""
        self._t_estop = min(self._t_estop, t)

    def stale_at(self, t: float, stream: str) -> None:
        """`stream` (one of `rig.command.STREAMS`) delivers nothing from rig time `t` (s) on: its age
        grows from 0 at `t`."""
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r} (streams: {', '.join(STREAMS)})")
        self._t_stale[stream] = t

    @property
    def latched(self) -> bool:
        return not math.isnan(self.t_latch)

    # ---- the EngineRig port --------------------------------------------------------------------
    def start(self) -> None:
        self.started = True

    def read(self) -> Reading:
        t = self.clock.now()
        rd = self.respond(Command() if self.latched else self._cmd, t)
        due = t + 0.5 / self.clock.fs  # at or after an injection time, to within half a tick
        new = [f for f in self._faults if f.t <= due] if self._faults else []
        if new:
            self._faults = [f for f in self._faults if f.t > due]
            rd.faults = [*rd.faults, *new]
        if self._t_estop <= due:
            rd.estop = True
        stale = {s: max(t - t0, 0.0) for s, t0 in self._t_stale.items() if t0 <= due}
        if stale:
            rd.age = {**rd.age, **stale}
        rd.safe = self.latched and t > self.t_latch + 0.5 / self.clock.fs
        return rd

    def send(self, cmd: Command) -> None:
        self.sent.append(copy.copy(cmd))
        if not self.latched:
            self._cmd = self.sent[-1]

    def advance(self) -> None:
        self.clock.tick()

    def safe_state(self, timeout: float = 0.05) -> float:
        """Latch the safe state; it is confirmed one tick later, which a `timeout` > 0 waits for.
        Returns the rig time (s)."""
        if not self.latched:
            self.t_latch = self.clock.now()
            if timeout > 0:
                self.advance()
        return self.clock.now()

    def drain_raw(self) -> tuple[list[CanFrame], list[SerialChunk]]:
        """No buses and no serial line: no raw traffic."""
        return [], []

    def close(self) -> None:
        """The safe state of a started rig that has not latched it, as the real rig's close."""
        if self.started and not self.latched:
            self.safe_state(timeout=0.0)
        self.closed = True


class MemoryLog:
    """A `LogSink` in memory. `rows[topic]` holds one tuple per sample (t first, then the values in
    the order of `names[topic]`); `events` the events as `epsrig.log.LogReader.events` gives them
    (dicts with t, kind, detail, params); `metadata[name]` what `add_metadata` and `close` added
    (the constructor's `metadata` under "run", as `LogWriter`'s); `can` and `serial` the raw
    traffic. Rows of a topic that `add_signals` did not make are an error as in the MCAP log."""

    def __init__(self, metadata: Mapping[str, Any] | None = None):
        self.names: dict[str, list[str]] = {}
        self.units: dict[str, dict[str, str]] = {}
        self.rows: dict[str, list[tuple[float, ...]]] = {}
        self.events: list[dict] = []
        self.metadata: dict[str, dict] = {"run": dict(metadata or {})}
        self.can: list[CanFrame] = []
        self.serial: list[SerialChunk] = []
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def backlog(self) -> str | None:
        """Memory never falls behind the run."""
        return None

    @property
    def exit_reason(self) -> str | None:
        """The exit reason `close` was given (None while open)."""
        return self.metadata.get("run_end", {}).get("exit_reason")

    def start_thread(self, wait_when_full: bool = True) -> None:
        """Nothing to hand to a thread: appending to a list does not hold up a tick."""

    def add_signals(self, topic: str, names: Sequence[str], units: Mapping[str, str] | None = None) -> None:
        self.names[topic] = [str(n) for n in names]
        self.units[topic] = dict(units or {})
        self.rows[topic] = []

    def add_metadata(self, metadata: Mapping[str, Any], name: str = "run") -> None:
        self.metadata.setdefault(name, {}).update(metadata)

    def write_rows(self, layout: RowLayout, rows: bytes | bytearray | memoryview, n: int) -> None:
        """Each row into the topics of its mask, as the tuples of its channels' columns."""
        idx = {}
        for topic in layout.channels:
            names = self.names.get(topic)
            if names is None:
                raise EpsrigError(f"memory log: no signal channel {topic} (call add_signals first)")
            idx[topic] = (layout.bit(topic), layout.indices(names).tolist())
        for k in range(n):
            row = layout.row.unpack_from(rows, k * layout.row.size)
            mask = int(row[-1])
            for topic, (bit, cols) in idx.items():
                if mask & bit:
                    self.rows[topic].append(tuple(row[i] for i in cols))

    def write_can_batch(self, frames: Iterable[CanFrame]) -> None:
        self.can.extend(frames)

    def write_serial_batch(self, chunks: Iterable[SerialChunk]) -> None:
        self.serial.extend((device, float(t), bytes(data)) for device, t, data in chunks)

    def write_event(self, t: float, kind: str, detail: str = "", **params: Any) -> None:
        self.events.append({"t": float(t), "kind": str(kind), "detail": str(detail), "params": params})

    def close(self, exit_reason: str = "completed", metadata: Mapping[str, Any] | None = None) -> None:
        """The `run_end` metadata: the exit reason and `metadata` (a realtime run's timing)."""
        if self._closed:
            return
        self.add_metadata({**(metadata or {}), "exit_reason": str(exit_reason)}, name="run_end")
        self._closed = True

    def columns(self, topic: str) -> dict[str, np.ndarray]:
        """The rows of `topic` as one array per signal, "t" first (as `LogReader.signals`)."""
        names = ["t", *self.names[topic]]
        data = np.array(self.rows[topic], dtype=float).reshape(-1, len(names))
        return {n: data[:, i] for i, n in enumerate(names)}
