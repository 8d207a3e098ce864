"""`epsrig demo [--out DIR]`: the whole story on the simulated rig with a hidden effect.

`epsrig investigate --rig sim --quick --yes` with one hidden simulator effect drawn at random
(seeded) and revealed only at the end: the standard pair, diagnose, the experiments it suggests,
diagnose of all logs, the refit with the named effects and a fresh sweep with them online.
"""

from __future__ import annotations

import time

from epsrig import app
from epsrig.console import say

#: effects the quick investigation reveals: the standard pair, or the experiment it suggests
#: (position_friction needs long strokes, which a quick run does not make)
DEMO_EFFECTS = ("rotor_angle_ripple", "load_quadratic", "inertia_error", "signal_delay", "torque_offset",
                "stribeck", "backlash")


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="the whole story on the simulated rig with a hidden effect (< 5 min)",
                       description="`epsrig investigate --quick --yes` on the simulated rig with a hidden "
                                   "effect that is revealed at the end.")
    p.add_argument("--out", metavar="DIR", help="folder for logs, params files and reports (default logs/demo-<time>)")
    p.add_argument("--seed", type=int, default=None, metavar="N",
                   help="seed of the effect draw and of the rig (default: drawn at random)")
    p.add_argument("--effect", default=None, metavar="EFFECT", help=f"hide this effect instead of a random one of {', '.join(DEMO_EFFECTS)}")
    p.add_argument("--no-live", action="store_true", help="no rerun live view")
    p.add_argument("--rig", choices=("sim-direct", "sim"), default="sim-direct",
                   help="simulated rig: 'sim-direct' (default: signal level, the same signals many times "
                        "faster; no protocol matters in this story) or 'sim' (CAN, CANopen and serial)")
    p.set_defaults(func=handler)


def handler(args) -> int:
    t_start = time.monotonic()
    demo = app.demo_setup(DEMO_EFFECTS, args.seed, args.effect, args.out)
    say(f"epsrig demo: simulated rig with one hidden effect (seed {demo.seed}); output in {demo.out}")
    if args.rig == "sim-direct":
        say("rig: sim-direct, the signal-level simulated rig (the same plant and decoded signals, no CAN "
            "frames or serial bytes: protocols do not matter here); --rig sim runs the full protocol stack")
    else:
        say("rig: sim, the simulated rig through the drivers over CAN, CANopen and serial")
    inv = app.investigate(args.rig, sets=demo.sets, out=demo.out, seed=demo.seed, quick=True, yes=True,
                          live=not args.no_live)
    right = demo.hidden in inv.named
    say(f"\nthe hidden effect was: {demo.hidden}; investigate named: {', '.join(inv.named) or 'none'} "
        f"({'right' if right else 'wrong'})")
    say(f"logs: {demo.out}/*.mcap\nreport: {inv.report}")
    say(f"demo took {time.monotonic() - t_start:.0f} s")
    return 0 if right else 1
