"""`epsrig fit lugre LOG... --params P`: the LuGre parameters (eq. 2) from dynamic logs."""

from __future__ import annotations

from epsrig import app
from epsrig.console import say
from epsrig.progress import bar

from ._shared import add_common, add_force, show


def add(fsub) -> None:
    pl = fsub.add_parser("lugre", help="LuGre sigma0, sigma1_0, omega_sigma1 from dynamic logs",
                         description="Fit the LuGre parameters (eq. 2) by simulation-error minimisation "
                         "over the estimator's compiled friction model, on sine-sweep or presliding logs; "
                         "the static part comes from --params.")
    add_common(pl, params_required=True)
    pl.add_argument("--fit", default="sigma0,sigma1_0,omega_sigma1", metavar="NAMES",
                    help="comma-separated LuGre parameters to fit (default: all three)")
    add_force(pl)
    pl.set_defaults(func=handler)


def handler(args) -> int:
    names = [n.strip() for n in args.fit.split(",") if n.strip()]
    with bar("fit lugre", unit="simulation") as tick:
        res = app.fit_lugre(args.logs, app.load_params_file(args.params), names, force=args.force, out=args.out,
                            report=args.report, say=say, progress=tick)
    return show(res, args.json)
