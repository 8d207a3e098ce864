"""Fit friction per log: each log fitted on its own, in parallel over the cores, as one table (one
unit's logs over time, or many units side by side)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from epsrig.config import validate
from epsrig.errors import EpsrigError
from epsrig.jsonable import json_values
from estimator.params import EpsParams
from identification.linear_fit import PARAM_NAMES

from ._friction import fit_friction_logs
from ._params import ParamsFile, as_params_file, strip_none, write_params


@dataclass
class PerLogFit:
    """One row per log, in the order given: eq. (3), its CIs and rmse, or the `error` that stopped it."""

    rows: list[dict]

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
        return json_values({"logs": self.rows, "failed": self.failed})

    def lines(self) -> list[str]:
        """The table `epsrig fit friction --per-log` prints."""
        w = max(12, *(len(Path(r["log"]).name) for r in self.rows))
        out = [f"{'log':{w}s} {'win':>4s} " + " ".join(f"{k:>10s}" for k in PARAM_NAMES) + f" {'rmse':>9s}"]
        for r in self.rows:
            name = Path(r["log"]).name
            if "error" in r:
                out.append(f"{name:{w}s} error: {r['error']}")
                continue
            out.append(f"{name:{w}s} {r['n_windows']:4d} " + " ".join(f"{r['params'][k]:10.3e}" for k in PARAM_NAMES)
                       + f" {r['rmse']:9.2e}")
        return out

    def __repr__(self) -> str:
        return "\n".join([f"<PerLogFit: {len(self.rows)} log(s), {self.failed} failed>", *self.lines()])


def _fit_one(path: str, params_json: str) -> dict:
    """One log, one fit (runs in a child process)."""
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
                         jobs: int = 0, out=None) -> PerLogFit:
    """Each log of `logs` fitted on its own in `jobs` worker processes (0: all cores), with a
    progress bar on a terminal; `out`: a folder that gets LOG.toml per fitted log."""
    src = as_params_file(params)
    pj = json.dumps(strip_none(src.table()))
    jobs = jobs or os.cpu_count() or 1
    jobs = max(1, min(jobs, len(logs)))
    rows: dict[str, dict] = {}
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futs = {ex.submit(_fit_one, str(p), pj): str(p) for p in logs}
        for fut in tqdm(as_completed(futs), total=len(futs), desc="fit friction", unit="log",
                        file=sys.stderr, disable=None):
            rows[futs[fut]] = fut.result()
    ordered = [rows[str(p)] for p in logs]
    if out:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        for r in ordered:
            if "params_doc" in r:
                r["out"] = str(write_params(folder / (Path(r["log"]).stem + ".toml"), r["params_doc"]))
    for r in ordered:
        r.pop("params_doc", None)
    return PerLogFit(ordered)
