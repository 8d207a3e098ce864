"""`epsrig estimate LOG... --params P [--no-fc] [--smoother] [--json] [--out PATH]`: the rack-force
estimator of paper Fig. 8 run offline over each log."""

from __future__ import annotations

import argparse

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


def _errors(F_hat, F_r):
    import numpy as np

    ok = np.isfinite(F_hat) & np.isfinite(F_r)
    if ok.sum() == 0:
        return None
    e = F_hat[ok] - F_r[ok]
    rmse = float(np.sqrt(np.mean(e * e)))
    ref = float(np.sqrt(np.mean(F_r[ok] ** 2)))
    return {"rmse": rmse, "rmse_rel_rms": rmse / ref if ref > 0 else None, "max_abs": float(np.max(np.abs(e)))}


def handler(args) -> int:
    from epsrig.cli import emit_json, say
    from epsrig.commands._outputs import per_log_outputs
    from epsrig.config import resolve
    from estimator.params import load_params

    params_path = resolve(args.params)
    params = load_params(params_path, args.sets or None)
    outs = per_log_outputs(args.logs, args.out, "-estimate.mcap", "est/{stem}.mcap")
    docs = []
    for log, out in zip(args.logs, outs, strict=True):
        doc = _estimate_one(log, params, params_path, args, out)
        docs.append(doc)
        if not args.json:
            _say_one(doc, args, say, several=len(args.logs) > 1)
    if args.json:
        emit_json(docs[0] if len(docs) == 1 else docs)
    return 0


def _say_one(doc: dict, args, say, several: bool) -> None:
    head = f"{doc['log']}: " if several else ""
    if doc.get("rmse") is not None:
        say(f"{head}F_r_hat vs F_r: rmse {doc['rmse']:.1f} N, rmse/RMS(F_r) {doc['rmse_rel_rms']:.3f}, "
            f"max |err| {doc['max_abs']:.1f} N ({'with' if doc['fc'] else 'without'} FC)")
        if "smoother" in doc:
            say(f"{head}RTS smoother: rmse {doc['smoother']['rmse']:.1f} N; causal / smoother "
                f"{doc.get('causal_to_smoother', float('nan')):.2f}")
    if "out" in doc:
        say(f"wrote {doc['out']}")


def _estimate_one(log: str, params, params_path, args, out) -> dict:
    """The estimate over one log: the JSON document (and the --out log when `out`)."""
    import numpy as np

    from epsrig.cli import say
    from epsrig.errors import EpsrigError
    from epsrig.log import LogReader
    from estimator.effects import estimate_with_effects, log_effect_signals

    r = LogReader(log)
    names = set(r.signal_names())
    need = ["T_sen", "T_em", "omega_rot", "phi_rot"]
    missing = [n for n in need if n not in names]
    if missing:
        raise EpsrigError(f"{log}: signal {missing[0]} missing (the estimator needs {', '.join(need)})")
    have_F = "F_r" in names
    sig = log_effect_signals(r)  # every signal an effect may use (x_r, temp, ...), as online
    t = sig["t"]
    if t.size < 2:
        raise EpsrigError(f"{log}: fewer than 2 samples on /signals")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise EpsrigError(f"{log}: time stamps on /signals do not increase")
    fs = 1.0 / dt
    if abs(fs / params.estimator.fs - 1.0) < 1e-3:  # time-stamp rounding: use the configured rate
        fs = params.estimator.fs
    fc = not args.no_fc
    res = estimate_with_effects(params, sig, fc, fs=fs, smoother=args.smoother)  # no effects: E's kernel alone

    doc: dict = {"log": str(log), "params": str(params_path), "fc": fc, "n": int(t.size),
                 "fs": fs, "duration": float(t[-1] - t[0])}
    if have_F:
        F_r = np.asarray(sig["F_r"], float)
        err = _errors(res["F_r_hat"], F_r)
        if err:
            doc.update(err)
        if args.smoother:
            es = _errors(res["F_r_smooth"], F_r)
            if es:
                doc["smoother"] = es
                if es["rmse"] > 0 and err:
                    doc["causal_to_smoother"] = err["rmse"] / es["rmse"]
    else:
        doc.update({"rmse": None, "rmse_rel_rms": None, "max_abs": None})
        say(f"{log}: no F_r signal - estimate written without error figures")
    if out is not None:
        _write_estimate(out, log, params, fc, sig, res, need, args.smoother)
        doc["out"] = str(out)
    return doc


def _write_estimate(out, log, params, fc: bool, sig: dict, res: dict, need: list[str], smoother: bool) -> None:
    import numpy as np

    from epsrig.log import LogWriter

    cols = ["F_r_hat", "T_f_hat", "F_r_raw", "T_f_model", "z", "T_1m", "limiter", "k0_pos", "k0_neg"]
    if smoother:
        cols.append("F_r_smooth")
    meta = {"procedure": "estimate", "source_log": str(log), "model_params": params.model_dump(),
            "estimate_fc": fc}
    t = sig["t"]
    with LogWriter(out, metadata=meta) as w:
        sig_names = [n for n in need + ["F_r"] if n in sig]
        w.add_signals("/signals", sig_names)
        w.write_block("/signals", t, np.column_stack([sig[n] for n in sig_names]))
        w.add_signals("/estimator", cols)
        w.write_block("/estimator", t, np.column_stack([res[c] for c in cols]))
