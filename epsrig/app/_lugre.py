"""Fit LuGre: the LuGre dynamic parameters (eq. 2) and the estimator settings that belong to the rig
the dynamic logs come from (measurement noise, output lead); also the LuGre refit that the refit
with effects runs once an effect is in the model.

The fit sees the logs as the estimator does, with the params' effects (`identification.lugre_fit.
prepare_log`), so after a refit with an effect a LuGre refit no longer absorbs what the effect
does. Measured on the simulated mismatch world with a hidden inertia error: the estimate's
rack-force RMS on a fresh sweep was 39.3 N with the effect and the LuGre parameters fitted without
it, 17.2 N with them refitted with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from epsrig import console
from epsrig.errors import EpsrigError
from epsrig.jsonable import json_values
from estimator.params import EpsParams
from identification import lugre_fit
from identification.effect_data import OPTIONAL
from identification.lugre_fit import LUGRE_NAMES, LuGreFit, prepare_log
from identification.measured import read_log
from identification.output_lead import lead_from_logs
from identification.pooling import check_pool
from identification.report import lugre_report
from identification.segments import REQUIRED
from identification.sensor_noise import fit_sensor_noise, sigma_omega_from_sweep

from ._params import ParamsFile, as_params_file, write_params


@dataclass
class LugreResult:
    """What one LuGre fit gives: the fit, the estimator settings identified with it ([estimator]
    updates `est_upd`, JSON entries `est_doc`, [fit] records `est_fit`, text lines `est_lines`);
    from `fit_lugre` also the logs left out of the pool and where the params file and the report
    were written."""

    fit: LuGreFit
    logs: list[str]
    est_upd: dict
    est_doc: dict
    est_fit: dict
    est_lines: list[str]
    notes: list[str] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    out: str | None = None
    report: str | None = None

    def update_doc(self, pd: dict) -> dict:
        """The params-file table `pd` with the fitted values and their provenance (modified, returned)."""
        pd.setdefault("lugre", {}).update(self.fit.params)
        pd.setdefault("estimator", {}).update(self.est_upd)
        pd.setdefault("fit", {})["lugre"] = {"logs": list(self.logs), "rmse": self.fit.rmse, "ci95": self.fit.ci95}
        pd["fit"].update(self.est_fit)
        return pd

    def to_json(self) -> dict:
        """What `epsrig fit lugre --json` prints."""
        fit = self.fit
        doc = {"params": fit.params, "ci95": fit.ci95, "rmse": fit.rmse, "rmse_start": fit.rmse_start,
               "fixed": fit.fixed, "n_samples": fit.n, "tau_int": fit.tau_int, "nfev": fit.nfev,
               **self.est_doc, "notes": self.notes, "left_out": self.left_out}
        doc.update({k: v for k, v in (("out", self.out), ("report", self.report)) if v is not None})
        return json_values(doc)

    def lines(self) -> list[str]:
        """What `epsrig fit lugre` prints."""
        fit = self.fit
        out = [f"LuGre fit on {fit.n} samples: rmse {fit.rmse:.4g} Nm (start {fit.rmse_start:.4g} Nm)"]
        out += [f"  {k:12s} = {v:.4g}  95 % CI [{fit.ci95[k][0]:.4g}, {fit.ci95[k][1]:.4g}]"
                for k, v in fit.params.items()]
        out += list(self.est_lines) + [f"note: {n}" for n in self.notes]
        return out + [f"{k}: {v}" for k, v in (("out", self.out), ("report", self.report)) if v is not None]

    def __repr__(self) -> str:
        return "\n".join([f"<LugreResult on {', '.join(Path(p).name for p in self.logs)}>", *self.lines()])


def fit_lugre(logs: Sequence[str], params: ParamsFile | EpsParams | str, names: Sequence[str] = LUGRE_NAMES, *,
              force: bool = False, out=None, report=None, say=console.say, progress=None) -> LugreResult:
    """`epsrig fit lugre LOG... --params P`: the logs of one unit, sliding, without a fault (`force`:
    other units pooled with a warning), the fit, then the params file `out` and the report folder
    `report` when given. The static friction comes from `params`; `progress()` is called once per
    simulation of the logs."""
    src = as_params_file(params)
    paths, left_out, _ = check_pool([str(p) for p in logs], "lugre", force, say, src.params)
    res = fit_lugre_logs(paths, src.params, list(names), progress)
    res.left_out = left_out
    if out:
        write_params(out, res.update_doc(src.table()))
        res.out = str(out)
    if report:
        res.report = str(lugre_report(report, res.fit))
    return res


def fit_lugre_logs(paths: list[str], params: EpsParams, names, progress=None) -> LugreResult:
    """Fit the LuGre parameters `names` on the logs `paths` (with `params`' effects), then the rig's
    estimator settings with them (`rig_estimator_settings`)."""
    bad = [n for n in names if n not in LUGRE_NAMES]
    if bad or not names:
        raise EpsrigError(f"--fit: {', '.join(bad) or '(empty)'} not among {', '.join(LUGRE_NAMES)}")
    data, notes, logs = [], [], []
    for path in paths:
        lg = read_log(path, REQUIRED, OPTIONAL)
        logs.append(lg)
        if lg.procedure == "preload-id":
            notes.append(f"{path}: preload-id log (constant speed): little dynamic information")
        data.append(prepare_log(lg, params))
    fit = lugre_fit.fit_lugre(data, params, names, progress=progress)
    upd, doc, rec, lines = rig_estimator_settings(
        logs, params.model_copy(update={"lugre": params.lugre.model_copy(update=fit.params)}), notes)
    return LugreResult(fit, [str(x) for x in paths], upd, doc, rec, lines, notes + list(fit.notes))


def lugre_logs_among(start: EpsParams, paths: list[str]) -> tuple[list[str], list[str]]:
    """(the logs of `paths` that the LuGre parameters of the params `start` were fitted on, as its
    [fit.lugre] record names them; the recorded logs not among `paths`)."""
    rec = ((start.fit or {}).get("lugre") or {}).get("logs") or []

    def key(p) -> str:
        try:
            return str(Path(p).resolve())
        except OSError:
            return str(p)

    given = {key(p): p for p in paths}
    return [given[key(r)] for r in rec if key(r) in given], [str(r) for r in rec if key(r) not in given]


def refit_with_effects(start: EpsParams, newp: EpsParams, paths: list[str]) -> tuple[LugreResult | None, str]:
    """After the refit with effects: the LuGre parameters of `start` fitted again, with the effects of
    `newp`, on the logs they were fitted on (when those are among `paths`). Returns (the fit or None,
    a note for the user)."""
    rec = (start.fit or {}).get("lugre")
    if not rec:
        return None, ""
    use, missing = lugre_logs_among(start, paths)
    if not use:
        return None, (f"the LuGre parameters were fitted without the effects on {', '.join(missing)}, which is not "
                      f"among these logs: run `epsrig fit lugre {' '.join(missing)} --params OUT` to refit them with "
                      "the effects")
    names = list(rec.get("ci95") or ()) or list(LUGRE_NAMES)
    res = fit_lugre_logs(use, newp, names)
    was = ", ".join(f"{k} {float(getattr(start.lugre, k)):.4g} -> {v:.4g}" for k, v in res.fit.params.items())
    return res, (f"LuGre refitted with the effects on {', '.join(use)} (the logs it was fitted on), with the "
                 f"rig's estimator settings: {was}")


def rig_estimator_settings(logs, params: EpsParams, notes: list[str]) -> tuple[dict, dict, dict, list[str]]:
    """The estimator settings that belong to the rig the dynamic `logs` come from: the measurement
    noise (sigma_omega, sigma_phi) from their rest, then the output lead from the sweep with it.
    Returns ([estimator] updates, JSON doc entries, [fit] records, text lines); what cannot be
    identified is left as it is, with a note."""
    upd, doc, rec, lines = {}, {}, {}, []
    noise = fit_sensor_noise(logs)
    if noise is None:
        notes.append("no rest before a measure step: estimator.sigma_omega, sigma_phi not identified")
    else:
        notes += noise.notes
        upd = {k: v for k, v in (("sigma_omega", noise.sigma_omega), ("sigma_phi", noise.sigma_phi)) if v > 0}
        doc["sensor_noise"] = {"values": upd, "ci95": noise.ci95, "n": noise.n}
        rec["sensor_noise"] = {"logs": [lg.path for lg in logs], "ci95": noise.ci95,
                               "method": "std at rest before the measure step, chi-square CI"}
        lines += [f"  {k:12s} = {v:.3g}  95 % CI [{noise.ci95[k][0]:.3g}, {noise.ci95[k][1]:.3g}] (at rest)"
                  for k, v in upd.items()]
        if "sigma_omega" in upd:  # the speed's weight in the gain, chosen against the load cell
            s_w, errs = sigma_omega_from_sweep([lg.path for lg in logs], params.model_copy(
                update={"estimator": params.estimator.model_copy(update=upd)}), upd["sigma_omega"])
            if errs:
                f = s_w / upd["sigma_omega"]
                upd["sigma_omega"] = s_w
                doc["sensor_noise"]["sigma_omega_factor"] = {"chosen": f, "rmse_N": {str(k): v for k, v in errs.items()}}
                rec["sensor_noise"]["sigma_omega_factor"] = f
                lines.append(f"  sigma_omega  = {s_w:.3g} ({f:g} x the rest value: rack-force RMS on the sweep "
                             + ", ".join(f"{k:g}x {v:.1f} N" for k, v in errs.items()) + ")")
    try:  # the lag of the ECU signals behind the load cell, as the output lead
        lead = lead_from_logs([lg.path for lg in logs], params.model_copy(
            update={"estimator": params.estimator.model_copy(update=upd)}))
    except EpsrigError as e:  # e.g. no phi_rot: the estimator cannot run; the rest stands
        notes.append(f"{e}: estimator.output_lead not identified")
        return upd, doc, rec, lines
    notes += lead.notes
    upd["output_lead"] = lead.lead
    doc["output_lead"] = {"value": lead.lead, "ci95": lead.ci95, "raw": lead.raw, "n_blocks": lead.n_blocks}
    rec["output_lead"] = {"logs": [lg.path for lg in logs], "ci95": lead.ci95,
                          "method": "least-squares lead of F_r_hat on F_r, block bootstrap"}
    lo, hi = lead.ci95
    lines.append(f"  {'output_lead':12s} = {lead.lead * 1e3:.3g} ms  95 % CI [{lo * 1e3:.3g}, {hi * 1e3:.3g}] ms "
                 "(F_r_hat behind F_r on these logs)")
    return upd, doc, rec, lines
