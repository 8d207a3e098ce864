"""Refit with effects (`fit friction LOG... --with EFFECT`): what follows the windows fit once effects
are in the model. One implementation, for the command, for `investigate` and for the Python API:

1. eq. (3) refitted jointly with the effects on the gross-sliding samples of all logs
   (`identification.effect_fit.fit_with_effects`);
2. for `backlash`, its tie-rod mass on the rack-force estimate of the dynamic logs, where the term
   acts (`identification.backlash_fit`): the block fit of step 1 does not resolve the ~8 ms gap
   crossings;
3. the LuGre parameters and the rig's estimator settings fitted again with the effects, on the logs
   `[fit.lugre]` records, unless `keep_lugre` (`_lugre.refit_with_effects`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from epsrig.jsonable import json_values
from estimator.params import EpsParams
from identification.backlash_fit import fit_tie_rod_mass, with_tie_rod_mass
from identification.effect_fit import fit_with_effects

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
    if "backlash" in effects:
        newp = _tie_rod_mass(newp, logs, doc, notes)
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


def _tie_rod_mass(newp, logs, doc: dict, notes: list[str]):
    """The backlash term's tie-rod mass m_t from the rack-force estimate of the dynamic `logs` (the
    joint fit's, prepared once; JSON `backlash_mass`, [fit.backlash_mass]); unchanged when no log
    crosses the gap dynamically."""
    tm = fit_tie_rod_mass(logs, newp)
    if tm is None:
        notes.append("backlash: no dynamic log with x_r among these, so its tie-rod mass m_t stays at its "
                     "start value (a sine sweep crosses the gap)")
        return newp
    doc["backlash_mass"] = tm
    notes.append(f"backlash: m_t = {tm['m_t']:.2f} kg from the rack-force estimate on "
                 f"{', '.join(Path(n).name for n in tm['logs'])} (RMS {tm['rack_force_rmse_without']:.1f} -> "
                 f"{tm['rack_force_rmse_with']:.1f} N there)")
    fit = dict(newp.fit or {})
    fit["backlash_mass"] = dict(tm)
    return with_tie_rod_mass(newp, tm["m_t"]).model_copy(update={"fit": fit})
