"""Compare the model with measurements: friction through the torque balance (eq. 1d) and the
estimated against the measured rack force, sliced by regime, with residual whiteness
(`identification.compare`); one model per params file, before/after side by side."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from epsrig import console
from epsrig.config import resolve
from estimator.params import load_params
from identification import compare as C
from identification.pooling import check_pool

Say = Callable[[str], None]


@dataclass
class Comparison:
    """One `compare`: `doc` holds per log and model the error series and tables (`to_json()` leaves
    the series out, as `--json` prints it); `left_out` the logs screened out of the pool."""

    doc: dict
    left_out: list[str]
    report: Path | None = None

    @property
    def summary(self) -> list[dict]:
        """One row per (log, params): friction and rack-force RMSE and fit %."""
        return self.doc["summary"]

    def to_json(self) -> dict:
        return C.strip_series({**self.doc, "left_out": self.left_out})

    def lines(self) -> list[str]:
        """The text `epsrig compare` prints: the summary table, then per log where the first model fails."""
        out = [f"{'log':28s} {'params':24s} {'T_f rmse':>10s} {'fit %':>7s} {'F_r rmse':>9s} {'fit %':>7s} {'max':>8s}"]
        for r in self.summary:
            out.append(f"{r['log'][:28]:28s} {r['params'][-24:]:24s} {r['friction_rmse']:10.4f} "
                       f"{r['friction_fit_pct']:7.1f} {r['rack_force_rmse']:9.1f} {r['rack_force_fit_pct']:7.1f} "
                       f"{r['rack_force_max_abs']:8.1f}")
        for L in self.doc["logs"]:
            out += _where_it_fails(L)
        return out

    def __repr__(self) -> str:
        return "\n".join([f"<Comparison: {len(self.doc['logs'])} log(s) x {len(self.summary) // max(len(self.doc['logs']), 1)} "
                          "params>"] + self.lines()[:1 + len(self.summary)])


def _where_it_fails(L: dict) -> list[str]:
    m = L["models"][0]
    top = C.failing_slices(m["slices"]["friction"])
    out = ["", f"{L['log']}: where the friction model fails ({m['params']})"]
    for s in top:
        out.append(f"  {s['regime']:28s} {s['slice']:22s} rmse {s['rmse']:.4f} Nm  {100 * s['share']:5.1f} % of error "
                   f"in {100 * s['fraction_of_time']:5.1f} % of time  (p {s['p']:.3f})")
    if not top:
        out.append(f"  no regime stands out beyond what a time-shifted residual shows (p >= {C.SLICE_P})")
    a = m["rotor_angle"]
    if a and a["from"] != "params":
        out.append(f"  rotor angle: best order {a['order']} of {a['searched']} explains {100 * a['share']:.1f} % "
                   f"(p {a['p']:.3f} with the search{'' if a['from'] else '; no phase slices'})")
    w = m["whiteness"]["friction"]
    out.append(f"  residual ACF: {100 * w['acf_outside']:.0f} % of lags outside the 99 % band; its own past "
               f"predicts {100 * w['predictable']:.0f} % of it")
    return out


def compare(logs: Sequence[str], params: Sequence[str], *, ecu_delay: float | None = None, force: bool = False,
            report: str | Path | None = None, progress=None, say: Say = console.say) -> Comparison:
    """`epsrig compare LOG... --params P [--params P2]`: `params` one params file or config name per
    model; the logs of one unit are pooled (`force`: warn instead of stop on another unit);
    `progress(what)` is called after each (log, params) comparison."""
    plist = [(str(resolve(p)), load_params(p)) for p in params]
    kept, left_out, _ = check_pool(list(logs), "compare", force, say)  # one unit, no faulted run
    doc = C.compare(kept, plist, ecu_delay=ecu_delay, progress=progress)
    res = Comparison(doc, left_out)
    if report:
        res.report = C.write_report(doc, report)
        say(f"report: {res.report}")
    return res
