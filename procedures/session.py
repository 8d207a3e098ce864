"""One whole run as `epsrig run` does it: prepare (validated parameters, rig config, limits, plan),
open the rig, the log, the live view and the online estimator, run the engine, close everything.

`run_procedure` is what the CLI, the `sim_log` test fixture and the benchmarks call (in-process).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from epsrig.errors import EpsrigError, InputError
from estimator.params import Mechanics
from rig.backends import FaultSpec, load_rig, open_rig, parse_fault
from rig.config import Limits, RigConfig

from .base import Procedure, ProcedureParams, Step
from .engine import Engine, RunResult, RunStatus, plan_duration
from .ports import EngineRig
from .runtime import RealtimePriority, late_ticks, rig_log_as_events, run_timing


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


@dataclass
class Prepared:
    proc: Procedure
    params: ProcedureParams
    rig_cfg: RigConfig
    limits: Limits
    watchdog: dict[str, float]
    mech: Mechanics
    eps_params: Any
    params_path: Path
    fs: float
    steps: list[Step]
    problems: list[str]
    faults: list[FaultSpec]

    def safety_limits(self) -> dict:
        """The safety layer's limits and stream watchdogs (s), as logged and shown by --dry-run."""
        return {**self.limits.model_dump(), "watchdog": dict(self.watchdog)}


def prepare(name: str, *, sets: list[str] | None = None, rig: str = "sim",
            params_path: str | Path | None = None, faults: list | None = None) -> Prepared:
    """Everything a run needs before it touches a bus: the faults to inject (("ecu_silent", 3.0) or
    "ecu_silent@3.0", `rig.sim.faults`), validated procedure params, rig config, limits, EPS
    params, the plan and the problems of the params against the limits."""
    from epsrig.config import resolve
    from estimator.params import load_params as load_eps

    from . import get, load_params

    specs = [parse_fault(f) for f in faults or []]
    proc = get(name)
    pset, rset, eset = split_sets(sets)
    params = load_params(name, pset)
    rig_cfg = load_rig(rig, rset)
    limits = rig_cfg.limits
    ppath = resolve(params_path or "eps")
    eps = load_eps(ppath, eset, set_prefix="params.")
    m = eps.mechanics
    mech = Mechanics(i_APA=m.i_APA, i_pi=m.i_pi, J_1m=m.J_1m)
    fs = float(rig_cfg.fs)
    steps = proc.plan(params, mech)
    problems = proc.check(params, limits, mech)
    return Prepared(proc, params, rig_cfg, limits, rig_cfg.watchdogs.streams(), mech, eps, ppath, fs, steps,
                    problems, specs)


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


def _transport_metadata(cfg: RigConfig) -> dict:
    """How the rig reached its devices, and whether the log can hold raw frames."""
    if cfg.kind != "sim":
        return {"rig_transport": "hardware", "raw_channels": bool(cfg.log_raw)}
    if cfg.transport == "direct":
        return {"rig_transport": "direct", "raw_channels": False,
                "raw_channels_note": "signal-level simulated rig: no CAN frames or serial bytes exist"}
    return {"rig_transport": "protocol", "raw_channels": bool(cfg.log_raw)}


def _open_log(name: str, prep: Prepared, path: Path, realtime: bool, faults: list[FaultSpec]):
    """The run's MCAP log with its metadata: what was run, on which rig, with which parameters."""
    from epsrig.log import LogWriter

    return LogWriter(path, metadata={
        "procedure": name,
        "procedure_params": prep.params.model_dump(),
        "rig_config": prep.rig_cfg.model_dump(),
        **_transport_metadata(prep.rig_cfg),
        "model_params": prep.eps_params.model_dump(),
        "model_params_file": str(prep.params_path),
        "seed": int(prep.params.seed),
        "fs": prep.fs,
        "realtime": realtime,
        "faults": [[f.name, f.t] for f in faults],
        "safety_limits": prep.safety_limits(),
        "plan_duration": plan_duration(prep.steps),
        "plan_duration_max": plan_duration(prep.steps, worst=True),
    })


def run_procedure(name: str, *, sets: list[str] | None = None, rig: str = "sim", out: str | Path | None = None,
                  path: str | Path | None = None, params_path: str | Path | None = None,
                  realtime: bool = False, live: bool | None = False, spawn: bool | None = None,
                  faults: list | None = None, progress: bool | None = None,
                  estimator: bool = True, write_log: bool = True, rt_priority: int = 20,
                  loadcell_link: str | None = None, strict_timing: bool = False) -> RunResult:
    """One whole run (what `epsrig run` does): prepare, open the rig, log, run, close.

    `faults`: simulator faults, ("ecu_silent", 3.0) or "ecu_silent@3.0" (`rig.sim.faults`).
    `live`: None = on (viewer when a display is there, else `.rrd` next to the log), False = off;
    `spawn`: True = a viewer asked for (without a display the `.rrd` is saved, with a warning).
    `rt_priority`: SCHED_FIFO priority of a realtime run (0 = leave the scheduler alone).
    `loadcell_link`: the simulated load cell's line, 'url' or 'pty' (default: `open_rig`'s).
    `strict_timing`: a completed realtime run whose ticks were late ends `RunStatus.LATE` (the log
    still says it completed), else the lateness is a warning.
    Raises InputError for bad parameters before anything is opened; a fault or abort during the run
    is in the returned RunResult (its `status`), with the log closed."""
    prep = prepare(name, sets=sets, rig=rig, params_path=params_path, faults=faults)
    problem = plan_error(name, prep.problems)
    if problem is not None:
        raise problem
    specs = prep.faults
    log_path = Path(path) if path else default_log_path(out, name)
    writer = None
    est = None
    if estimator:
        from estimator.effects import EffectEstimator  # the Estimator + the params' [[effects]]

        est = EffectEstimator(prep.eps_params, fs=prep.fs, fc=True)
    viewer = None
    rig_obj: EngineRig | None = None
    result: RunResult | None = None
    eng: Engine | None = None
    early: list[str] = []  # warnings known before the run ends
    try:
        with rig_log_as_events(lambda: eng):  # driver warnings go into the log, stderr keeps one line
            # the rig first: a rig that cannot open leaves no log or recording of a run that never started
            rig_obj = open_rig(prep.rig_cfg, seed=int(prep.params.seed), faults=specs, realtime=realtime,
                               loadcell_link=loadcell_link)
            writer = _open_log(name, prep, log_path, realtime, specs) if write_log else None
            if live is not False:
                from .live import LiveView, live_target

                spawn, note = live_target(spawn)
                early += [note] if note else []
                viewer = LiveView(f"{name} {log_path.stem}", rrd_path=log_path.with_suffix(".rrd"), spawn=spawn,
                                  lossless=not realtime and prep.rig_cfg.kind == "sim")
            eng = Engine(prep.proc, prep.params, rig_obj, fs=prep.fs, limits=prep.limits, watchdog=prep.watchdog,
                         mech=prep.mech,
                         estimator=est, writer=writer, live=viewer, progress=progress,
                         eps_params=prep.eps_params)
            with RealtimePriority(rt_priority if (realtime or prep.rig_cfg.kind != "sim") else 0) as prio:
                if writer is not None:
                    writer.add_metadata({"rt_priority": prio.priority if prio.applied else 0})
                result = eng.run()
            result.warnings += early + prio.warnings + unfired_faults(specs, result.stats.get("rig_s", 0.0))
            result.late = late_ticks(result.stats, 1.0 / prep.fs)
    except EpsrigError as e:
        result = RunResult(None, RunStatus.ERROR, str(e))
        raise
    except Exception as e:
        result = RunResult(None, RunStatus.INTERNAL_ERROR, f"internal error: {type(e).__name__}: {e}")
        raise
    finally:
        _close(rig_obj, viewer, writer, result, timed=realtime or prep.rig_cfg.kind != "sim")
    result.path = log_path if write_log else None
    if viewer is not None:
        _live_outcome(viewer, result)
    if strict_timing and result.late and result.status is RunStatus.COMPLETED:  # a fault or abort says more
        result.status = RunStatus.LATE
    return result


def plan_error(name: str, problems: list[str]) -> InputError | None:
    """The one line that stops procedure `name` before it starts: its first problem against the rig
    limits and how many more there are (None without problems)."""
    if not problems:
        return None
    more = f" [+{len(problems) - 1} more]" if len(problems) > 1 else ""
    return InputError(f"{name}: {problems[0]}{more}")


def unfired_faults(specs: list[FaultSpec], t_end: float) -> list[str]:
    """One warning per requested fault whose time the run never reached (`t_end`: rig time of
    its last tick, s): the run tested nothing of it."""
    return [f"--fault {f.name}@{f.t:g} never fired: the run ended at t = {t_end:.3f} s, before {f.t:g} s"
            for f in specs if f.t > t_end + 1e-9]


def _live_outcome(viewer: Any, result: RunResult) -> None:
    """The live view's figures in the run stats; `live` is "viewer", the saved `.rrd` path, or None
    with a warning when the live-view process wrote nothing (it runs rerun in its own process)."""
    target = viewer.target
    if target != "viewer" and not (Path(target).is_file() and Path(target).stat().st_size > 0):
        code = viewer.proc.returncode
        result.warnings.append(f"live view: {target} was not written (the live-view process exited with "
                               f"code {code}; is the rerun-sdk package installed?)")
        target = None
    result.stats["live"] = target
    result.stats["live_batches"] = viewer.batches
    result.stats["live_dropped"] = viewer.dropped


def _close(rig_obj: EngineRig | None, viewer: Any, writer: Any, result: RunResult | None, timed: bool = False) -> None:
    """Rig (to its safe state), live view, then the log with the exit reason, whatever happened;
    a realtime run's log also gets its timing (`runtime.run_timing`)."""
    if rig_obj is not None:
        try:
            rig_obj.close()
        except Exception:  # noqa: BLE001
            pass
    if viewer is not None:
        viewer.close()
    if writer is not None:
        timing = None
        if timed and result is not None and "ticks" in result.stats:
            timing = {"timing": run_timing(result.stats, viewer.batches if viewer is not None else None,
                                           viewer.dropped if viewer is not None else None)}
        writer.close(exit_reason=result.reason if result is not None else "error", metadata=timing)
