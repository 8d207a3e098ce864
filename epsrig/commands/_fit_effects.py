"""`epsrig fit friction LOG... --with EFFECT`: what follows the windows fit once effects are in the
model. One implementation, for the command and for `investigate`:

1. eq. (3) refitted jointly with the effects on the gross-sliding samples of all logs
   (`identification.effect_fit.fit_with_effects`);
2. for `backlash`, its tie-rod mass on the rack-force estimate of the dynamic logs, where the term
   acts (`identification.backlash_fit`): the block fit of step 1 does not resolve the ~8 ms gap
   crossings;
3. the LuGre parameters and the rig's estimator settings fitted again with the effects, on the logs
   `[fit.lugre]` records, unless `keep_lugre` (`_fit_lugre.refit_with_effects`).
"""

from __future__ import annotations

from pathlib import Path


def refit_with(start, params_doc: dict, paths: list[str], effects: list[str], effect_files=(),
               keep_lugre: bool = False) -> tuple[dict, dict, list[str]]:
    """`start`: the params the user gave (its LuGre record says which logs LuGre came from);
    `params_doc`: the params-file dict of the windows fit. Returns (the JSON entries of the effects
    fit, the params-file dict with the effects, notes)."""
    from epsrig.commands._fit_lugre import refit_with_effects
    from identification.effect_fit import fit_with_effects

    newp, _, doc, logs = fit_with_effects(params_doc, paths, effects, effect_files)
    notes = [doc.pop("note")]
    if "backlash" in effects:
        newp = _tie_rod_mass(newp, logs, doc, notes)
    out = newp.model_dump()
    if keep_lugre:
        return doc, out, notes
    lug, note = refit_with_effects(start, newp, paths)
    notes += [note] if note else []
    doc["lugre_note"] = note or None
    if lug is not None:
        out = lug.update_doc(out)
        doc["lugre_refit"] = {"params": lug.fit.params, "ci95": lug.fit.ci95, "logs": lug.logs, **lug.est_doc}
        notes += lug.notes
    return doc, out, notes


def _tie_rod_mass(newp, logs, doc: dict, notes: list[str]):
    """The backlash term's tie-rod mass m_t from the rack-force estimate of the dynamic `logs` (the
    joint fit's, prepared once; JSON `backlash_mass`, [fit.backlash_mass]); unchanged when no log
    crosses the gap dynamically."""
    from identification.backlash_fit import fit_tie_rod_mass, with_tie_rod_mass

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
