"""What `diagnose` finds, as a typed result: the verdict and the effects named in order, one record
per candidate effect, the signals ranking, the test that decided, and the held-out residual the
report plots (kept out of the JSON document)."""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .support import Support


@dataclass(frozen=True)
class Residual:
    """The baseline's held-out residual on the sliding blocks: block time `t` (s), the block's log
    `log_id`, the residual `e` and the measured friction `y` (Nm)."""

    t: np.ndarray
    log_id: np.ndarray
    e: np.ndarray
    y: np.ndarray


@dataclass
class Diagnosis:
    """`verdict` is the first named effect or "none", `effects_named` all in order; `effects` one
    record per candidate (error reduction, p-value, named, why not, params), `signals` the ranking
    of what explains the residual, `pointer` (only with "none") the signals beyond the no-effect
    level. The JSON document (`to_json`) is what `epsrig diagnose --json` prints before the advice."""

    baseline: dict
    effects: list[dict]
    signals: list[dict]
    verdict: str
    effects_named: list[str]
    load_direction: dict | None
    selection: list[dict]
    explanation: str
    test: dict
    pair_stage: dict | None
    cautions: list[str]
    where: list[dict]
    data: dict
    residual: Residual = field(repr=False)
    pointer: dict | None = None
    #: every subset of up to three candidates on held-out data (identification.support)
    support: Support | None = None

    @property
    def zero_check_blocks(self) -> int:
        """Blocks at rest the zero check used (not in the sliding fit)."""
        return int(self.data.get("zero_check_blocks", 0))

    def row(self, name: str) -> dict | None:
        """The candidate record of effect `name`, None when it was not a candidate."""
        return next((r for r in self.effects if r["name"] == name), None)

    def to_json(self) -> dict:
        doc = {"baseline": self.baseline, "effects": self.effects, "signals": self.signals,
               "verdict": self.verdict, "effects_named": self.effects_named,
               "load_direction": self.load_direction, "selection": self.selection,
               "explanation": self.explanation, "test": self.test, "pair_stage": self.pair_stage,
               "cautions": self.cautions, "where": self.where, "data": self.data}
        if self.pointer is not None:
            doc["pointer"] = self.pointer
        if self.support is not None:
            doc["support"] = self.support.to_json()
        return doc

    def lines(self) -> list[str]:
        """The diagnosis as `epsrig diagnose` prints it: baseline, one row per candidate, the pair
        stage, the signals, the verdict, the explanation, cautions and the pointer."""
        b = self.baseline
        out = [f"baseline held-out residual RMS {b['rmse']:.4f} Nm (rmse/std {b['rmse_rel_std']:.3f})",
               f"{'effect':22s} {'reduction':>9s} {'p':>9s} named  why not"]
        for r in self.effects:
            out.append(f"{r['name']:22s} {100 * r['error_reduction']:8.1f}% {r['p_value']:9.2g} "
                       f"{'yes' if r['named'] else 'no ':5s}  {'; '.join(r['why_not'])}")
        out += self._pair_lines()
        if self.support is not None:
            out.append(self.support.line())
        out += self._rack_lines()
        out.append("signals: " + ", ".join(f"{s['name']} {100 * s['explained']:.0f}%" for s in self.signals[:6]))
        out.append(f"verdict: {self.verdict}" + (f" (named in order: {', '.join(self.effects_named)})"
                                                 if len(self.effects_named) > 1 else ""))
        out.append(self.explanation)
        out += [f"caution: {c}" for c in self.cautions]
        pt = self.pointer
        if pt:
            out += [pt["text"], "  signal (residual/u beyond |omega|)  explained  no-effect level  sign"]
            for s in pt["ranking"][:8]:
                out.append(f"  {s['signal']:34s} {100 * s['explained']:8.1f}% {100 * s['no_effect_level']:10.1f}%  "
                           f"{s['sign']:>5s}")
        return out

    def _rack_lines(self) -> list[str]:
        """What the named effects do for the estimate, and a candidate not named that would lower the
        held-out rack-force error beyond its band (identification.rack_gain)."""
        out = []
        for r in self.effects:
            rf = r.get("rack_force")
            if not rf:
                continue
            fig = (f"held-out RMS {rf['rmse_base']:.1f} -> {rf['rmse']:.1f} N on {Path(rf['log']).name} "
                   f"(band {rf['band']:.1f} N, p = {rf['p_value']:.2g})")
            if r["named"]:
                given = (f"; with the params given {rf['rmse_given']:.1f} N" if "rmse_given" in rf else "")
                out.append(f"rack force with {r['name']}: {fig}{given}"
                           + ("" if rf["material"] else ": within the band, immaterial to the estimate here"))
            elif rf["passes_test"]:
                out.append(f"rack force with {r['name']} (not named): {fig}; its friction-balance "
                           "evidence falls short, and an unmodelled lag or mode of the rig lowers this error too")
        return out

    def _pair_lines(self) -> list[str]:
        ps = self.pair_stage
        if not (ps and ps["named"]):
            return []
        a, b = ps["named"]
        t = next(t for t in ps["tried"] if t["pair"] == ps["named"])
        g = t["given_other"]
        return [f"pair stage: {a} + {b} named together: jointly p = {t['p_value']:.2g} < {ps['level']:.2g} "
                f"({ps['pairs_of_all']} pairs); {a} given {b} p = {g[a]['p_value']:.2g}, "
                f"{b} given {a} p = {g[b]['p_value']:.2g}"]

    def __repr__(self) -> str:
        named = ", ".join(self.effects_named) or "none"
        return (f"<Diagnosis: verdict {self.verdict} (named: {named}); baseline held-out RMS "
                f"{self.baseline['rmse']:.4g} Nm on {self.data['blocks']} blocks of {len(self.data['logs'])} log(s)>")

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{html.escape(r['name'])}</td><td>{100 * r['error_reduction']:.1f} %</td>"
                       f"<td>{r['p_value']:.2g}</td><td>{'yes' if r['named'] else 'no'}</td>"
                       f"<td>{html.escape('; '.join(r['why_not']))}</td></tr>" for r in self.effects)
        return (f"<p><b>verdict: {html.escape(self.verdict)}</b> &mdash; {html.escape(self.explanation)}</p>"
                "<table><tr><th>effect</th><th>held-out error reduction</th><th>p</th><th>named</th>"
                f"<th>why not</th></tr>{rows}</table>")
