"""`epsrig run PROCEDURE`: run a procedure on the simulated or the real rig and log it to MCAP."""

from __future__ import annotations

import argparse

from epsrig import app
from epsrig.cli import exit_code
from epsrig.commands._model_args import add_rig_arg
from epsrig.console import emit_json, say

HELP = """\
Runs a procedure (see `epsrig procedures`) through the engine: read sensors, online estimator,
control law, safety layer, rig.send, log, live view, once per tick. Prints the path of the MCAP log
on stdout. On a fault or abort the rig goes to the safe state, the log is closed with the reason,
and the exit code is non-zero (3 fault, 130 SIGINT, 143 SIGTERM) with a one-line reason on stderr:
the device and the fault, and when the safe state was reached. A realtime run whose ticks were late
warns; with --strict-timing it exits 4 (after the log is closed). A requested --fault whose time the
run never reached is a warning. The live view's saved .rrd is named on stderr.

--set KEY=VALUE (repeatable; VALUE may carry a unit, "60 mm"):
  KEY                a procedure parameter, e.g. t_measure=0.5, preloads=[0,1000], seed=3
  rig.KEY            the rig config, e.g. rig.limits.x_r_soft=60mm
  params.KEY         the EPS params file (--params), e.g. params.friction.k0_pos=0.07
"""


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run a procedure on the rig (simulated or real), log to MCAP",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("procedure", metavar="PROCEDURE",
                   help="a procedure that `epsrig procedures` lists, e.g. preload-id or sine-sweep")
    add_rig_arg(p)
    p.add_argument("--params", default=None, metavar="PARAMS",
                   help="EPS params file for the online estimator (default: eps.toml of the config, the "
                   "paper's values)")
    p.add_argument("--out", default=None, metavar="DIR", help="folder for the log (default logs/)")
    p.add_argument("--log", default=None, metavar="LOG", help="exact log path (overrides --out)")
    p.add_argument("--realtime", action="store_true", help="run the simulated rig on the wall clock")
    p.add_argument("--rt-priority", type=int, default=20, metavar="N",
                   help="SCHED_FIFO priority of the tick loop in realtime runs (default 20; 0 = off; "
                   "needs CAP_SYS_NICE, else ignored)")
    p.add_argument("--no-live", action="store_true", help="no rerun live view")
    p.add_argument("--viewer", action="store_true", help="spawn a rerun viewer (needs a display; without one "
                   "the live view is saved to a .rrd next to the log, with a warning)")
    p.add_argument("--strict-timing", action="store_true", help="a realtime run (--realtime, the lab rig) "
                   "whose ticks were late (lateness or tick work beyond one tick period) exits 4 instead of "
                   "only warning; a lockstep run has no deadlines")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the parameters against the rig limits, print the plan and its "
                   "duration; touches no bus")
    p.add_argument("--json", action="store_true", help="with --dry-run: the plan as JSON; else a JSON "
                   "summary of the run (path, exit reason, results) on stdout instead of the path")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="change a procedure parameter for this run (seed=3, t_pre=\"500 ms\"); rig.KEY a rig "
                   "config key, params.KEY an EPS params key (repeatable)")
    p.add_argument("--fault", dest="faults", action="append", default=[], metavar="KIND@SECONDS",
                   help="inject a fault into the simulated rig (ecu_silent, ecu_bad_crc, drive_fault, "
                   "loadcell_dropout, loadcell_garbage, estop, bus_off, end_stop, can_bus_error, "
                   "serial_closed; docs/reference/protocols.md)")
    p.set_defaults(func=handler)


def handler(args) -> int:
    if args.dry_run:
        plan = app.plan(args.procedure, sets=args.sets, rig=args.rig, params=args.params, faults=args.faults)
        if args.json:
            emit_json(plan.to_json())
        else:
            print("\n".join(plan.lines()), flush=True)
        for pr in plan.problems:
            say(f"problem: {pr}")
        error = plan.error
        if error is not None:
            raise error
        return 0
    res = app.run(args.procedure, sets=args.sets, rig=args.rig, params=args.params, out=args.out, log=args.log,
                  realtime=args.realtime, rt_priority=args.rt_priority, live=not args.no_live, viewer=args.viewer,
                  strict_timing=args.strict_timing, faults=args.faults)
    error = res.error(args.procedure)
    if args.json:
        doc = res.to_json()
        emit_json({"path": doc["path"], "code": exit_code(error), **doc})  # the exit code second, after the path
    else:
        print(res.path, flush=True)
    for w in res.warning_lines():
        say(f"epsrig: warning: {w}")
    saved = res.stats.get("live")
    if saved and saved != "viewer":
        say(f"epsrig: live view saved to {saved} (open it with: rerun {saved})")
    if error is not None:
        raise error
    return 0
