"""Investigate: the identification loop as one call (`epsrig investigate --rig sim|lab`).

standard pair (preload-id + sine-sweep) -> fit eq. (3) on the preload-id and LuGre on the sweep (the
README's `fit friction` + `fit lugre`) -> diagnose (what it names, what it cannot
tell, `next_experiments`) -> run the suggested experiments (asking before each on a real rig) ->
diagnose all logs together -> refit with the named effects (LuGre again with them, as `fit friction
--with` does) -> validate on a fresh sine sweep -> one
HTML report with the before/after table and the chain of evidence (which log showed what).
"""

from __future__ import annotations

import html
import time
from dataclasses import dataclass, field
from pathlib import Path

from epsrig.config import logs_dir
from epsrig.console import say
from epsrig.errors import EpsrigError
from estimator.effects import library
from estimator.params import load_params
from identification.compare import compare_one
from identification.effect_data import prepare_log
from identification.effect_fit import fit_effects
from identification.experiment_design import text_lines
from identification.lugre_fit import LUGRE_NAMES
from identification.report import Report, pyplot
from procedures.session import load_rig, run_procedure

from ._diagnose import DiagnoseResult, diagnose_data
from ._effects import refit_with
from ._friction import fit_friction_logs
from ._lugre import fit_lugre_logs
from ._params import load_params_file, write_params

#: short standard pair for `--quick` (the simulated rig: the whole loop in a few minutes)
QUICK_PAIR = {
    "preload-id": {"preloads": "[0.0, 1500.0, 3000.0]", "omega_rot": "[2.0, 5.0, 20.0]", "reps": "1",
                   "t_settle": "0.2", "t_measure": "0.4", "t_return": "1.0"},
    "sine-sweep": {"T_sweep": "8.0", "t_fade": "0.5", "t_pre": "0.5", "t_post": "0.5"},
}


@dataclass
class Investigation:
    """What the loop found: the logs, the diagnoses and the evidence chain."""

    out: Path
    logs: list[str] = field(default_factory=list)
    evidence: list[dict] = field(default_factory=list)
    before: DiagnoseResult | None = None
    after: DiagnoseResult | None = None
    named: list[str] = field(default_factory=list)
    table: list[dict] = field(default_factory=list)
    report: Path | None = None
    seconds: float = 0.0


def investigate(rig: str = "sim", *, sets=(), out=None, seed: int = 0, quick: bool = False, yes: bool = False,
                max_experiments: int = 4, ask=None, live: bool = False) -> Investigation:
    """The whole loop (module docstring); `ask(question) -> bool` confirms each suggested experiment on
    a real rig (default: the terminal; `yes` skips it)."""
    t0 = time.monotonic()
    inv = Investigation(Path(out) if out else logs_dir() / time.strftime("investigate-%Y%m%d-%H%M%S"))
    inv.out.mkdir(parents=True, exist_ok=True)
    sim = load_rig(rig).kind == "sim"
    runner = _Runner(inv, rig, list(sets), seed, live)
    say(f"epsrig investigate on rig '{rig}'; output in {inv.out}")
    pre = runner.run("preload-id", QUICK_PAIR["preload-id"] if quick else {}, "standard pair")
    sweep = runner.run("sine-sweep", QUICK_PAIR["sine-sweep"] if quick else {}, "standard pair")
    base_path, P_base = _fit_base(pre, sweep, inv.out)
    inv.before = _diagnose(inv, [pre, sweep], P_base, rig, quick, "standard pair")
    for i, s in enumerate(inv.before.advice["next_experiments"][:max_experiments]):
        if not (yes or sim) and not (ask or _ask)(f"run {s['command']}  (separates {', '.join(s['separates'])})?"):
            inv.evidence.append({"step": "skipped", "log": "", "showed": f"{s['command']} (not confirmed)"})
            continue
        runner.run(s["procedure"], s["params"], f"suggested: separates {', '.join(s['separates'])}",
                   name=f"{3 + i}-{s['procedure']}")
    inv.after = _diagnose(inv, list(inv.logs), P_base, rig, quick, "all logs")
    inv.named = inv.after.named
    _attribute(inv)
    fixed_path, P_fixed = _refit(inv, P_base)
    fresh = runner.run("sine-sweep", QUICK_PAIR["sine-sweep"] if quick else {}, "validation (fresh sweep)",
                       name="9-fresh-sine-sweep", params_path=str(fixed_path), record=False)
    inv.table = _validate(fresh, P_base, P_fixed, _refit_plain(inv, P_base))
    for r in inv.table:
        say(f"  {r['params']:15s} rack force RMS {r['rack_force_rmse']:7.1f} N, friction RMSE "
            f"{r['friction_rmse']:.4f} Nm on the fresh sweep")
    inv.seconds = time.monotonic() - t0
    inv.report = write_report(inv, base_path, fixed_path)
    return inv


def _ask(question: str) -> bool:
    try:
        return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")
    except EOFError:
        return False


class _Runner:
    """Runs procedures through the session (as `epsrig run` does) and records each log."""

    def __init__(self, inv: Investigation, rig: str, sets: list[str], seed: int, live: bool):
        self.inv, self.rig, self.sets, self.seed, self.live = inv, rig, sets, seed, live
        self.n = 0

    def run(self, proc: str, params: dict[str, str], why: str, name: str | None = None, params_path=None,
            record: bool = True) -> str:

        self.n += 1
        name = name or f"{self.n}-{proc}"
        sets = [f"{k}={v}" for k, v in params.items()] + self.sets + [f"seed={self.seed + self.n - 1}"]
        say(f"\n== epsrig run {proc} --rig {self.rig} " + " ".join(f"--set {s}" for s in sets) + f"   ({why})")
        res = run_procedure(proc, sets=sets, rig=self.rig, path=self.inv.out / f"{name}.mcap", live=self.live,
                            progress=None, params_path=params_path)
        error = res.error(f"investigate: {proc} did not complete")
        if error is not None:
            raise error
        if record:
            self.inv.logs.append(str(res.path))
            self.inv.evidence.append({"step": f"run {proc}", "log": Path(res.path).name, "showed": why})
        return str(res.path)


def _fit_base(pre: str, sweep: str, out: Path):
    """Eq. (3) from the preload-id windows (the sliding-sample fit when the windows do not pass), then
    the LuGre parameters and the rig's estimator settings on the sweep: the user's baseline."""
    say("\n== epsrig fit friction (eq. 3 from the constant-speed windows)")
    p0 = load_params_file(None)
    path = out / "base.toml"
    try:
        write_params(path, fit_friction_logs([pre], p0, quiet=True).params_doc)
    except EpsrigError as e:
        say(f"  static-window fit failed ({e}); using the sliding-sample fit of eq. (3) instead")
        write_params(path, fit_effects([prepare_log(pre, p0.params)], p0.params, [])[0].model_dump())
    say(f"\n== epsrig fit lugre {Path(sweep).name} (eq. 2 and the rig's estimator settings)")
    P = load_params(path)
    try:
        lug = fit_lugre_logs([sweep], P, list(LUGRE_NAMES))
    except EpsrigError as e:
        say(f"  LuGre fit failed ({e}); the baseline keeps the LuGre parameters of {path.name}")
        return path, P
    write_params(path, lug.update_doc(P.model_dump()))
    say("  " + ", ".join(f"{k} = {v:.4g}" for k, v in lug.fit.params.items()))
    return path, load_params(path)


def _diagnose(inv: Investigation, paths: list[str], P, rig: str, quick: bool, label: str) -> DiagnoseResult:
    """diagnose + its advice on `paths`; records what it showed in the evidence chain."""
    say(f"\n== epsrig diagnose ({label}: {', '.join(Path(p).name for p in paths)})")
    res = diagnose_data([prepare_log(p, P) for p in paths], P, rig=rig, quick=quick)
    d, adv = res.diagnosis, res.advice
    for r in d.effects[:3]:
        say(f"  {r['name']:20s} removes {100 * r['error_reduction']:5.1f} % held-out (p = {r['p_value']:.2g})"
            f"{'  significant' if r['significant'] else ''}")
    say(f"  verdict: {d.verdict}")
    for line in text_lines(adv):
        say("  " + line)
    names = ", ".join(Path(p).name for p in paths)
    best = d.effects[0] if d.effects else None
    showed = (f"verdict {d.verdict}" + (f"; best candidate {best['name']} removes "
                                        f"{100 * best['error_reduction']:.0f} % (p = {best['p_value']:.2g})"
                                        if best else ""))
    inv.evidence.append({"step": f"diagnose ({label})", "log": names, "showed": showed})
    for g in adv["ambiguous"]:
        inv.evidence.append({"step": "ambiguous", "log": names, "showed": f"{' / '.join(g['effects'])}: {g['reason']}"})
    for u in adv["unexcited"]:
        inv.evidence.append({"step": "unexcited", "log": names, "showed": f"{u['effect']}: {u['figure']}"})
    lt = adv.get("lash_test")
    if lt:
        inv.evidence.append({"step": "lash test", "log": ", ".join(Path(p).name for p in lt["logs"]),
                             "showed": f"lash {1e3 * lt['lash']:.2g} +- {1e3 * lt['lash_se']:.2g} mm, held-out "
                                       f"error reduction {round(100 * lt['error_reduction'], 1) + 0.0:.1f} % (p = {lt['p_value']:.2g})"
                                       f"{'; names backlash' if lt['significant'] else ''}"})
    return res


def _attribute(inv: Investigation) -> None:
    """Which log showed each named effect: the standard pair when it already named it, else the
    suggested experiment of its procedure that was run to separate it."""
    pair = [e["log"] for e in inv.evidence[:2]]
    lib = library()
    rows = {r["name"]: r for r in inv.after.diagnosis.effects}
    for e in inv.named:
        if e in inv.before.named:
            src = pair
        else:
            ex = lib[e].experiment if e in lib else None
            proc = ex.procedure if ex is not None else ""
            src = [x["log"] for x in inv.evidence if x["step"] == f"run {proc}" and e in x["showed"]]
        lt = inv.after.advice.get("lash_test")
        how = (f"lash test: lash {1e3 * lt['lash']:.3f} mm" if e == "backlash" and lt and lt["significant"]
               else f"diagnose: removes {100 * rows[e]['error_reduction']:.0f} % of the held-out error")
        inv.evidence.append({"step": f"named {e}", "log": ", ".join(src) or "all logs", "showed": how})


def _refit(inv: Investigation, P_base):
    """`fit friction LOGS --with NAMED --params base.toml` on all logs (`epsrig.app.refit_with`; the
    baseline params when none is named)."""
    path = inv.out / "fixed.toml"
    if not inv.named:
        write_params(path, P_base.model_dump())
        return path, load_params(path)
    say(f"\n== epsrig fit friction --with {' --with '.join(inv.named)} (all logs)")
    try:
        start = fit_friction_logs(inv.logs, P_base, quiet=True).params_doc
    except EpsrigError as e:  # the windows of these logs do not give eq. (3): the joint fit starts at the base
        say(f"  windows fit on all logs failed ({e}); the joint fit starts from {path.with_name('base.toml').name}")
        start = P_base.model_dump()
    refit = refit_with(P_base, start, inv.logs, inv.named)
    doc, notes = refit.doc, refit.notes
    write_params(path, refit.params_doc)
    newp = load_params(path)
    for ent in newp.effects:
        say(f"  {ent.name}: " + ", ".join(f"{k} = {v:.4g}" for k, v in ent.params.items()))
    for n in notes:
        say(f"  note: {n}")
    tm = doc.get("backlash_mass")
    if tm:
        inv.evidence.append({"step": "fit backlash m_t", "log": ", ".join(Path(n).name for n in tm["logs"]),
                             "showed": f"tie-rod mass {tm['m_t']:.2f} kg: {tm['method']}"})
    return path, newp


def _refit_plain(inv: Investigation, P_base):
    """Eq. (3) alone refitted on all logs: what the named effects add on the same data."""
    return fit_effects([prepare_log(p, P_base) for p in inv.logs], P_base, [])[0]


def _validate(fresh: str, P_base, P_fixed, P_plain) -> list[dict]:
    """Friction and rack-force errors on the fresh sweep: the standard pair's params ("before"), eq. (3)
    refitted on all logs without effects ("all logs, eq. 3") and with the named ones ("after")."""

    lg = prepare_log(fresh, P_base)
    rows = []
    for label, P in (("before", P_base), ("all logs, eq. 3", P_plain), ("after", P_fixed)):
        m = compare_one(lg, P, label)
        rows.append({"params": label, "log": Path(fresh).name, "rack_force_rmse": m["rack_force"]["rmse"],
                     "friction_rmse": m["friction"]["rmse"],
                     "effects": [e.name for e in P.effects]})
    return rows


def write_report(inv: Investigation, base_path: Path, fixed_path: Path) -> Path:
    """One self-contained HTML page (identification.report's page builder): the before/after table,
    the chain of evidence and both diagnoses."""

    def eff_rows(res: DiagnoseResult):
        return [[r["name"], 100 * r["error_reduction"], r["p_value"], "yes" if r["significant"] else "no"]
                for r in res.diagnosis.effects]

    b, p, a = inv.table
    fell = a["rack_force_rmse"] < b["rack_force_rmse"]
    rep = Report(inv.out, "epsrig investigate")
    rep.section("Result", f"<p>Named: <b>{html.escape(', '.join(inv.named) or 'none')}</b>. On the fresh sweep the "
                f"rack-force RMS error went from {b['rack_force_rmse']:.1f} N ({html.escape(base_path.name)}) to "
                f"{a['rack_force_rmse']:.1f} N ({html.escape(fixed_path.name)}): "
                f"{'it fell' if fell else 'it did not fall'}; eq. (3) alone refitted on all logs gives "
                f"{p['rack_force_rmse']:.1f} N (what the named effects add on the same data). "
                f"Took {inv.seconds:.0f} s.</p>")
    rep.table(["params", "effects", "log", "rack-force RMS (N)", "friction RMSE (Nm)"],
              [[r["params"], ", ".join(r["effects"]) or "-", r["log"], r["rack_force_rmse"], r["friction_rmse"]]
               for r in inv.table], "Before / after (fresh sine sweep)")
    rep.table(["step", "log(s)", "what it showed"], [[e["step"], e["log"], e["showed"]] for e in inv.evidence],
              "Chain of evidence")
    rep.table(["procedure", "separates", "why", "command"],
              [[s["procedure"], ", ".join(s["separates"]), s["why"], s["command"]]
               for s in inv.before.advice["next_experiments"]], "Experiments suggested on the standard pair")
    header = ["effect", "held-out error reduction %", "p", "significant"]
    rep.table(header, eff_rows(inv.before), "Diagnose: standard pair")
    rep.table(header, eff_rows(inv.after), "Diagnose: all logs")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    names = [r["name"] for r in inv.after.diagnosis.effects]
    red0 = {r["name"]: r["error_reduction"] for r in inv.before.diagnosis.effects}
    y = list(range(len(names)))
    ax.barh([v + 0.2 for v in y], [red0.get(n, 0.0) for n in names], 0.4, label="standard pair", color="tab:gray")
    ax.barh([v - 0.2 for v in y], [r["error_reduction"] for r in inv.after.diagnosis.effects], 0.4,
            label="all logs", color="tab:green")
    ax.set_yticks(y, names)
    ax.set_xlabel("held-out error reduction")
    ax.legend()
    rep.figure(fig, "investigate_effects.png",
               "held-out error reduction per effect, before and after the suggested experiments", dpi=90)
    return rep.write()
