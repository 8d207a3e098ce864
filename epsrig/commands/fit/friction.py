"""`epsrig fit friction LOG...`: the static friction map and eq. (3), or one fit per log."""

from __future__ import annotations

from epsrig import app
from epsrig.console import say
from epsrig.errors import EpsrigError

from ._shared import add_common, add_force, show


def add(fsub) -> None:
    pf = fsub.add_parser("friction", help="2Q/4Q static map + eq. (3) six parameters with 95 %% CIs",
                         description="Fit the static friction map (paper Fig. 4) and its linear "
                         "approximation eq. (3) from constant-speed preload logs. Windows come from "
                         "procedure events, or from the signals alone for imported logs. Dynamic logs "
                         "(sweeps) are left out of the static map with a note. With preloads of both "
                         "signs the map has a signed load axis (4 quadrants, eq. 3 per quadrant) and the "
                         "motor torque-gain error is fitted against kr+/kr- (written as "
                         "mechanics.T_em_gain when it is determined and significant).")
    add_common(pf)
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
    add_force(pf)
    pf.set_defaults(func=handler)


def handler(args) -> int:
    if args.scheduler and not args.per_log:
        raise EpsrigError("--scheduler runs the fits of --per-log on a cluster: add --per-log")
    if args.jobs < 0:
        raise EpsrigError(f"--jobs {args.jobs}: give a number of worker processes, or 0 for all cores")
    if args.per_log:
        params = app.load_params_file(args.params)
        app.check_effects(args.with_effects, args.effect_file)
        res = app.fit_friction_per_log(args.logs, params, jobs=args.jobs, scheduler=args.scheduler, out=args.out,
                                       report=args.report)
        show(res, args.json)
        failure = res.failure()
        if failure is not None:
            raise failure
        return 0
    res = app.fit_friction(args.logs, args.params, with_effects=args.with_effects, effect_files=args.effect_file,
                           keep_lugre=args.keep_lugre, torque_gain=args.torque_gain, map_kind=args.map_kind,
                           force=args.force, out=args.out, report=args.report, quiet=args.json, say=say)
    return show(res, args.json)
