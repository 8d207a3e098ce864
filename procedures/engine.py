"""The procedure engine: owns the clock, the tick loop, progress, abort and the safe state (issue 4).

Per tick (rig time advances only through `rig.advance()`):

    rd = rig.read()                       sensors (Interface 3)
    F_r_hat, T_f_hat = est.step(...)      online estimator (Interface 4), logged on /estimator
    step.law(tick)                        the procedure's control law fills a Demand
    cmd = safety.filter(rd, demand)       limits, slew rates, watchdogs, e-stop (procedures/safety.py)
    rig.send(Command(...))                the only call that reaches an actuator
    log /signals, /commands, /status, /estimator, raw CAN and serial, live view
    rig.advance()

A fault (input limit, stale stream, drive fault, e-stop, an exception in a driver or a law) or an
abort (Ctrl-C = SIGINT, SIGTERM) ends the plan in the tick it is seen: `fault` and `abort` events, the
rig's safe-state sequence (`rig.safe_state()`), a `safe_state` event with the rig time it was reached,
then a short tail of logged ticks while the safe command is held (the LM force ramps down), and the
log is closed with the exit reason. `run_procedure` is the whole run as the CLI does it; the
`sim_log` test fixture and the benchmarks call it in-process.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from epsrig.errors import EpsrigError

from .base import Mech, Procedure, ProcedureParams, Step, Tick
from .safety import LM_FORCE, Demand, Fault, SafetyLayer, SafetyLimits

#: /signals: the decoded contract signals of the Reading, one sample per tick
SIGNAL_NAMES = ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw", "temp")
#: /commands: what the safety layer let through to rig.send (and the law's raw demand)
COMMAND_NAMES = ("override_enable", "T_override", "lm_mode", "F_lm", "robot_mode", "omega_sw_cmd",
                 "T_override_demand", "F_lm_demand", "omega_sw_demand")
COMMAND_UNITS = {"override_enable": "1", "T_override": "Nm", "lm_mode": "1", "F_lm": "N",
                 "robot_mode": "1", "omega_sw_cmd": "rad/s", "T_override_demand": "Nm",
                 "F_lm_demand": "N", "omega_sw_demand": "rad/s"}
#: /status: input health per tick (stream ages in s), override state, e-stop, step index
STATUS_NAMES = ("age_ecu", "age_loadcell", "age_linear_motor", "age_steering_robot", "override_active",
                "ecu_fault_bits", "estop", "step_index")
STATUS_UNITS = {"age_ecu": "s", "age_loadcell": "s", "age_linear_motor": "s", "age_steering_robot": "s",
                "override_active": "1", "ecu_fault_bits": "1", "estop": "1", "step_index": "1"}
EST_NAMES = ("F_r_hat", "T_f_hat")

SAFE_TAIL_S = 0.2  # s of rig time logged after the safe state is reached
SAFE_TIMEOUT_S = 0.1  # s the engine waits for the rig to confirm the safe state


@dataclass
class RunResult:
    """What a run ended with. `code` 0 = completed; `reason` is the one-line exit reason."""

    path: Path | None
    code: int
    reason: str
    fault: Fault | None = None
    t_fault: float = math.nan  # rig time the fault was detected
    t_safe: float = math.nan  # rig time the safe state was reached
    results: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)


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


class _Stop:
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


class _Progress:
    """Step name, percent and ETA on stderr (tqdm; off when stderr is not a terminal)."""

    def __init__(self, total_s: float, enabled: bool | None):
        self.bar = None
        if enabled is False or (enabled is None and not sys.stderr.isatty()):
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


def _command_class():
    from rig.rig import Command

    return Command


def _lm_mode_value(Command: Any, mode: int) -> Any:
    """Map the Demand's LM mode to what the rig's Command wants (int or a named constant)."""
    names = {LM_FORCE: ("LM_FORCE", "FORCE", "force"), 0: ("LM_OFF", "OFF", "off")}[mode]
    for owner in (Command, sys.modules.get(Command.__module__)):
        for n in names[:2]:
            v = getattr(owner, n, None)
            if v is not None:
                return v
    return mode


class Engine:
    """Runs one procedure plan on an open rig. Construct, then `run()` once."""

    def __init__(self, proc: Procedure, params: ProcedureParams, rig: Any, *, fs: float,
                 limits: SafetyLimits, mech: Mech, estimator: Any = None, writer: Any = None,
                 live: Any = None, progress: bool | None = None, command_factory: Any = None,
                 eps_params: Any = None):
        self.proc, self.p, self.rig = proc, params, rig
        self.fs, self.dt = float(fs), 1.0 / float(fs)
        self.mech = mech
        self.safety = SafetyLayer(limits, self.dt)
        self.est, self.w, self.live = estimator, writer, live
        self.steps = proc.plan(params, mech)
        self.progress_enabled = progress
        self._Command = command_factory
        self.shared: dict = {"params": params, "eps": eps_params}
        self.t_now = 0.0  # rig time of the current tick (for events from outside the loop)
        self.stats: dict = {}

    # ---- logging helpers -------------------------------------------------------------------------
    def _event(self, t: float, kind: str, detail: str = "", **params: Any) -> None:
        if self.w is not None:
            self.w.write_event(t, kind, detail, **params)
        if self.live is not None:
            self.live.event(t, kind, detail)

    def _setup_log(self) -> None:
        w = self.w
        if w is None:
            return
        w.add_signals("/signals", list(SIGNAL_NAMES))
        w.add_signals("/commands", list(COMMAND_NAMES), units=COMMAND_UNITS)
        w.add_signals("/status", list(STATUS_NAMES), units=STATUS_UNITS)
        if self.est is not None:
            w.add_signals("/estimator", list(EST_NAMES))

    def _drain_raw(self) -> None:
        """Raw CAN frames (bus, t, id, is_extended, data, is_rx) and serial chunks (device, t, data)
        of the tick into /can/<bus> and /serial/<device>."""
        frames, chunks = self.rig.drain_raw()
        w = self.w
        if w is None:
            return
        if frames:
            batch = getattr(w, "write_can_batch", None)
            if batch is not None:  # one call per tick, same records as write_can per frame
                batch(frames)
            else:
                wc = w.write_can
                for bus, t, aid, ext, data, rx in frames:
                    wc(bus, t, aid, ext, data, rx)
        if chunks:
            ws = w.write_serial
            for dev, t, data in chunks:
                ws(dev, t, data)

    def _reanchor_clock(self) -> None:
        """A realtime clock that fell behind during start-up (SDO configuration, tare take wall time)
        starts the run on schedule: deadlines count from the first tick of the run, so the ticks of
        the plan are not spent catching up a start-up backlog."""
        clk = getattr(self.rig, "clock", None)
        if not getattr(clk, "realtime", False):
            return
        if hasattr(clk, "reanchor"):
            clk.reanchor()
        elif hasattr(clk, "_t0") and hasattr(clk, "ticks"):
            clk._t0 = time.monotonic() - clk.ticks / clk.fs
            if hasattr(clk, "lateness"):
                clk.lateness.clear()

    # ---- the loop --------------------------------------------------------------------------------
    def run(self) -> RunResult:
        rig, safety, w, est, live = self.rig, self.safety, self.w, self.est, self.live
        Command = self._Command or _command_class()
        lm_vals = {0: _lm_mode_value(Command, 0), LM_FORCE: _lm_mode_value(Command, LM_FORCE)}
        steps = self.steps
        n_steps = len(steps)
        total = plan_duration(steps)
        progress = _Progress(total, self.progress_enabled)
        self._setup_log()
        fs, dt = self.fs, self.dt
        n_max = int(round(plan_duration(steps, worst=True) * fs)) + 16
        lateness = np.zeros(n_max)
        cost = np.zeros(n_max)
        tick = Tick(mech=self.mech, dt=dt, shared=self.shared)
        demand = Demand()
        tick.cmd = demand
        fault: Fault | None = None
        stop_reason: str | None = None
        t = math.nan
        k_tick = 0
        si = -1
        err: BaseException | None = None
        sig_w = w.write if w is not None else None
        est_step = est.step_tick if est is not None else None
        live_add = live.add if live is not None else None
        pc = time.perf_counter
        wall0 = pc()
        t_first = math.nan

        with _Stop() as stopper:
            try:
                rig.start()
                # everything allocated so far (imports, configs, drivers, numba) is moved out of the
                # collector's view: a full collection then scans only what the loop allocates, so a
                # GC pause does not make a realtime tick late
                gc.collect()
                gc.freeze()
                self._reanchor_clock()
                wall0 = pc()
                rd = rig.read()
                t_first = float(rd.t)
                # streams that have not delivered yet are not stale: arm the watchdogs after the
                # first complete reading or after a grace period
                safety.armed_watchdogs = False
                for si, step in enumerate(steps):
                    n_ticks = max(1, int(round(step.duration * fs)))
                    tick.state = {}
                    t_step0 = math.nan
                    progress.step(si, n_steps, step.name)
                    k = 0
                    while k < n_ticks:
                        c0 = pc()
                        rd = rig.read()
                        t = float(rd.t)
                        self.t_now = t
                        if k == 0:
                            t_step0 = t
                            self._event(t, "step", step.name, phase=step.phase, index=si,
                                        duration=step.duration, **step.params)
                        if not safety.armed_watchdogs:
                            ages = rd.age
                            if all(math.isfinite(ages.get(s, math.inf)) for s in safety.lim.watchdog) or (
                                    t - t_first > 0.5):
                                safety.armed_watchdogs = True
                        tick.t, tick.t_step, tick.rd = t, t - t_step0, rd
                        if est_step is not None:
                            F_hat, T_hat = est_step(rd)
                            tick.F_r_hat, tick.T_f_hat = F_hat, T_hat
                        if sig_w is not None:  # every sample is logged, also the one showing a fault
                            sig_w("/signals", t, (rd.T_sen, rd.T_em, rd.omega_rot, rd.phi_rot, rd.F_r,
                                                  rd.x_r, rd.delta_sw, rd.omega_sw, rd.temp))
                            if est_step is not None:
                                sig_w("/estimator", t, (tick.F_r_hat, tick.T_f_hat))
                        step.law(tick)
                        done = step.until is not None and bool(step.until(tick))
                        if stopper.reason is not None:
                            stop_reason = stopper.reason
                            break
                        cmd = safety.filter(rd, demand)
                        if safety.fault is not None:
                            fault = safety.fault
                            break
                        rig.send(Command(cmd.override_enable, cmd.T_override, lm_vals[cmd.lm_mode],
                                         cmd.F_lm, cmd.robot_mode, cmd.omega_sw))
                        if sig_w is not None:
                            sig_w("/commands", t, (float(cmd.override_enable), cmd.T_override,
                                                   float(cmd.lm_mode), cmd.F_lm, float(cmd.robot_mode),
                                                   cmd.omega_sw, demand.T_override, demand.F_lm,
                                                   demand.omega_sw))
                            a = rd.age
                            sig_w("/status", t, (a.get("ecu", math.nan), a.get("loadcell", math.nan),
                                                 a.get("linear_motor", math.nan),
                                                 a.get("steering_robot", math.nan),
                                                 float(bool(rd.override_active)), float(rd.ecu_fault_bits or 0),
                                                 float(bool(rd.estop)), float(si)))
                            self._drain_raw()
                            for ch in safety.new_clamps:
                                self._event(t, "limit", f"{ch} clamped to its limit", channel=ch)
                        if live_add is not None:
                            live_add(t, (rd.F_r, tick.F_r_hat, tick.T_f_hat, rd.omega_rot, rd.omega_sw,
                                         rd.T_sen, rd.T_em, rd.x_r, cmd.T_override, cmd.F_lm, cmd.omega_sw))
                        if k_tick < n_max:
                            cost[k_tick] = pc() - c0
                            lateness[k_tick] = c0 - wall0 - (t - t_first)
                        k_tick += 1
                        rig.advance()
                        progress.update(t - t_first)
                        k += 1
                        if done:
                            break
                    if step.on_end is not None and fault is None and stop_reason is None:
                        rec = step.on_end(tick)
                        if rec:
                            self._event(t, "step_end", step.name, **rec)
                    if fault is not None or stop_reason is not None:
                        break
            except KeyboardInterrupt:
                stop_reason = "SIGINT"
            except EpsrigError as e:
                err = e
                fault = Fault(t if math.isfinite(t) else 0.0, "rig_error", str(e))
            except Exception as e:  # noqa: BLE001 - a driver or law bug must still reach the safe state
                err = e
                fault = Fault(t if math.isfinite(t) else 0.0, "exception", f"{type(e).__name__}: {e}")
            finally:
                progress.close()
            result = self._finish(fault, stop_reason, t, si, err)
            gc.unfreeze()
        n = min(k_tick, n_max)
        lat = lateness[:n] - (lateness[:n].min() if n else 0.0)
        self.stats.update({
            "ticks": k_tick, "wall_s": pc() - wall0, "rig_s": (t - t_first) if math.isfinite(t) else 0.0,
            "tick_cost_us_mean": float(cost[:n].mean() * 1e6) if n else math.nan,
            "tick_cost_us_p99": float(np.percentile(cost[:n], 99) * 1e6) if n else math.nan,
            "lateness_ms_p99": float(np.percentile(lat, 99) * 1e3) if n else math.nan,
            "lateness_ms_max": float(lat.max() * 1e3) if n else math.nan,
            "clamped": dict(safety.clamped),
        })
        clk = getattr(rig, "clock", None)
        if clk is not None and getattr(clk, "realtime", False) and hasattr(clk, "lateness_p99"):
            self.stats["clock_lateness_ms_p99"] = float(clk.lateness_p99()) * 1e3
        result.stats = self.stats
        return result

    def _finish(self, fault: Fault | None, stop_reason: str | None, t: float, si: int,
                err: BaseException | None) -> RunResult:
        results: dict = {}
        t_safe = math.nan
        if fault is None and stop_reason is None:
            results = self.proc.results(self.shared)
            if results:
                self._event(t, "result", self.proc.name, **results)
                if self.w is not None:  # also in the run metadata (merged by the reader)
                    self.w.add_metadata({"results": results})
            self._safe(t, "end of plan", event=False)
            self._event(t, "end", "completed")
            return RunResult(None, 0, "completed", results=results)
        step_name = self.steps[si].name if 0 <= si < len(self.steps) else ""
        if fault is not None:
            self._event(fault.t, "fault", fault.detail, fault_kind=fault.kind, step=step_name, **fault.params)
            reason = f"fault: {fault.detail}"
            code = 3
        else:
            reason = f"aborted by {stop_reason}"
            code = 130 if stop_reason == "SIGINT" else 143
        self._event(t if math.isfinite(t) else 0.0, "abort", reason, step=step_name)
        t_safe = self._safe(t, reason)
        res = RunResult(None, code, reason, fault=fault, t_fault=fault.t if fault else math.nan, t_safe=t_safe)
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
            except TypeError:  # a rig whose safe_state() blocks until safe
                rig.safe_state()
            finally:
                lg.setLevel(level)
            n_max = int(round(SAFE_TIMEOUT_S * self.fs))
            n_tail = int(round(SAFE_TAIL_S * self.fs))
            rd = rig.read()
            k = 0
            while k < n_max + n_tail:
                if math.isnan(t_safe) and bool(getattr(rd, "safe", True)):
                    t_safe = float(rd.t)
                    n_max = k  # the tail starts now
                rig.advance()
                rd = rig.read()
                self.t_now = float(rd.t)
                self._log_reading(rd)
                k += 1
        except Exception as e:  # noqa: BLE001 - report, do not mask the original reason
            self._event(t if math.isfinite(t) else 0.0, "safe_state_failed", f"{type(e).__name__}: {e}")
            return t_safe
        if event:
            if math.isnan(t_safe):
                self._event(float(rd.t), "safe_state_failed",
                            f"the rig did not confirm the safe state within {SAFE_TIMEOUT_S * 1e3:.0f} ms")
            else:
                self._event(t_safe, "safe_state", why)
        self.safety.prev = Demand()
        return t_safe

    def _log_reading(self, rd: Any) -> None:
        w = self.w
        if w is None:
            return
        t = float(rd.t)
        w.write("/signals", t, (rd.T_sen, rd.T_em, rd.omega_rot, rd.phi_rot, rd.F_r, rd.x_r, rd.delta_sw,
                                rd.omega_sw, rd.temp))
        a = rd.age
        w.write("/status", t, (a.get("ecu", math.nan), a.get("loadcell", math.nan),
                               a.get("linear_motor", math.nan), a.get("steering_robot", math.nan),
                               float(bool(rd.override_active)), float(rd.ecu_fault_bits or 0),
                               float(bool(rd.estop)), -1.0))
        if self.est is not None:
            F_hat, T_hat = self.est.step_tick(rd)
            w.write("/estimator", t, (F_hat, T_hat))
        self._drain_raw()


# ---------------------------------------------------------------------------------------------------
def split_sets(sets: list[str] | None) -> tuple[list[str], list[str], list[str]]:
    """`--set` items → (procedure, rig, estimator-params) overrides.

    `rig.KEY=V` goes to the rig config (e.g. `rig.limits.x_r_soft=60mm`), `params.KEY=V` to the EPS
    params file (e.g. `params.friction.k0_pos=0.07`), anything else is a procedure parameter
    (including `seed=N`)."""
    proc, rig, est = [], [], []
    for s in sets or []:
        key = s.split("=", 1)[0].strip()
        if key.startswith("rig."):
            rig.append(s.strip()[4:])
        elif key.startswith("params."):
            est.append(s.strip()[7:])
        else:
            proc.append(s)
    return proc, rig, est


def parse_faults(items: list[str] | None) -> list[tuple[str, float]]:
    out = []
    for it in items or []:
        kind, sep, when = it.partition("@")
        try:
            tt = float(when)
        except ValueError:
            tt = math.nan
        if not sep or not kind or not math.isfinite(tt) or tt < 0:
            raise EpsrigError(f"--fault {it!r}: expected KIND@SECONDS, e.g. ecu_silent@3.0")
        out.append((kind.strip(), tt))
    return out


def rig_fs(cfg: Any) -> float:
    for path in ("fs", "tick_rate", "clock.fs", "engine.fs", "rate"):
        obj = cfg
        for part in path.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if isinstance(obj, int | float) and obj > 0:
            return float(obj)
    return 1000.0


@dataclass
class Prepared:
    proc: Procedure
    params: ProcedureParams
    rig_cfg: Any
    limits: SafetyLimits
    mech: Mech
    eps_params: Any
    params_path: Path
    fs: float
    steps: list[Step]
    problems: list[str]


def prepare(name: str, *, sets: list[str] | None = None, rig: str = "sim",
            params_path: str | Path | None = None) -> Prepared:
    """Everything a run needs before it touches a bus: validated procedure params, rig config,
    limits, EPS params, the plan and the problems of the params against the limits."""
    from epsrig.config import config_dir
    from estimator.params import load_params as load_eps

    from . import get, load_params

    proc = get(name)
    pset, rset, eset = split_sets(sets)
    params = load_params(name, pset)
    from rig.config import load_rig

    rig_cfg = load_rig(rig, rset)
    limits = SafetyLimits.from_rig_config(rig_cfg)
    ppath = Path(params_path) if params_path else config_dir() / "eps.toml"
    eps = load_eps(ppath, eset)
    m = eps.mechanics
    mech = Mech(i_APA=m.i_APA, i_pi=m.i_pi, J_1m=m.J_1m)
    fs = rig_fs(rig_cfg)
    steps = proc.plan(params, mech)
    problems = limits.problems() + proc.check(params, limits, mech)
    return Prepared(proc, params, rig_cfg, limits, mech, eps, ppath, fs, steps, problems)


def default_log_path(out: str | Path | None, name: str) -> Path:
    from epsrig.config import logs_dir

    d = Path(out) if out else logs_dir()
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = d / f"{stamp}-{name}"
    p = base.with_suffix(".mcap")
    i = 1
    while p.exists():
        p = d / f"{stamp}-{name}-{i}.mcap"
        i += 1
    return p


class _RigLogToEvents(logging.Handler):
    """Driver log records (logger "rig", WARNING and up) become `rig_log` events of the run."""

    def __init__(self, engine_ref):
        super().__init__(logging.WARNING)
        self._engine = engine_ref

    def emit(self, record: logging.LogRecord) -> None:
        eng = self._engine()
        if eng is None or eng.w is None or eng.w.closed:
            return
        try:
            eng._event(eng.t_now, "rig_log", record.getMessage(), level=record.levelname, logger=record.name)
        except Exception:  # noqa: BLE001 - logging must never break the run
            pass


class _RealtimePriority:
    """SCHED_FIFO for the tick loop of a realtime run (Linux; needs CAP_SYS_NICE, else unchanged).

    On a shared or busy machine the default scheduler deschedules the loop for several ms at a time,
    which is what makes realtime ticks late; a FIFO priority keeps the 1 kHz loop on schedule (the
    loop sleeps between ticks, and the kernel's RT throttling bounds it). Restored afterwards."""

    def __init__(self, priority: int):
        self.priority = int(priority)
        self.applied = False
        self._old = None

    def __enter__(self):
        if self.priority > 0 and hasattr(os, "sched_setscheduler"):
            try:
                self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
                self.applied = True
            except (OSError, PermissionError):
                self.applied = False
        return self

    def __exit__(self, *exc):
        if self.applied and self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            except OSError:
                pass
        return False


def run_procedure(name: str, *, sets: list[str] | None = None, rig: str = "sim", out: str | Path | None = None,
                  path: str | Path | None = None, params_path: str | Path | None = None,
                  realtime: bool = False, live: bool | None = False, spawn: bool | None = None,
                  faults: list[tuple[str, float]] | None = None, progress: bool | None = None,
                  estimator: bool = True, write_log: bool = True, rt_priority: int = 20) -> RunResult:
    """One whole run (what `epsrig run` does): prepare, open the rig, log, run, close.

    `live`: None = on (viewer when a display is there, else `.rrd` next to the log), False = off.
    `rt_priority`: SCHED_FIFO priority of a realtime run (0 = leave the scheduler alone).
    Raises EpsrigError for bad parameters before anything is opened; a fault or abort during the run
    is in the returned RunResult (code != 0), with the log closed."""
    prep = prepare(name, sets=sets, rig=rig, params_path=params_path)
    if prep.problems:
        raise EpsrigError(f"{name}: {prep.problems[0]}" + (f" [+{len(prep.problems) - 1} more]"
                                                            if len(prep.problems) > 1 else ""))
    from rig.rig import open_rig

    log_path = Path(path) if path else default_log_path(out, name)
    seed = int(getattr(prep.params, "seed", 0))
    writer = None
    if write_log:
        from epsrig.logfile import LogWriter

        writer = LogWriter(log_path, metadata={
            "procedure": name,
            "procedure_params": prep.params.model_dump(),
            "rig_config": prep.rig_cfg.model_dump() if hasattr(prep.rig_cfg, "model_dump") else str(prep.rig_cfg),
            "model_params": prep.eps_params.model_dump(),
            "model_params_file": str(prep.params_path),
            "seed": seed,
            "fs": prep.fs,
            "realtime": realtime,
            "faults": [list(f) for f in faults or []],
            "safety_limits": prep.limits.__dict__,
            "plan_duration": plan_duration(prep.steps),
            "plan_duration_max": plan_duration(prep.steps, worst=True),
        })
    est = None
    if estimator:
        from estimator.effects import EffectEstimator  # the Estimator + the params' [[effects]] (issue 7)

        est = EffectEstimator(prep.eps_params, fs=prep.fs, fc=True)
    viewer = None
    rig_obj = None
    result: RunResult | None = None
    eng: Engine | None = None
    to_events = _RigLogToEvents(lambda: eng)
    rig_logger = logging.getLogger("rig")
    old_propagate = rig_logger.propagate
    rig_logger.addHandler(to_events)
    rig_logger.propagate = False  # driver warnings go into the log, stderr keeps one line
    try:
        if live is not False:
            from .live import LiveView

            viewer = LiveView(f"{name} {log_path.stem}", rrd_path=log_path.with_suffix(".rrd"), spawn=spawn,
                              fs=prep.fs, lossless=not realtime and prep.rig_cfg.kind == "sim")
        rig_obj = open_rig(prep.rig_cfg, seed=seed, faults=list(faults or []), realtime=realtime)
        eng = Engine(prep.proc, prep.params, rig_obj, fs=prep.fs, limits=prep.limits, mech=prep.mech,
                     estimator=est, writer=writer, live=viewer, progress=progress, eps_params=prep.eps_params)
        with _RealtimePriority(rt_priority if (realtime or prep.rig_cfg.kind != "sim") else 0) as prio:
            if writer is not None:
                writer.add_metadata({"rt_priority": prio.priority if prio.applied else 0})
            result = eng.run()
    except EpsrigError as e:
        result = RunResult(None, e.exit_code, str(e))
        raise
    except Exception as e:
        result = RunResult(None, 70, f"internal error: {type(e).__name__}: {e}")
        raise
    finally:
        rig_logger.removeHandler(to_events)
        rig_logger.propagate = old_propagate
        if rig_obj is not None:
            try:
                rig_obj.close()
            except Exception:  # noqa: BLE001
                pass
        if viewer is not None:
            viewer.close()
        if writer is not None:
            writer.close(exit_reason=result.reason if result is not None else "error")
    result.path = log_path if write_log else None
    if viewer is not None:
        result.stats["live"] = viewer.target
        result.stats["live_batches"] = viewer.batches
        result.stats["live_dropped"] = viewer.dropped
    return result
