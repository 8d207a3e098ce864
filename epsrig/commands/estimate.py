"""`epsrig estimate LOG... --params P [--no-fc] [--smoother] [--json] [--out PATH]`: the rack-force
estimator of paper Fig. 8 run offline over each log."""

from __future__ import annotations

import argparse

from epsrig import app
from epsrig.console import emit_json, say

DESCRIPTION = """\
Run the rack-force estimator (LuGre friction compensation + dead zone + limiter + linear
disturbance observer + output filter + time sync, paper Fig. 8) over the decoded signals of each
log (T_sen, T_em, omega_rot, phi_rot, and what the params' effects use: x_r, temp, ...), exactly as
it runs online. With F_r in the log, the estimate is compared with the load cell: --json prints
{"log", "rmse", "rmse_rel_rms", "max_abs", ...} (N; rmse_rel_rms = rmse / RMS of F_r, the share of
the load it misses); with several logs a JSON list of these documents, one per log in the order
given. --smoother adds the RTS smoother on the same extended model (the non-causal reference).
--out writes a log with /signals (the input signals) and /estimator (F_r_hat, T_f_hat, ...); with
several logs --out is a folder (DIR/ gets LOG-estimate.mcap per log) or a pattern with {stem}.

examples:
  epsrig estimate logs/sine-sweep.mcap --params config/eps.toml --json
  epsrig estimate unit-a/*-sine-sweep.mcap --params fitted.toml
  epsrig estimate logs/step.mcap --params fitted.toml --no-fc --out logs/step-nofc.mcap
  epsrig estimate a.mcap b.mcap --params fitted.toml --out est/{stem}-fc.mcap
  epsrig estimate logs/sine-sweep.mcap --params config/eps.toml --smoother --set estimator.q_dF=1e10
"""


def add_parser(sub) -> None:
    p = sub.add_parser("estimate", help="offline rack-force estimate over logs (paper Fig. 8), one result each",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="MCAP log(s) with T_sen, T_em, omega_rot, phi_rot (F_r for the error figures)")
    p.add_argument("--params", required=True, metavar="PARAMS.toml",
                   help="EPS params file (config/eps.toml or one from `epsrig fit`)")
    p.add_argument("--no-fc", action="store_true", help="without friction compensation (T_f_hat = 0)")
    p.add_argument("--smoother", action="store_true", help="also run the RTS smoother (non-causal reference)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document on stdout (several logs: a list, one document per log)")
    p.add_argument("--out", metavar="PATH",
                   help="write the estimate to this MCAP log; several logs: a folder (DIR/ gets "
                   "LOG-estimate.mcap) or a pattern with {stem}, e.g. est/{stem}.mcap")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a params key, e.g. estimator.q_dF=1e10 (repeatable)")
    p.set_defaults(func=handler)


def handler(args) -> int:
    several = len(args.logs) > 1

    def show(r) -> None:
        for line in [] if args.json else r.lines(several):
            say(line)

    results = app.estimate_logs(args.logs, args.params, fc=not args.no_fc, smoother=args.smoother,
                                out=args.out, sets=args.sets, each=show)
    if args.json:
        docs = [r.to_json() for r in results]
        emit_json(docs[0] if len(docs) == 1 else docs)
    return 0
