"""The procedure engine: the tick loop, abort and the safe state of one run on an open rig.

Per tick (rig time advances only through `rig.advance()`):

    rd = rig.read()                       sensors
    F_r_hat, T_f_hat = est.step_tick(rd)  online estimator (every signal its effects use), on /estimator
    step.law(tick)                        the procedure's control law fills a Demand
    cmd = safety.filter(rd, demand)       limits, slew rates, watchdogs, e-stop (procedures/safety.py)
    rig.send(cmd)                         the only call that reaches an actuator
    rows.add(...)                         one tick row: /signals, /estimator, /commands, /status
                                          for the log and the live view (every RAW_TICKS ticks the
                                          raw CAN and serial traffic since the last block)
    rig.advance()

The tick row is packed into a preallocated batch (procedures/tick_rows.py) that goes to the live
view and the log every 0.1 s; the log's records are encoded, chunked and written by its own thread,
the live view's rerun work is its own process's.

A fault (input limit, stale stream, drive fault, e-stop, a CAN interface or serial port that failed,
an exception in a driver or a law) or an abort (Ctrl-C = SIGINT, SIGTERM) ends the plan in the tick
it is seen: `fault` and `abort` events, the rig's safe-state sequence (`rig.safe_state()`), a
`safe_state` event with the rig time it was reached (the exit reason says it, `safe_state_note`),
then a short tail of logged ticks while the safe command is held (the LM force ramps down). What the
engine needs of the rig, the clock, the log and the live view is in `procedures/ports.py`; opening
them and closing the log is the session's (`procedures/session.py`).
"""

from __future__ import annotations

import copy
import logging
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from epsrig.errors import EpsrigError, Interrupted, RigFault, TimingError
from epsrig.signals import signal_row
from estimator.params import Mechanics
from rig.command import Reading
from rig.config import Limits

from .base import Procedure, ProcedureFault, ProcedureParams, Step, Tick
from .ports import EngineRig, LiveSink, LogSink, OnlineEstimator
from .runtime import LoopCollector, Progress, StopSignals, TickTimes
from .safety import Demand, Fault, SafetyLayer
from .tick_rows import DEMANDED, NO_COMMAND, NO_STATUS, SENT, TickRows, open_channels, status_row, tick_layout

#: ticks of raw CAN frames and serial chunks drained from the rig and handed to the log at a time
#: (the frames carry their own times): one call and one log job per block instead of per tick (the
#: log's thread keeps them and encodes a flush's worth at once)
RAW_TICKS = 32
SAFE_TAIL_S = 0.2  # s of rig time logged after the safe state is reached
SAFE_TIMEOUT_S = 0.1  # s the engine waits for the rig to confirm the safe state
WATCHDOG_GRACE_S = 0.5  # s after the first reading: streams not heard from by then are stale
REALTIME_SWITCH_S = 2e-4  # s, the interpreter's thread switch interval in a realtime loop (a fifth of a tick)


class RunStatus(Enum):
    """How a run ended; which process exit code that is, is the command line's business."""

    COMPLETED = "completed"  # the plan ran to its end
    FAULT = "fault"  # a fault ended it (input limit, stale stream, drive fault, e-stop, ...): safe state
    INTERRUPTED = "interrupted"  # SIGINT or SIGTERM aborted it (`RunResult.signal`): safe state
    LATE = "late"  # the plan ran to its end, but its realtime ticks were late and strict timing was asked
    # the two the log is closed with when the session raises instead of returning a result:
    ERROR = "error"  # it could not start or go on: a user-facing error (bad input, a rig that does not open)
    INTERNAL_ERROR = "internal error"  # an exception outside the tick loop: a bug


@dataclass
class RunResult:
    """What a run ended with: its `status` and `reason`, the one-line exit reason."""

    path: Path | None
    status: RunStatus
    reason: str
    fault: Fault | None = None
    t_fault: float = math.nan  # rig time the fault was detected
    t_safe: float = math.nan  # rig time the safe state was reached
    results: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # one line each: what the user should know
    #: a realtime run did not keep its tick: the timing verdict, one line (not repeated in `warnings`)
    late: str | None = None
    signal: str = ""  # INTERRUPTED: the signal's name, "SIGINT" or "SIGTERM"

    @property
    def completed(self) -> bool:
        """The plan ran to its end (and kept its timing, when strict timing was asked)."""
        return self.status is RunStatus.COMPLETED

    def warning_lines(self) -> list[str]:
        """The warnings to show beside the outcome: `warnings`, then the timing verdict unless it is
        the outcome itself (`RunStatus.LATE`: the error line says it)."""
        return self.warnings + ([self.late] if self.late and self.status is not RunStatus.LATE else [])

    def error(self, what: str) -> EpsrigError | None:
        """The error of a run that did not complete, for a caller that needed it to: ``WHAT: reason
        (log: PATH)``, of the kind of its status (None when it completed)."""
        tail = f" (log: {self.path})"
        if self.completed:
            return None
        if self.status is RunStatus.FAULT:
            return RigFault(f"{what}: {self.reason}{tail}")
        if self.status is RunStatus.INTERRUPTED:
            return Interrupted(f"{what}: {self.reason}{tail}", self.signal)
        if self.status is RunStatus.LATE:
            return TimingError(f"{what}: --strict-timing: {self.late}{tail}")
        return EpsrigError(f"{what}: {self.reason}{tail}")

    def to_json(self) -> dict:
        """The run as `epsrig run --json` prints it (beside the exit code, which the CLI adds)."""
        return {"path": str(self.path), "exit_reason": self.reason, "t_fault": self.t_fault, "t_safe": self.t_safe,
                "results": self.results, "stats": {k: v for k, v in self.stats.items() if k != "exception"},
                "warnings": self.warnings + ([self.late] if self.late else [])}


def safe_state_note(t_end: float, t_safe: float) -> str:
    """What the exit reason says of the safe state after a fault or abort detected at `t_end` (rig
    time, s): when it was reached, or that the rig did not confirm it."""
    if math.isnan(t_safe):
        return "; the safe state was not confirmed (the log's safe_state_failed event says why)"
    return f"; safe state reached {(t_safe - t_end) * 1e3:.0f} ms later (t = {t_safe:.3f} s)"


def plan_duration(steps: list[Step], worst: bool = False) -> float:
    """Seconds of rig time of a plan: typical (steps that end on a condition count with their
    `expected` duration), or the maximum with `worst`."""
    return float(sum(s.duration if worst or s.expected is None else s.expected for s in steps))


def describe_plan(steps: list[Step]) -> list[dict]:
    out, t = [], 0.0
    for i, s in enumerate(steps):
        d = s.duration if s.expected is None else s.expected
        out.append({"index": i, "name": s.name, "phase": s.phase, "t_start": round(t, 6),
                    "duration": d, "max_duration": s.duration, "ends_on_condition": s.until is not None,
                    "params": s.params})
        t += d
    return out


@dataclass
class _RunState:
    """What one `Engine.run` carries between its steps: how it ended so far and its time base."""

    tick: Tick
    times: TickTimes
    progress: Progress
    stopper: StopSignals
    demand: Demand = field(default_factory=Demand)
    fault: Fault | None = None
    stop_reason: str | None = None
    err: BaseException | None = None
    t: float = math.nan  # rig time of the latest tick
    t_first: float = math.nan  # rig time of the first reading of the run
    wall0: float = field(default_factory=time.perf_counter)
    k_tick: int = 0
    si: int = -1

    @property
    def ended(self) -> bool:
        return self.fault is not None or self.stop_reason is not None


class Engine:
    """Runs one procedure plan on an open rig. Construct, then `run()` once.

    `limits` are the rig config's `[limits]`, `watchdog` the max age (s) of each input stream
    (`RigConfig.watchdogs.streams()`)."""

    def __init__(self, proc: Procedure, params: ProcedureParams, rig: EngineRig, *, fs: float,
                 limits: Limits, watchdog: Mapping[str, float], mech: Mechanics, estimator: OnlineEstimator | None = None,
                 writer: LogSink | None = None, live: LiveSink | None = None, progress: bool | None = None,
                 eps_params: Any = None):
        self.proc, self.p, self.rig = proc, params, rig
        self.fs, self.dt = float(fs), 1.0 / float(fs)
        self.mech = mech
        self.safety = SafetyLayer(limits, watchdog, self.dt)
        self.est, self.w, self.live = estimator, writer, live
        self.steps = proc.plan(params, mech)
        self.progress_enabled = progress
        self.shared: dict = {"params": params, "eps": eps_params}
        self.t_now = 0.0  # rig time of the current tick (for events from outside the loop)
        self.stats: dict = {}
        self._raw_left = RAW_TICKS  # logged ticks until the raw traffic is drained
        self.rows: TickRows | None = None  # with a log or a live view (_setup_rows)
        self._mask_read = self._mask_tail = 0  # tick-row masks: a fault's tick, the safe-state tail

    # ---- logging helpers -------------------------------------------------------------------------
    def event(self, t: float, kind: str, detail: str = "", **params: Any) -> None:
        if self.w is not None:
            self.w.write_event(t, kind, detail, **params)
        if self.live is not None:
            self.live.event(t, kind, detail)

    def rig_message(self, message: str, level: str, logger: str) -> None:
        """A driver's log record as a `rig_log` event at the current tick (while the log is open)."""
        if self.w is None or self.w.closed:
            return
        self.event(self.t_now, "rig_log", message, level=level, logger=logger)

    def _setup_rows(self) -> None:
        """The log's channels and the tick rows that carry them (and the live view's signals);
        with neither a log nor a live view no row is packed."""
        w, est = self.w, self.est is not None
        if w is not None:
            open_channels(w, est)
        if w is None and self.live is None:
            return
        layout = tick_layout(est)
        self.rows = TickRows(layout, self.fs, w, self.live)
        self._mask_read = layout.bit("/signals") | (layout.bit("/estimator") if est else 0)
        self._mask_tail = self._mask_read | layout.bit("/status")
        if self.live is not None:
            self.live.start(layout, layout.bit("/commands"))  # the ticks that sent a command

    def _drain_raw(self) -> None:
        """Raw CAN frames (bus, t, id, is_extended, data, is_rx) and serial chunks (device, t, data)
        into /can/<bus> and /serial/<device>: every RAW_TICKS logged ticks (`_raw_left` counts them
        down) and at the end of the run."""
        self._raw_left = RAW_TICKS
        frames, chunks = self.rig.drain_raw()
        w = self.w
        if w is None:
            return
        if frames:
            w.write_can_batch(frames)
        if chunks:
            w.write_serial_batch(chunks)

    def _arm_watchdogs(self, rd: Reading, t_run: float) -> None:
        """Streams that have not delivered yet are not stale: the watchdogs are armed after the
        first complete reading or after a grace period."""
        ages = rd.age
        if all(math.isfinite(ages.get(s, math.inf)) for s in self.safety.watchdog) or (
                t_run > WATCHDOG_GRACE_S):
            self.safety.armed_watchdogs = True

    # ---- the loop --------------------------------------------------------------------------------
    def run(self) -> RunResult:
        self._setup_rows()
        n_max = int(round(plan_duration(self.steps, worst=True) * self.fs)) + 16
        with StopSignals() as stopper, LoopCollector():
            st = _RunState(Tick(mech=self.mech, dt=self.dt, shared=self.shared), TickTimes(n_max),
                           Progress(plan_duration(self.steps), self.progress_enabled), stopper)
            st.tick.cmd = st.demand
            switch = sys.getswitchinterval()
            try:
                self._start(st)
                for si, step in enumerate(self.steps):
                    st.si = si
                    st.progress.step(si, len(self.steps), step.name)
                    self._run_step(st, si, step)
                    if step.on_end is not None and not st.ended:
                        rec = step.on_end(st.tick)
                        if rec:
                            self.event(st.t, "step_end", step.name, **rec)
                    if st.ended:
                        break
            except KeyboardInterrupt:
                st.stop_reason = "SIGINT"
            except ProcedureFault as e:  # the procedure's own loop failed: its message names the fix
                st.err = e
                st.fault = Fault(st.t if math.isfinite(st.t) else 0.0, "procedure", str(e))
            except EpsrigError as e:
                st.err = e
                st.fault = Fault(st.t if math.isfinite(st.t) else 0.0, "rig_error", str(e))
            except Exception as e:  # noqa: BLE001 - a driver or law bug must still reach the safe state
                st.err = e
                st.fault = Fault(st.t if math.isfinite(st.t) else 0.0, "exception", f"{type(e).__name__}: {e}")
            finally:
                st.progress.close()
            try:
                result = self._finish(st.fault, st.stop_reason, st.t, st.si, st.err)
            finally:
                if self.rows is not None:  # the last ticks, before the log and the live view close
                    self.rows.hand_over()
                if self.w is not None:
                    self._drain_raw()  # the last ticks' raw traffic
            sys.setswitchinterval(switch)
        self._record_stats(st)
        result.stats = self.stats
        return result

    def _start(self, st: _RunState) -> None:
        clk = self.rig.clock
        if self.w is not None:
            # chunks compressed and written off the tick thread; started here, so that the thread
            # takes the loop's scheduling one step lower (epsrig/log/background.py). A realtime
            # writer that falls behind is a fault, a lockstep one is waited for.
            self.w.start_thread(wait_when_full=not clk.realtime)
        self.rig.start()
        rd = self.rig.read()
        self._warm_up(rd)
        if clk.realtime:
            # a thread that wants the GIL waits for the holder's switch interval (5 ms by default):
            # with the log writer's thread beside the loop, that would be a late tick
            sys.setswitchinterval(REALTIME_SWITCH_S)
            clk.reanchor()
        st.wall0 = time.perf_counter()
        st.t_first = float(rd.t)
        self.safety.armed_watchdogs = False

    def _warm_up(self, rd: Reading) -> None:
        """What the first tick would compile or load, done before the clock starts: the estimator's
        compiled kernels are loaded (numba's cache) by one step of a copy of it, whose state is then
        dropped, so the run's estimate is the one without the warm-up."""
        if self.est is not None:
            copy.deepcopy(self.est).step_tick(rd)

    def _run_step(self, st: _RunState, si: int, step: Step) -> None:
        """The ticks of one step, until its duration, its end condition, a fault or an abort."""
        rig, safety, tick, demand, stopper = self.rig, self.safety, st.tick, st.demand, st.stopper
        w, est, rows = self.w, self.est, self.rows
        est_step = est.step_tick if est is not None else None
        add_row = rows.add if rows is not None else None
        mask_tick, mask_read = rows.layout.every_channel if rows is not None else 0, self._mask_read
        times, n_max, t_first, wall0 = st.times, st.times.n_max, st.t_first, st.wall0
        pc = time.perf_counter
        n_ticks = max(1, int(round(step.duration * self.fs)))
        tick.state = {}
        t_step0 = math.nan
        k = 0
        while k < n_ticks:
            c0 = pc()
            rd = rig.read()
            t = float(rd.t)
            st.t = self.t_now = t
            if k == 0:
                t_step0 = t
                self.event(t, "step", step.name, phase=step.phase, index=si, duration=step.duration,
                           **step.params)
            if not safety.armed_watchdogs:
                self._arm_watchdogs(rd, t - t_first)
            tick.t, tick.t_step, tick.rd = t, t - t_step0, rd
            if est_step is not None:
                tick.F_r_hat, tick.T_f_hat = est_step(rd)
            F_hat, T_hat = tick.F_r_hat, tick.T_f_hat
            sig = signal_row(rd) if add_row is not None else ()
            sent = False
            try:
                step.law(tick)
                done = step.until is not None and bool(step.until(tick))
                if stopper.reason is not None:
                    st.stop_reason = stopper.reason
                    return
                cmd = safety.filter(rd, demand)
                if safety.fault is not None:
                    st.fault = safety.fault
                    return
                if w is not None and w.backlog is not None:
                    st.fault = Fault(t, "log_backlog", w.backlog)
                    return
                rig.send(cmd)
                sent = True
            finally:
                if not sent and add_row is not None:  # every reading is logged, the one showing a fault too
                    add_row((t, *sig, F_hat, T_hat, *NO_COMMAND, *NO_STATUS, mask_read))
            if add_row is not None:  # (bools and ints are logged as the float64 they convert to)
                add_row((t, *sig, F_hat, T_hat, *SENT(cmd), *DEMANDED(demand), *status_row(rd, si), mask_tick))
            if w is not None:
                self._raw_left -= 1
                if self._raw_left <= 0:
                    self._drain_raw()
                if safety.new_clamps:
                    self._limit_events(t)
            if st.k_tick < n_max:
                times.cost[st.k_tick] = pc() - c0
                times.lateness[st.k_tick] = c0 - wall0 - (t - t_first)
            st.k_tick += 1
            rig.advance()
            st.progress.update(t - t_first)
            k += 1
            if done:
                break

    def _limit_events(self, t: float) -> None:
        """`limit` events for the channels clamped for the first time in this tick."""
        for ch in self.safety.new_clamps:
            self.event(t, "limit", f"{ch} clamped to its limit", channel=ch)

    def _record_stats(self, st: _RunState) -> None:
        t = st.t
        self.stats.update({"ticks": st.k_tick, "wall_s": time.perf_counter() - st.wall0,
                           "rig_s": (t - st.t_first) if math.isfinite(t) else 0.0})
        clk = self.rig.clock
        self.stats.update(st.times.stats(st.k_tick, 1.0 / self.fs, realtime=clk.realtime))
        self.stats["clamped"] = dict(self.safety.clamped)
        if clk.realtime:
            self.stats["clock_lateness_ms_p99"] = float(clk.lateness_p99()) * 1e3

    def _finish(self, fault: Fault | None, stop_reason: str | None, t: float, si: int,
                err: BaseException | None) -> RunResult:
        results: dict = {}
        t_safe = math.nan
        if fault is None and stop_reason is None:
            results = self.proc.results(self.shared)
            if results:
                self.event(t, "result", self.proc.name, **results)
                if self.w is not None:  # also in the run metadata (merged by the reader)
                    self.w.add_metadata({"results": results})
            self._safe(t, "end of plan", event=False)
            self.event(t, "end", "completed")
            return RunResult(None, RunStatus.COMPLETED, "completed", results=results)
        step_name = self.steps[si].name if 0 <= si < len(self.steps) else ""
        if fault is not None:
            self.event(fault.t, "fault", fault.detail, fault_kind=fault.kind, step=step_name, **fault.params)
            reason = f"fault: {fault.detail}"
            status = RunStatus.FAULT
        else:
            reason = f"aborted by {stop_reason}"
            status = RunStatus.INTERRUPTED
        self.event(t if math.isfinite(t) else 0.0, "abort", reason, step=step_name)
        t_safe = self._safe(t, reason)
        reason += safe_state_note(fault.t if fault else t, t_safe)
        res = RunResult(None, status, reason, fault=fault, t_fault=fault.t if fault else math.nan, t_safe=t_safe,
                        signal="" if fault is not None else str(stop_reason))
        res.results = results
        if err is not None and fault is not None and fault.kind == "exception":
            res.stats["exception"] = repr(err)
        return res

    def _safe(self, t: float, why: str, event: bool = True) -> float:
        """The rig's safe-state sequence with every tick logged: `rig.safe_state(timeout=0)` latches
        it (override released, LM force ramped to zero, robot quick stop; later sends are ignored),
        then the engine ticks until the rig confirms it (`Reading.safe`) or SAFE_TIMEOUT_S; the
        `safe_state` event carries the rig time it was reached. SAFE_TAIL_S more ticks are logged."""
        rig = self.rig
        t_safe = math.nan
        try:
            lg = logging.getLogger("rig")
            level = lg.level
            lg.setLevel(logging.ERROR)  # latching only: its "not confirmed within 0 ms" is expected
            try:
                rig.safe_state(timeout=0.0)
            finally:
                lg.setLevel(level)
            n_max = int(round(SAFE_TIMEOUT_S * self.fs))
            n_tail = int(round(SAFE_TAIL_S * self.fs))
            rd = rig.read()
            k = 0
            while k < n_max + n_tail:
                if math.isnan(t_safe) and rd.safe:
                    t_safe = float(rd.t)
                    n_max = k  # the tail starts now
                rig.advance()
                rd = rig.read()
                self.t_now = float(rd.t)
                self._log_reading(rd)
                k += 1
        except Exception as e:  # noqa: BLE001 - report, do not mask the original reason
            self.event(t if math.isfinite(t) else 0.0, "safe_state_failed", f"{type(e).__name__}: {e}")
            return t_safe
        if event:
            if math.isnan(t_safe):
                self.event(float(rd.t), "safe_state_failed",
                           f"the rig did not confirm the safe state within {SAFE_TIMEOUT_S * 1e3:.0f} ms")
            else:
                self.event(t_safe, "safe_state", why)
        self.safety.prev = Demand()
        return t_safe

    def _log_reading(self, rd: Reading) -> None:
        """One tick of the safe-state tail: /signals, /status (step index -1), /estimator, raw."""
        if self.w is None:
            return
        t = float(rd.t)
        F_hat = T_hat = math.nan
        if self.est is not None:
            F_hat, T_hat = self.est.step_tick(rd)
        self.rows.add((t, *signal_row(rd), F_hat, T_hat, *NO_COMMAND, *status_row(rd, -1.0), self._mask_tail))
        self._raw_left -= 1
        if self._raw_left <= 0:
            self._drain_raw()
