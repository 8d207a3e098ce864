"""`epsrig compare LOG... --params P [--params P2] [--report DIR] [--json]`."""

from __future__ import annotations

from epsrig.commands._model_args import add_model_args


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
    from epsrig.cli import emit_json, say
    from epsrig.config import resolve
    from epsrig.progress import bar
    from estimator.params import load_params
    from identification import compare as C
    from identification.pooling import check_pool

    plist = [(str(resolve(p)), load_params(p)) for p in args.params]
    logs, left_out, _ = check_pool(args.logs, "compare", args.force, say)  # one unit, no faulted run
    with bar("compare", total=len(logs) * len(plist), unit="comparison") as tick:
        doc = C.compare(logs, plist, ecu_delay=args.ecu_delay, progress=tick)
    doc["left_out"] = left_out
    if args.report:
        say(f"report: {C.write_report(doc, args.report)}")
    if args.json:
        emit_json(C.strip_series(doc))
        return 0
    say(f"{'log':28s} {'params':24s} {'T_f rmse':>10s} {'fit %':>7s} {'F_r rmse':>9s} {'fit %':>7s} {'max':>8s}")
    for r in doc["summary"]:
        say(f"{r['log'][:28]:28s} {r['params'][-24:]:24s} {r['friction_rmse']:10.4f} {r['friction_fit_pct']:7.1f} "
            f"{r['rack_force_rmse']:9.1f} {r['rack_force_fit_pct']:7.1f} {r['rack_force_max_abs']:8.1f}")
    for L in doc["logs"]:
        m = L["models"][0]
        top = C.failing_slices(m["slices"]["friction"])
        say(f"\n{L['log']}: where the friction model fails ({m['params']})")
        for s in top:
            say(f"  {s['regime']:28s} {s['slice']:22s} rmse {s['rmse']:.4f} Nm  {100 * s['share']:5.1f} % of error "
                f"in {100 * s['fraction_of_time']:5.1f} % of time  (p {s['p']:.3f})")
        if not top:
            say(f"  no regime stands out beyond what a time-shifted residual shows (p >= {C.SLICE_P})")
        a = m["rotor_angle"]
        if a and a["from"] != "params":
            say(f"  rotor angle: best order {a['order']} of {a['searched']} explains {100 * a['share']:.1f} % "
                f"(p {a['p']:.3f} with the search{'' if a['from'] else '; no phase slices'})")
        w = m["whiteness"]["friction"]
        say(f"  residual ACF: {100 * w['acf_outside']:.0f} % of lags outside the 99 % band; its own past "
            f"predicts {100 * w['predictable']:.0f} % of it")
    return 0
