"""Refit with effects (`fit friction LOG... --with EFFECT`): what follows the windows fit once effects
are in the model. One implementation, for the command, for `investigate` and for the Python API:

1. eq. (3) refitted jointly with the effects on the gross-sliding samples of all logs
   (`identification.effect_fit.fit_with_effects`);
2. each added effect's own refit step (`Effect.refit_step`) on the dynamic logs, where a term the
   block fit of step 1 does not resolve acts (backlash: its tie-rod mass on the rack-force estimate,
   the ~8 ms gap crossings);
3. the LuGre parameters and the rig's estimator settings fitted again with the effects, on the logs
   `[fit.lugre]` records, unless `keep_lugre` (`_lugre.refit_with_effects`).
"""

from __future__ import annotations

from dataclasses import dataclass

from epsrig.jsonable import json_values
from estimator.effects import entries_of
from estimator.params import EpsParams
from identification.effect_fit import fit_with_effects
from identification.segments import DYNAMIC_PROCEDURES

from ._lugre import refit_with_effects


@dataclass
class EffectsRefit:
    """The joint refit: `doc` the JSON entries it adds to `fit friction`'s document, `params_doc`
    the params-file table with the effects (and LuGre refitted), `notes` for the user."""

    doc: dict
    params_doc: dict
    notes: list[str]

    def to_json(self) -> dict:
        return json_values(self.doc)

    def __repr__(self) -> str:
        eff = ", ".join(f"{k} = {v:.4g}" for k, v in self.doc.get("params", {}).items() if "." in k)
        return "\n".join([f"<EffectsRefit: {eff or 'no effect parameters'}>", *(f"note: {n}" for n in self.notes)])


def refit_with(start: EpsParams, params_doc: dict, paths: list[str], effects: list[str], effect_files=(),
               keep_lugre: bool = False) -> EffectsRefit:
    """`start`: the params the user gave (its LuGre record says which logs LuGre came from);
    `params_doc`: the params-file table of the windows fit."""
    newp, _, doc, logs = fit_with_effects(params_doc, paths, effects, effect_files)
    notes = [doc.pop("note")]
    newp = _own_steps(newp, logs, effects, doc, notes)
    out = newp.model_dump()
    if keep_lugre:
        return EffectsRefit(doc, out, notes)
    lug, note = refit_with_effects(start, newp, paths)
    notes += [note] if note else []
    doc["lugre_note"] = note or None
    if lug is not None:
        out = lug.update_doc(out)
        doc["lugre_refit"] = {"params": lug.fit.params, "ci95": lug.fit.ci95, "logs": lug.logs, **lug.est_doc}
        notes += lug.notes
    return EffectsRefit(doc, out, notes)


def _own_steps(newp: EpsParams, logs, effects: list[str], doc: dict, notes: list[str]) -> EpsParams:
    """The refit steps of the added `effects` (in the order of the params' entries), on the dynamic
    ones of the joint fit's prepared `logs`: each may change the params and add JSON entries and notes."""
    dynamic = [lg for lg in logs if lg.procedure in DYNAMIC_PROCEDURES]
    for eff in [e for e, _ in entries_of(newp) if e.name in effects]:
        step = eff.refit_step(newp, dynamic)
        if step is not None:
            newp = step.params
            doc.update(step.doc)
            notes += step.notes
    return newp
