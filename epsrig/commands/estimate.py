"""`epsrig estimate LOG --params P [--no-fc] [--smoother] [--json] [--out LOG.mcap]`: the rack-force
estimator of paper Fig. 8 run offline over a log."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Run the rack-force estimator (LuGre friction compensation + dead zone + limiter + linear
disturbance observer + output filter + time sync, paper Fig. 8) over the decoded signals of a log
(T_sen, T_em, omega_rot, phi_rot, and what the params' effects use: x_r, temp, ...), exactly as it
runs online. With F_r in the log, the estimate is compared with the load cell: --json prints
{"rmse", "rmse_rel_rms", "max_abs"} (N; rmse_rel_rms = rmse / RMS of F_r, the share of the load it
misses). --smoother adds the RTS smoother on the same extended model (the non-causal reference).
--out writes a log with /signals (the input signals) and /estimator (F_r_hat, T_f_hat, ...).

examples:
  epsrig estimate logs/sine-sweep.mcap --params config/eps.toml --json
  epsrig estimate logs/step.mcap --params fitted.toml --no-fc --out logs/step-nofc.mcap
  epsrig estimate logs/sine-sweep.mcap --params config/eps.toml --smoother --set estimator.q_dF=1e10
"""


def add_parser(sub) -> None:
    p = sub.add_parser("estimate", help="offline rack-force estimate over a log (paper Fig. 8)",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="MCAP log with T_sen, T_em, omega_rot, phi_rot (F_r for the error figures)")
    p.add_argument("--params", required=True, help="EPS params file (config/eps.toml or one from `epsrig fit`)")
    p.add_argument("--no-fc", action="store_true", help="without friction compensation (T_f_hat = 0)")
    p.add_argument("--smoother", action="store_true", help="also run the RTS smoother (non-causal reference)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--out", help="write the estimate to this MCAP log")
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
    from pathlib import Path

    import numpy as np

    from epsrig.cli import emit_json, say
    from epsrig.config import resolve
    from epsrig.errors import EpsrigError
    from epsrig.log import LogReader
    from estimator.effects import estimate_with_effects, log_effect_signals
    from estimator.params import load_params

    params_path = resolve(args.params)
    params = load_params(params_path, args.sets or None)
    r = LogReader(args.log)
    names = set(r.signal_names())
    need = ["T_sen", "T_em", "omega_rot", "phi_rot"]
    missing = [n for n in need if n not in names]
    if missing:
        raise EpsrigError(f"{args.log}: signal {missing[0]} missing (the estimator needs {', '.join(need)})")
    have_F = "F_r" in names
    sig = log_effect_signals(r)  # every signal an effect may use (x_r, temp, ...), as online
    t = sig["t"]
    if t.size < 2:
        raise EpsrigError(f"{args.log}: fewer than 2 samples on /signals")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise EpsrigError(f"{args.log}: time stamps on /signals do not increase")
    fs = 1.0 / dt
    if abs(fs / params.estimator.fs - 1.0) < 1e-3:  # time-stamp rounding: use the configured rate
        fs = params.estimator.fs
    fc = not args.no_fc
    out = estimate_with_effects(params, sig, fc, fs=fs, smoother=args.smoother)  # no effects: E's kernel alone

    doc: dict = {"log": str(args.log), "params": str(params_path), "fc": fc, "n": int(t.size),
                 "fs": fs, "duration": float(t[-1] - t[0])}
    if have_F:
        F_r = np.asarray(sig["F_r"], float)
        err = _errors(out["F_r_hat"], F_r)
        if err:
            doc.update(err)
        if args.smoother:
            es = _errors(out["F_r_smooth"], F_r)
            if es:
                doc["smoother"] = es
                if es["rmse"] > 0 and err:
                    doc["causal_to_smoother"] = err["rmse"] / es["rmse"]
    else:
        doc.update({"rmse": None, "rmse_rel_rms": None, "max_abs": None})
        say(f"{args.log}: no F_r signal - estimate written without error figures")

    if args.out:
        from epsrig.log import LogWriter

        cols = ["F_r_hat", "T_f_hat", "F_r_raw", "T_f_model", "z", "T_1m", "limiter", "k0_pos", "k0_neg"]
        if args.smoother:
            cols.append("F_r_smooth")
        meta = {"procedure": "estimate", "source_log": str(args.log), "model_params": params.model_dump(),
                "estimate_fc": fc}
        with LogWriter(Path(args.out), metadata=meta) as w:
            sig_names = [n for n in need + ["F_r"] if n in sig]
            w.add_signals("/signals", sig_names)
            w.write_block("/signals", t, np.column_stack([sig[n] for n in sig_names]))
            w.add_signals("/estimator", cols)
            w.write_block("/estimator", t, np.column_stack([out[c] for c in cols]))
        doc["out"] = str(args.out)

    if args.json:
        emit_json(doc)
    else:
        if have_F and "rmse" in doc and doc["rmse"] is not None:
            line = (f"F_r_hat vs F_r: rmse {doc['rmse']:.1f} N, rmse/RMS(F_r) {doc['rmse_rel_rms']:.3f}, "
                    f"max |err| {doc['max_abs']:.1f} N ({'with' if fc else 'without'} FC)")
            say(line)
            if "smoother" in doc:
                say(f"RTS smoother: rmse {doc['smoother']['rmse']:.1f} N; causal / smoother "
                    f"{doc.get('causal_to_smoother', float('nan')):.2f}")
        if args.out:
            say(f"wrote {args.out}")
    return 0
