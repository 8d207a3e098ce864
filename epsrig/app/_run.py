"""Running a procedure on the simulated or the real rig: its plan without touching a bus (`plan`,
what `epsrig run --dry-run` shows) and the run itself (`run`), logged to MCAP."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from epsrig.errors import InputError
from procedures.engine import RunResult, describe_plan, plan_duration
from procedures.session import Prepared, plan_error, prepare, run_procedure


@dataclass
class RunPlan:
    """A procedure's validated plan on a rig: its steps, durations, the limits it runs under and its
    problems against them (a plan with problems does not run)."""

    procedure: str
    prepared: Prepared

    @property
    def duration(self) -> float:
        """s of rig time, steps that end on a condition counted with their expected duration."""
        return plan_duration(self.prepared.steps)

    @property
    def duration_max(self) -> float:
        """s of rig time at most (every step that ends on a condition runs to its limit)."""
        return plan_duration(self.prepared.steps, worst=True)

    @property
    def problems(self) -> list[str]:
        return self.prepared.problems

    @property
    def error(self) -> InputError | None:
        """What stops the plan from running (None when nothing does)."""
        return plan_error(self.procedure, self.problems)

    def to_json(self) -> dict:
        """The `epsrig run --dry-run --json` document."""
        p = self.prepared
        return {"procedure": self.procedure, "params": p.params.model_dump(), "duration": self.duration,
                "duration_max": self.duration_max, "n_steps": len(p.steps), "fs": p.fs, "problems": p.problems,
                "limits": p.safety_limits(), "steps": describe_plan(p.steps)}

    def lines(self) -> list[str]:
        """The plan for a person: a summary line, then one line per step."""
        p, total, worst = self.prepared, self.duration, self.duration_max
        more = f" (at most {worst:.1f} s: some steps end on a condition)" if worst > total else ""
        out = [f"{self.procedure}: {len(p.steps)} steps, {total:.1f} s of rig time at {p.fs:.0f} Hz{more}"]
        for s in describe_plan(p.steps):
            cond = f" (ends on condition, at most {s['max_duration']:.3f} s)" if s["ends_on_condition"] else ""
            out.append(f"  {s['t_start']:9.3f} s  {s['duration']:7.3f} s  {s['phase']:<8} {s['name']}{cond}")
        return out


def plan(procedure: str, *, sets: list[str] | None = None, rig: str = "sim", params: str | Path | None = None,
         faults: list | None = None) -> RunPlan:
    """The plan of `procedure` on `rig` with the `--set` overrides `sets` (procedure keys, `rig.KEY`,
    `params.KEY`), the EPS params file `params` and the simulator `faults` ("KIND@SECONDS"),
    validated against the rig limits; nothing is opened."""
    return RunPlan(procedure, prepare(procedure, sets=sets, rig=rig, params_path=params, faults=faults))


def run(procedure: str, *, sets: list[str] | None = None, rig: str = "sim", params: str | Path | None = None,
        out: str | Path | None = None, log: str | Path | None = None, realtime: bool = False,
        rt_priority: int = 20, live: bool = True, viewer: bool = False, strict_timing: bool = False,
        faults: list | None = None) -> RunResult:
    """One run of `procedure` as `epsrig run` does it, logged to `log` (or a new file in `out`, by
    default logs/). `live`: the rerun live view (a viewer when there is a display, else a `.rrd`
    next to the log); `viewer`: a viewer asked for (without a display the `.rrd` is saved, with a
    warning). `strict_timing`: a completed realtime run whose ticks were late ends
    `RunStatus.LATE` instead of only warning. Bad input raises; a fault or abort is the result's
    `status` (`RunResult.error` is the error it ends with), with the log closed."""
    return run_procedure(procedure, sets=sets, rig=rig, out=out, path=log, params_path=params, realtime=realtime,
                         live=None if live else False, spawn=True if viewer else None, faults=faults,
                         rt_priority=rt_priority, strict_timing=strict_timing)
