"""`epsrig compare LOG... --params P [--params P2] [--report DIR] [--json]`."""

from __future__ import annotations

from epsrig import app
from epsrig.commands._model_args import add_model_args
from epsrig.console import emit_json, say
from epsrig.progress import bar


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="model against measurement: friction and rack-force errors by regime",
                       description="Friction model vs friction measured through the torque balance (eq. 1d) "
                                   "and estimated vs measured rack force, sliced by regime, with residual "
                                   "whiteness. Two --params files: before/after side by side.")
    p.add_argument("--params", action="append", required=True, metavar="PARAMS",
                   help="EPS params file (required; give it twice for a before/after pair)")
    add_model_args(p)
    p.set_defaults(func=handler)


def handler(args) -> int:
    with bar("compare", total=len(args.logs) * len(args.params), unit="comparison") as tick:
        res = app.compare(args.logs, args.params, ecu_delay=args.ecu_delay, force=args.force,
                          report=args.report, progress=tick)
    if args.json:
        emit_json(res.to_json())
    else:
        for line in res.lines():
            say(line)
    return 0
