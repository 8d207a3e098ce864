"""Fit friction per log: each log fitted on its own, as Dask tasks over the cores or a cluster
(`epsrig.scale`), as one table (one unit's logs over time, or many units side by side), then the
population of the fitted logs: per eq. (3) parameter its median and robust spread, the logs outside
it flagged (`identification.population`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.config import validate
from epsrig.errors import EpsrigError
from epsrig.jsonable import json_values
from epsrig.scale import Failed, run_cases
from estimator.params import EpsParams
from identification.linear_fit import PARAM_NAMES
from identification.population import Population, population
from identification.report import population_report

from ._friction import fit_friction_logs
from ._params import ParamsFile, as_params_file, strip_none, write_params


@dataclass
class PerLogFit:
    """One row per log, in the order given: eq. (3), its CIs and rmse, or the `error` that stopped it."""

    rows: list[dict]
    population: Population = field(default_factory=lambda: Population(()))
    report: str | None = None

    @property
    def failed(self) -> int:
        return sum("error" in r for r in self.rows)

    def failure(self) -> EpsrigError | None:
        """The error to stop with when no log could be fitted (None when one could)."""
        if self.failed < len(self.rows):
            return None
        return EpsrigError(f"no log could be fitted ({self.failed} of {len(self.rows)} failed; first: "
                           f"{self.rows[0]['error']})")

    def to_json(self) -> dict:
        """What `epsrig fit friction --per-log --json` prints."""
        doc = {"logs": self.rows, "failed": self.failed, "population": self.population.to_json()}
        return json_values(doc | ({"report": self.report} if self.report else {}))

    def lines(self) -> list[str]:
        """The table `epsrig fit friction --per-log` prints, then the population."""
        labels = unit_names([r["log"] for r in self.rows])
        w = max(12, *map(len, labels))
        out = [f"{'log':{w}s} {'win':>4s} " + " ".join(f"{k:>10s}" for k in PARAM_NAMES) + f" {'rmse':>9s}"]
        for name, r in zip(labels, self.rows, strict=True):
            if "error" in r:
                out.append(f"{name:{w}s} error: {r['error']}")
                continue
            out.append(f"{name:{w}s} {r['n_windows']:4d} " + " ".join(f"{r['params'][k]:10.3e}" for k in PARAM_NAMES)
                       + f" {r['rmse']:9.2e}")
        return out + population_lines(self.population) + ([f"report: {self.report}"] if self.report else [])

    def __repr__(self) -> str:
        return "\n".join([f"<PerLogFit: {len(self.rows)} log(s), {self.failed} failed>", *self.lines()])


def population_lines(pop: Population) -> list[str]:
    """The population as text: per parameter median, robust sigma and the flagged logs with their z."""
    if not pop.formed:
        return [pop.note]
    w = max(9, *map(len, PARAM_NAMES))
    out = [f"population of {len(pop.units)} logs: median, robust sigma = 1.4826 MAD, fit se = the fits' median "
           "standard error", f"flagged: {pop.rule}",
           f"{'parameter':{w}s} {'median':>10s} {'sigma':>10s} {'fit se':>10s}  flagged (z)"]
    for s in pop.params:
        fl = ", ".join(f"{pop.units[i]} ({s.z[i]:.1f})" for i in s.flagged) or "-"
        out.append(f"{s.name:{w}s} {s.median:10.3e} {s.sigma:10.2e} {s.resolution:10.2e}  {fl}")
    outside = ", ".join(f"{u} ({', '.join(ps)})" for u, ps in pop.flagged_units.items()) or "none"
    return out + [f"outside the population: {outside}"]


def unit_names(logs: Sequence[str]) -> list[str]:
    """What the table and the population call each log: its file name, or the path as given when two
    logs share a file name (one folder per unit)."""
    names = [Path(p).name for p in logs]
    return names if len(set(names)) == len(names) else [str(p) for p in logs]


def _fit_one(case: tuple[str, str]) -> dict:
    """One log, one fit (a task: runs on a worker, or here with one worker)."""
    path, params_json = case
    doc = json.loads(params_json)
    src = ParamsFile(validate(doc, EpsParams, "params"), doc)
    try:
        res = fit_friction_logs([path], src, quiet=True)
    except EpsrigError as e:
        return {"log": path, "error": str(e)}
    d = res.doc
    return {"log": path, "params": d["params"], "ci95": d["ci95"], "rmse": d["rmse"],
            "n_windows": d["n_windows"], "params_doc": res.params_doc}


def fit_friction_per_log(logs: Sequence[str], params: ParamsFile | EpsParams | str | None = None, *,
                         jobs: int = 0, scheduler: str | None = None, out=None, report=None) -> PerLogFit:
    """Each log of `logs` fitted on its own, a Dask task each (`epsrig.scale.run_cases`: a local
    cluster of `jobs` worker processes, 0 all cores, 1 none; or the cluster at `scheduler`), with
    a progress bar on a terminal; the rows in the order of `logs`, identical to fitting one log
    after the other. Then the population of the fitted logs. `out`: a folder that gets LOG.toml per
    fitted log; `report`: a folder that gets report.html with the table and the population plot."""
    src = as_params_file(params)
    pj = json.dumps(strip_none(src.table()))
    paths = [str(p) for p in logs]
    done = run_cases(_fit_one, [(p, pj) for p in paths], names=paths, scheduler=scheduler, workers=jobs,
                     desc="fit friction", unit="log")
    ordered = [{"log": r.case, "error": r.error} if isinstance(r, Failed) else r for r in done]
    if out:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        for r in ordered:
            if "params_doc" in r:
                r["out"] = str(write_params(folder / (Path(r["log"]).stem + ".toml"), r["params_doc"]))
    for r in ordered:
        r.pop("params_doc", None)
    res = PerLogFit(ordered, _population(ordered))
    if report:
        res.report = str(population_report(report, res.population, _table(res)))
    return res


def _population(rows: list[dict]) -> Population:
    fitted = [r for r in rows if "error" not in r]
    names = unit_names([r["log"] for r in rows])
    units = [n for n, r in zip(names, rows, strict=True) if "error" not in r]
    shape = (len(fitted), len(PARAM_NAMES))
    values = np.array([[r["params"][k] for k in PARAM_NAMES] for r in fitted], dtype=float).reshape(shape)
    se = np.array([[_se(r["ci95"].get(k)) for k in PARAM_NAMES] for r in fitted], dtype=float).reshape(shape)
    return population(units, values, PARAM_NAMES, se)


def _se(ci) -> float:
    """A fit's standard error from its 95 % interval (nan when it has none)."""
    try:
        lo, hi = float(ci[0]), float(ci[1])
    except (TypeError, ValueError, IndexError):
        return float("nan")
    return (hi - lo) / (2 * 1.96)


def _table(res: PerLogFit) -> tuple[list[str], list[list]]:
    header = ["log", "windows", *PARAM_NAMES, "rmse (Nm)"]
    rows = []
    for name, r in zip(unit_names([r["log"] for r in res.rows]), res.rows, strict=True):
        if "error" in r:
            rows.append([name, "error: " + r["error"], *[""] * (len(PARAM_NAMES) + 1)])
        else:
            rows.append([name, r["n_windows"], *(r["params"][k] for k in PARAM_NAMES), r["rmse"]])
    return header, rows
