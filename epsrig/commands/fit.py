"""`epsrig fit friction|lugre|frf`: identification from logs (docs/explanation/identification.md).

    epsrig fit friction LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json]
                               [--per-log [--jobs N | --scheduler ADDRESS]]
    epsrig fit lugre LOG... --params P [--out PARAMS.toml] [--report DIR] [--json]
    epsrig fit frf LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json]

The work is `epsrig.app` (fit_friction, fit_friction_per_log, fit_lugre, fit_frf); this module parses
the options and prints the result. A written params file starts from `--params` (or
`config/eps.toml`), replaces what was fitted, records the provenance under `[fit.<what>]` and is
validated before it is written, so it is always a valid `--params` file.
"""

from __future__ import annotations

import sys

from epsrig import app
from epsrig.console import emit_json, say
from epsrig.errors import EpsrigError
from epsrig.progress import bar


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit the friction model, LuGre parameters or plant response from logs",
                       description="Offline identification from logs: the 2Q static friction map and "
                       "its eq. (3) linear approximation (friction), the LuGre dynamic parameters "
                       "(lugre), the plant frequency response and J_1m (frf).")
    fsub = p.add_subparsers(title="what", metavar="WHAT", parser_class=type(p))

    pf = fsub.add_parser("friction", help="2Q/4Q static map + eq. (3) six parameters with 95 %% CIs",
                         description="Fit the static friction map (paper Fig. 4) and its linear "
                         "approximation eq. (3) from constant-speed preload logs. Windows come from "
                         "procedure events, or from the signals alone for imported logs. Dynamic logs "
                         "(sweeps) are left out of the static map with a note. With preloads of both "
                         "signs the map has a signed load axis (4 quadrants, eq. 3 per quadrant) and the "
                         "motor torque-gain error is fitted against kr+/kr- (written as "
                         "mechanics.T_em_gain when it is determined and significant).")
    _common(pf)
    pf.add_argument("--per-log", action="store_true",
                    help="fit each log on its own (Dask tasks, in parallel over the cores) and print a table, "
                    "then the population: per parameter median and robust sigma (1.4826 MAD), the logs with a "
                    "robust z-score above 3.5 flagged (with --report: a plot of it)")
    pf.add_argument("--jobs", type=int, default=0, metavar="N",
                    help="worker processes of the local Dask cluster for --per-log (0: all cores; 1: no cluster)")
    pf.add_argument("--scheduler", metavar="ADDRESS",
                    help="--per-log on an existing Dask cluster (e.g. tcp://HOST:8786) instead of a local one; "
                    "its workers need epsrig and the logs under the same paths")
    pf.add_argument("--with", dest="with_effects", action="append", default=[], metavar="EFFECT",
                    help="add a model effect (see `epsrig effects`), fitted jointly with eq. (3); repeatable")
    pf.add_argument("--effect-file", action="append", default=[], metavar="FILE",
                    help="user-defined effects for --with (repeatable)")
    pf.add_argument("--keep-lugre", action="store_true",
                    help="with --with: keep the LuGre parameters and estimator settings of --params (default: "
                    "refit them with the effects on the logs among LOG that they were fitted on)")
    pf.add_argument("--map", dest="map_kind", choices=("auto", "2q"), default="auto",
                    help="auto: a 4-quadrant map (signed load axis) when the preloads have both signs, "
                    "else the 2Q map; 2q: always the 2Q map over |F_r| (default auto)")
    pf.add_argument("--no-torque-gain", dest="torque_gain", action="store_false",
                    help="report the motor torque-gain error (preloads of both signs) but do not write it "
                    "as mechanics.T_em_gain: the friction fit then absorbs it")
    _force(pf)
    pf.set_defaults(func=_friction)

    pl = fsub.add_parser("lugre", help="LuGre sigma0, sigma1_0, omega_sigma1 from dynamic logs",
                         description="Fit the LuGre parameters (eq. 2) by simulation-error minimisation "
                         "over the estimator's compiled friction model, on sine-sweep or presliding logs; "
                         "the static part comes from --params.")
    _common(pl, params_required=True)
    pl.add_argument("--fit", default="sigma0,sigma1_0,omega_sigma1", metavar="NAMES",
                    help="comma-separated LuGre parameters to fit (default: all three)")
    _force(pl)
    pl.set_defaults(func=_lugre)

    pq = fsub.add_parser("frf", help="plant frequency response (H1, coherence) and J_1m",
                         description="Frequency response of freq-response logs (H1 estimate and "
                         "coherence), compared with the 1-mass and 2-mass models, and a fit of J_1m.")
    _common(pq)
    pq.add_argument("--coh-min", type=float, default=0.9, metavar="COH",
                    help="least coherence of the frequencies the J_1m fit uses (default 0.9)")
    pq.set_defaults(func=_frf)

    def _no_what(args) -> int:
        p.print_help(sys.stderr)
        return 2

    p.set_defaults(func=_no_what)


def _force(p) -> None:
    p.add_argument("--force", action="store_true",
                   help="pool logs that the checks say come from different units (metadata, or for friction "
                   "a per-log eq. (3) fit outside the others' intervals): warn instead of stop; faulted and "
                   "unsuitable logs are left out all the same")


def _common(p, params_required: bool = False) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log(s); several logs of one unit are pooled")
    p.add_argument("--params", required=params_required, metavar="PARAMS",
                   help="EPS params file to start from " + (
                       "(required: the static friction comes from it, e.g. from `epsrig fit friction`)"
                       if params_required else "(default: eps.toml of the config, the paper's values)"))
    p.add_argument("--out", metavar="PARAMS", help="write the fitted params file here")
    p.add_argument("--report", metavar="DIR", help="write PNG plots and report.html here")
    p.add_argument("--json", action="store_true", help="the result as one JSON document on stdout")


def _friction(args) -> int:
    if args.scheduler and not args.per_log:
        raise EpsrigError("--scheduler runs the fits of --per-log on a cluster: add --per-log")
    if args.jobs < 0:
        raise EpsrigError(f"--jobs {args.jobs}: give a number of worker processes, or 0 for all cores")
    if args.per_log:
        params = app.load_params_file(args.params)
        app.check_effects(args.with_effects, args.effect_file)
        res = app.fit_friction_per_log(args.logs, params, jobs=args.jobs, scheduler=args.scheduler, out=args.out,
                                       report=args.report)
        _show(res, args.json)
        failure = res.failure()
        if failure is not None:
            raise failure
        return 0
    res = app.fit_friction(args.logs, args.params, with_effects=args.with_effects, effect_files=args.effect_file,
                           keep_lugre=args.keep_lugre, torque_gain=args.torque_gain, map_kind=args.map_kind,
                           force=args.force, out=args.out, report=args.report, quiet=args.json, say=say)
    return _show(res, args.json)


def _lugre(args) -> int:
    names = [n.strip() for n in args.fit.split(",") if n.strip()]
    with bar("fit lugre", unit="simulation") as tick:
        res = app.fit_lugre(args.logs, app.load_params_file(args.params), names, force=args.force, out=args.out,
                            report=args.report, say=say, progress=tick)
    return _show(res, args.json)


def _frf(args) -> int:
    res = app.fit_frf(args.logs, app.load_params_file(args.params), coh_min=args.coh_min, out=args.out,
                      report=args.report)
    return _show(res, args.json)


def _show(res, as_json: bool) -> int:
    """The result as the one JSON document on stdout, or its text on stderr."""
    if as_json:
        emit_json(res.to_json())
    else:
        for line in res.lines():
            say(line)
    return 0
