"""Fit FRF: the frequency response of freq-response logs (H1 estimate and coherence), compared with
the 1-mass and 2-mass models, and J_1m pooled over the logs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.jsonable import json_values
from estimator.params import EpsParams
from identification.frf import FRF_OPTIONAL, FRF_REQUIRED, FrfResult, analyse
from identification.lugre_fit import dynamic_t_range
from identification.measured import read_log
from identification.report import frf_report

from ._params import ParamsFile, as_params_file, write_params


@dataclass
class FrfFit:
    """`doc`: the JSON document of `epsrig fit frf --json`; `results`: the analysis of each log."""

    doc: dict
    results: list[FrfResult]

    def to_json(self) -> dict:
        """What `epsrig fit frf --json` prints."""
        return json_values(self.doc)

    def lines(self) -> list[str]:
        """What `epsrig fit frf` prints."""
        doc, r0 = self.doc, self.results[0]
        J = doc["params"]["J_1m"]
        (lo_n, hi_n), (lo_t, hi_t) = doc["ci95"]["J_1m"], doc["ci95_total"]["J_1m"]
        lo, hi = r0.J_bands
        out = [f"J_1m = {J:.4e} kg m^2, 95 % CI [{lo_n:.4e}, {hi_n:.4e}] from the noise, "
               f"[{lo_t:.4e}, {hi_t:.4e}] with the band difference (nominal "
               f"{doc['J_1m_nominal']:.4e}); {doc['bins_used']} coherent bins",
               f"  bands: J_1m {lo:.4e} below, {hi:.4e} above the middle bin; an error common to all bands "
               f"(T_em gain, spectral bias) is in neither interval"]
        out += [f"  {k} model: median |H| error {100 * v:.1f} %" for k, v in doc["model_error"].items()]
        out += [f"note: {n}" for n in doc["notes"]]
        return out + [f"{k}: {doc[k]}" for k in ("out", "report") if k in doc]

    def __repr__(self) -> str:
        return "\n".join([f"<FrfFit of {len(self.results)} log(s)>", *self.lines()])


def fit_frf(logs: Sequence[str], params: ParamsFile | EpsParams | str | None = None, *, coh_min: float = 0.9,
            out=None, report=None) -> FrfFit:
    """`epsrig fit frf LOG...`: J_1m from the coherent bins (coherence >= `coh_min`) of each log,
    pooled inverse-variance weighted; writes the params file `out` and the report folder `report`
    when given."""
    src = as_params_file(params)
    mech = src.params.mechanics
    paths = [str(p) for p in logs]
    results = []
    for path in paths:
        lg = read_log(path, FRF_REQUIRED, FRF_OPTIONAL)
        try:
            results.append(analyse(lg.signals, mech, t_range=dynamic_t_range(lg.events), coh_min=coh_min))
        except EpsrigError as e:
            raise EpsrigError(f"{path}: {e}") from None
    # pool: inverse-variance weighted J_1m over the logs
    Js = np.array([r.J_1m for r in results])
    hw = np.array([(r.ci95_J[1] - r.ci95_J[0]) / 2 for r in results])
    w = 1.0 / np.maximum(hw, 1e-30) ** 2
    J = float(np.sum(w * Js) / np.sum(w))
    h = float(1.0 / np.sqrt(np.sum(w)))
    r0 = results[0]
    # the model-error part: the largest band difference of the logs (it does not shrink with more logs)
    h_tot = float(np.hypot(h, max(r.hJ_model for r in results)))
    doc = {"params": {"J_1m": J}, "ci95": {"J_1m": [J - h, J + h]},
           "ci95_total": {"J_1m": [J - h_tot, J + h_tot]},
           "ci95_covers": "ci95: the noise of the coherent bins; ci95_total: with the difference of the "
                          "low- and high-frequency band estimates; an error common to all bands is in neither",
           "J_1m_nominal": mech.J_1m,
           "b_eq": r0.b_eq, "k_eq": r0.k_eq, "k_lm": r0.k_lm, "d_lm": r0.d_lm, "column": r0.column,
           "bins_used": int(r0.used.sum()), "fit_rel_rmse": r0.fit_rmse,
           "model_error": {k: r0.model_error(k) for k in r0.models},
           "per_log": [{"log": str(p), "J_1m": r.J_1m, "ci95": r.ci95_J, "ci95_total": r.ci95_J_total,
                        "J_bands": list(r.J_bands)} for p, r in
                       zip(logs, results, strict=True)],
           "notes": [n for r in results for n in r.notes]}
    if out:
        pd = src.table()
        pd.setdefault("mechanics", {})["J_1m"] = J
        pd.setdefault("fit", {})["frf"] = {"logs": paths, "ci95_J_1m": [J - h, J + h]}
        write_params(out, pd)
        doc["out"] = str(out)
    if report:
        doc["report"] = str(frf_report(report, r0, mech.J_1m))
    return FrfFit(doc, results)
