"""`epsrig investigate --rig sim|lab`: the identification loop as one command (`epsrig.app.investigate`)."""

from __future__ import annotations

from epsrig import app
from epsrig.commands._model_args import add_rig_arg
from epsrig.console import say


def add_parser(sub) -> None:
    p = sub.add_parser("investigate", help="run the standard pair, diagnose, run the experiments that "
                       "separate what it cannot tell, refit and validate on a fresh sweep (one report)",
                       description="The identification loop as one command: preload-id + sine-sweep, fit, "
                                   "diagnose, the suggested experiments (asked before each on a real rig "
                                   "unless --yes), diagnose of all logs, refit with the named effects, "
                                   "validation on a fresh sine sweep, one HTML report.")
    add_rig_arg(p)
    p.add_argument("--out", metavar="DIR", help="folder for logs, params files and the report "
                   "(default logs/investigate-<time>)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="simulated rig seed of the first run (each run adds 1)")
    p.add_argument("--quick", action="store_true", help="short procedure settings (simulated rig)")
    p.add_argument("--yes", action="store_true", help="run the suggested experiments without asking")
    p.add_argument("--max-experiments", type=int, default=4, metavar="N",
                   help="run at most N suggested experiments (default 4)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="passed to every run (e.g. rig.sim.effects.stribeck.enabled=true)")
    p.set_defaults(func=handler)


def handler(args) -> int:
    inv = app.investigate(args.rig, sets=args.sets, out=args.out, seed=args.seed, quick=args.quick,
                          yes=args.yes, max_experiments=args.max_experiments)
    say(f"named: {', '.join(inv.named) or 'none'}; report: {inv.report}; took {inv.seconds:.0f} s")
    return 0
