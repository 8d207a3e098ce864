"""`epsrig diagnose LOG... --params P [--effect-file F] [--report DIR] [--json]`."""

from __future__ import annotations

from epsrig.commands._model_args import add_model_args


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
    from epsrig.cli import emit_json, say
    from epsrig.progress import bar
    from estimator.params import load_params
    from identification import effect_fit, experiment_design
    from identification.diagnose import diagnose
    from identification.pooling import check_pool, recording_rig

    params = load_params(args.params)
    paths, left_out, facts = check_pool(args.logs, "diagnose", args.force, say)  # one unit, no faulted run
    logs = [effect_fit.prepare_log(p, params, ecu_delay=args.ecu_delay) for p in paths]
    with bar("diagnose", unit="model") as tick:
        doc = diagnose(logs, params, effect_files=args.effect_file, progress=tick)
    doc["left_out"] = left_out
    recorded = recording_rig([f.metadata for f in facts])
    rig = args.rig or recorded or "lab"
    doc.update(experiment_design.advise(doc, logs, params, effect_files=args.effect_file, rig=rig))
    if args.report:
        from identification.diagnose import write_report

        doc["report"] = str(write_report(doc, logs, args.report))
        say(f"report: {doc['report']}")
    doc.pop("_residual", None)
    if args.json:
        emit_json(doc)
        return 0
    say(f"baseline held-out residual RMS {doc['baseline']['rmse']:.4f} Nm (rmse/std {doc['baseline']['rmse_rel_std']:.3f})")
    say(f"{'effect':22s} {'reduction':>9s} {'p':>9s} named  why not")
    for r in doc["effects"]:
        say(f"{r['name']:22s} {100 * r['error_reduction']:8.1f}% {r['p_value']:9.2g} {'yes' if r['named'] else 'no ':5s}"
            f"  {'; '.join(r['why_not'])}")
    ps = doc.get("pair_stage")
    if ps and ps["named"]:
        a, b = ps["named"]
        t = next(t for t in ps["tried"] if t["pair"] == ps["named"])
        g = t["given_other"]
        say(f"pair stage: {a} + {b} named together: jointly p = {t['p_value']:.2g} < {ps['level']:.2g} "
            f"({ps['pairs_of_all']} pairs); {a} given {b} p = {g[a]['p_value']:.2g}, "
            f"{b} given {a} p = {g[b]['p_value']:.2g}")
    say("signals: " + ", ".join(f"{s['name']} {100 * s['explained']:.0f}%" for s in doc["signals"][:6]))
    say(f"verdict: {doc['verdict']}" + (f" (named in order: {', '.join(doc['effects_named'])})"
                                        if len(doc["effects_named"]) > 1 else ""))
    say(doc["explanation"])
    for c in doc["cautions"]:
        say(f"caution: {c}")
    pt = doc.get("pointer")
    if pt:
        say(pt["text"])
        say("  signal (residual/u beyond |omega|)  explained  no-effect level  sign")
        for s in pt["ranking"][:8]:
            say(f"  {s['signal']:34s} {100 * s['explained']:8.1f}% {100 * s['no_effect_level']:10.1f}%  {s['sign']:>5s}")
    for line in experiment_design.text_lines(doc):
        say(line)
    if args.rig is None and recorded is None and doc.get("next_experiments"):
        say("note: these logs do not say which rig recorded them: the suggested runs name the lab rig "
            "(`--rig lab`, config rig.lab.toml); --rig names another")
    return 0
