"""`epsrig diagnose LOG... --params P [--effect-file F] [--report DIR] [--json]`."""

from __future__ import annotations

from epsrig import app
from epsrig.commands._model_args import add_model_args
from epsrig.console import emit_json, say
from epsrig.progress import bar


def add_parser(sub) -> None:
    p = sub.add_parser("diagnose", help="which physical effect is missing from the model",
                       description="Refit the model with each candidate effect, compare held-out residuals "
                                   "(blocked cross-validation in time with a gap, a batch-means test against "
                                   "a physical margin, Bonferroni, identifiability and flexibility gates) and "
                                   "name the effects to add by forward selection (with a pair stage for two "
                                   "effects that hide each other), or 'none'; "
                                   "with 'none', rank the signals that explain what is left.")
    p.add_argument("--params", required=True, metavar="PARAMS",
                   help="EPS params file of the baseline model (required; e.g. from `epsrig fit friction`)")
    p.add_argument("--effect-file", action="append", default=[], metavar="FILE",
                   help="user-defined effects to include as candidates (repeatable)")
    p.add_argument("--rig", default=None, metavar="RIG",
                   help="rig named in the suggested `epsrig run` lines (default: the rig that recorded the logs; "
                   "'lab' when they do not say, as imported ones)")
    add_model_args(p)
    p.set_defaults(func=handler)


def handler(args) -> int:
    with bar("diagnose", unit="model") as tick:
        res = app.diagnose(args.logs, args.params, effect_files=args.effect_file, rig=args.rig,
                           ecu_delay=args.ecu_delay, force=args.force, report=args.report, progress=tick)
    if args.json:
        emit_json(res.to_json())
    else:
        for line in res.lines():
            say(line)
    return 0
