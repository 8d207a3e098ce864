"""`epsrig demo [--out DIR]`: the whole issue-7 story on the simulated rig with a hidden effect.

preload-id -> fit (eq. 3) -> sine-sweep with the estimator online (live view) -> compare -> diagnose
(names the effect) -> fit with it -> sine-sweep again with the new params -> before/after table.
Every step calls the real pipeline (procedure engine, `fit friction`, compare, diagnose); the hidden
effect is drawn at random (seeded) and revealed only at the end.
"""

from __future__ import annotations

import random

#: effects the preload-id + sine-sweep pair reveals (see docs/explanation/diagnosis.md)
DEMO_EFFECTS = ("rotor_angle_ripple", "load_quadratic", "inertia_error", "position_friction", "signal_delay",
                "torque_offset")
PRELOAD = {"preloads": "[0.0, 1500.0, 3000.0]", "omega_rot": "[2.0, 5.0, 20.0]", "reps": "1",
           "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"}
SWEEP = {"T_sweep": "8.0", "t_fade": "0.5", "t_pre": "0.5", "t_post": "0.5"}
EXTRA = {"position_friction": {"omega_rot": "[5.0, 40.0]", "t_measure": "1.5"}}


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="the whole story on the simulated rig with a hidden effect (< 3 min)",
                       description="Run preload-id, fit, a sine sweep with the online estimator, compare, "
                                   "diagnose, fit with the named effect and sweep again, on the simulated "
                                   "rig with a hidden effect that is revealed at the end.")
    p.add_argument("--out", metavar="DIR", help="folder for logs, params files and reports (default logs/demo-<time>)")
    p.add_argument("--seed", type=int, default=None, help="seed of the effect draw and of the rig")
    p.add_argument("--effect", default=None, help=f"hide this effect instead of a random one of {', '.join(DEMO_EFFECTS)}")
    p.add_argument("--no-live", action="store_true", help="no rerun live view")
    p.set_defaults(func=handler)


def handler(args) -> int:
    import time
    from pathlib import Path

    from epsrig.cli import say
    from epsrig.config import logs_dir

    t_start = time.monotonic()
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(1000)
    rng = random.Random(seed)
    hidden = args.effect or rng.choice(DEMO_EFFECTS)
    out = Path(args.out) if args.out else logs_dir() / time.strftime("demo-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    rig_sets = [f"rig.sim.effects.{hidden}.enabled=true", f"seed={seed}"]
    live = not args.no_live

    def run(proc, kv, name, params=None, live_view=False):
        return _run(out, rig_sets, proc, kv, name, params, live_view)

    say(f"epsrig demo: simulated rig with one hidden effect (seed {seed}); output in {out}")
    pre = run("preload-id", {**PRELOAD, **EXTRA.get(hidden, {})}, "1-preload-id")
    base_path, P_base = _fit_base(pre, out)
    sw1 = run("sine-sweep", SWEEP, "2-sine-sweep", params=str(base_path), live_view=live)
    rep1 = _report_before(pre, sw1, P_base, out)
    logs, verdict = _diagnose(pre, sw1, P_base)
    fixed_path, P_fixed = _fit_fixed(logs, P_base, verdict, out)
    sw2 = run("sine-sweep", SWEEP, "3-sine-sweep-fixed", params=str(fixed_path), live_view=live)
    rep2 = _report_after(pre, sw1, sw2, P_base, P_fixed, out)
    say(f"\nthe hidden effect was: {hidden}; diagnose said: {verdict} "
        f"({'right' if verdict == hidden else 'wrong'})")
    say(f"logs: {out}/*.mcap\nreports: {rep1}\n         {rep2}\nparams: {base_path}, {fixed_path}")
    say(f"demo took {time.monotonic() - t_start:.0f} s")
    return 0 if verdict == hidden else 1


def _run(out, rig_sets: list[str], proc: str, kv: dict, name: str, params=None, live_view=False) -> str:
    """One procedure run on the simulated rig with the hidden effect; the log's path."""
    from epsrig.cli import say
    from epsrig.errors import EpsrigError
    from procedures.session import run_procedure

    sets = [f"{k}={v}" for k, v in kv.items()] + rig_sets
    say(f"\n== epsrig run {proc} ({name})")
    res = run_procedure(proc, sets=sets, path=out / f"{name}.mcap", live=live_view, progress=None,
                        params_path=params)
    if res.code != 0:
        raise EpsrigError(f"demo: {proc} did not complete: {res.reason}")
    return str(res.path)


def _fit_base(pre: str, out):
    """Friction of eq. (3) from the preload-id run: the baseline params file and its params."""
    from epsrig.cli import say
    from epsrig.commands.fit import base_params, fit_friction_logs, write_params
    from epsrig.errors import EpsrigError
    from estimator.params import load_params
    from identification.effect_fit import fit_effects, prepare_log

    say("\n== epsrig fit friction (eq. 3 from the constant-speed windows)")
    p0 = base_params(None)
    base_path = out / "base.toml"
    try:
        ctx = fit_friction_logs([pre], p0, quiet=True)
        write_params(base_path, ctx["params_doc"])
        for k, v in ctx["doc"]["params"].items():
            say(f"  {k:7s} = {v:.4e}")
    except EpsrigError as e:  # the windows of a strongly disturbed run may not pass the static fit
        say(f"  static-window fit failed ({e}); using the sliding-sample fit of eq. (3) instead")
        newp, _ = fit_effects([prepare_log(pre, p0)], p0, [])
        write_params(base_path, newp.model_dump())
    return base_path, load_params(base_path)


def _report_before(pre: str, sw1: str, P_base, out):
    """Compare report of the baseline params; prints the worst regimes of each log."""
    from pathlib import Path

    from epsrig.cli import say
    from identification import compare as C

    say("\n== epsrig compare (baseline)")
    doc = C.compare([pre, sw1], [("base.toml", P_base)])
    rep1 = C.write_report(doc, out / "report-before")
    for L in doc["logs"]:
        m = L["models"][0]
        top = sorted(m["slices"]["friction"], key=lambda s: -s["share"] / max(s["fraction_of_time"], 1e-9))[:3]
        say(f"  {Path(L['log']).name}: friction rmse {m['friction']['rmse']:.4f} Nm, rack force rms "
            f"{m['rack_force']['rmse']:.1f} N; worst regimes: " +
            "; ".join(f"{s['regime']} {s['slice']} ({100 * s['share']:.0f} % of error in "
                      f"{100 * s['fraction_of_time']:.0f} % of time)" for s in top))
    return rep1


def _diagnose(pre: str, sw1: str, P_base):
    """The effect diagnose names from both runs: (the read logs, the verdict)."""
    from epsrig.cli import say
    from identification.diagnose import diagnose
    from identification.effect_fit import prepare_log

    say("\n== epsrig diagnose")
    logs = [prepare_log(pre, P_base), prepare_log(sw1, P_base)]
    dg = diagnose(logs, P_base)
    for r in dg["effects"][:4]:
        say(f"  {r['name']:20s} removes {100 * r['error_reduction']:5.1f} % held-out (p = {r['p_value']:.2g})"
            f"{'  significant' if r['significant'] else ''}")
    say(f"  verdict: {dg['verdict']}\n  {dg['explanation']}")
    return logs, dg["verdict"]


def _fit_fixed(logs, P_base, verdict: str, out):
    """The params refitted with the named effect (the baseline when none was named)."""
    from epsrig.cli import say
    from epsrig.commands.fit import write_params
    from estimator.params import load_params
    from identification.effect_fit import fit_effects

    fixed_path = out / "fixed.toml"
    if verdict != "none":
        say(f"\n== epsrig fit friction --with {verdict}")
        newp, fr = fit_effects(logs, P_base, [verdict])
        write_params(fixed_path, newp.model_dump())
        say("  " + ", ".join(f"{k} = {v:.4g}" for k, v in fr.effect_params[verdict].items()))
    else:
        write_params(fixed_path, P_base.model_dump())
    return fixed_path, load_params(fixed_path)


def _report_after(pre: str, sw1: str, sw2: str, P_base, P_fixed, out):
    """Compare report of both params files and the before/after table (with the online estimate)."""
    from epsrig.cli import say
    from identification import compare as C

    say("\n== epsrig compare --params base.toml --params fixed.toml")
    doc2 = C.compare([pre, sw2], [("base.toml", P_base), ("fixed.toml", P_fixed)])
    rep2 = C.write_report(doc2, out / "report-after")
    online = {}
    for name, path in (("base.toml", sw1), ("fixed.toml", sw2)):
        online[name] = _online_rms(path)
    say(f"\n{'log':24s} {'params':11s} {'friction RMSE (Nm)':>19s} {'rack-force RMS (N)':>19s} {'online F_r_hat (N)':>19s}")
    for r in doc2["summary"]:
        on = online.get(r["params"]) if r["log"].startswith("3-") else None
        if r["log"].startswith("3-") and r["params"] == "base.toml":
            on = online["base.toml"]
            note = " (run 2)"
        else:
            note = ""
        say(f"{r['log']:24s} {r['params']:11s} {r['friction_rmse']:19.4f} {r['rack_force_rmse']:19.1f} "
            f"{(f'{on:.1f}' + note) if on is not None else '':>19s}")
    return rep2


def _online_rms(path: str) -> float | None:
    """RMS of the online F_r_hat (logged on /estimator) against F_r."""
    import numpy as np

    from epsrig.log import LogReader

    r = LogReader(path)
    try:
        s = r.signals(["F_r", "F_r_hat"])
    except Exception:  # noqa: BLE001 - a log without /estimator
        return None
    e = np.asarray(s["F_r"], float) - np.asarray(s["F_r_hat"], float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if len(e) else None
