"""Fit friction: the static friction map (paper Fig. 4) and eq. (3) from constant-speed preload logs,
then, with effects, eq. (3) refitted jointly with them (`_effects.refit_with`).

The measuring windows come from procedure events, or from the signals alone for imported logs;
dynamic logs (sweeps) are left out of the static map with a note. With preloads of both signs the
map has a signed load axis (4 quadrants, eq. 3 per quadrant) and the motor torque-gain error is
fitted against kr+/kr-.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from epsrig import console
from epsrig.errors import EpsrigError
from epsrig.jsonable import json_values
from estimator.effects import library
from estimator.params import EpsParams
from identification import pooling
from identification.effect_data import prepare_log
from identification.effect_fit import fit_effects
from identification.linear_fit import PARAM_NAMES, UNITS, LinearFit, fit_linear
from identification.report import friction_report
from identification.segments import is_dynamic, log_windows
from identification.static_map import (
    StaticMap,
    both_load_signs,
    build_static_map,
    dropped_levels,
    fit_quadrants,
)
from identification.torque_gain import corrected, fit_torque_gain, text_lines

from ._effects import refit_with
from ._params import ParamsFile, as_params_file, write_params

Say = Callable[[str], None]


@dataclass
class FrictionFit:
    """One `fit friction`: `doc` is its JSON document, `params_doc` the params-file table to write;
    the pieces for reports and effect fits (`windows`, `fit`, `map`: None for the sliding-sample
    fit) and the `dynamic` logs left out of the static map."""

    doc: dict
    params_doc: dict
    params: EpsParams
    windows: list
    fit: LinearFit | None
    map: StaticMap | None
    dynamic: list[str]

    @property
    def notes(self) -> list[str]:
        return self.doc["notes"]

    def to_json(self) -> dict:
        """What `epsrig fit friction --json` prints."""
        return json_values(self.doc)

    def lines(self) -> list[str]:
        """What `epsrig fit friction` prints."""
        return friction_lines(self.doc)

    def __repr__(self) -> str:
        d = self.doc
        if "static_fit" in d:  # refitted with effects on the sliding samples of every log
            what = (f"eq. (3) with {', '.join(e['name'] for e in d['effects'])} on the gross-sliding samples "
                    f"of {len(d['logs']) + len(d['dynamic_logs'])} log(s)")
        elif d.get("method") == "sliding samples":
            what = f"eq. (3) on the gross-sliding samples of {len(d['logs'])} log(s)"
        else:
            what = f"eq. (3) from {d['n_windows']} windows of {len(d['logs'])} log(s), map {d['map']}"
        return "\n".join([f"<FrictionFit: {what}, rmse {d['rmse']:.4g} Nm>", *param_lines(d)])


def _note(notes: list[str], msg: str, say: Say | None) -> None:
    notes.append(msg)
    if say is not None:
        say(f"note: {msg}")


def check_effects(names: Sequence[str], effect_files: Sequence[str] = ()) -> None:
    """A bad effect name or effect file stops before any fit."""
    if not (names or effect_files):
        return
    lib = library(list(effect_files))
    unknown = [n for n in names if n not in lib]
    if unknown:
        raise EpsrigError(f"--with {unknown[0]}: unknown effect (known: {', '.join(sorted(lib))}; "
                          "see `epsrig effects`)")


def fit_friction(logs: Sequence[str], params: ParamsFile | EpsParams | str | None = None, *,
                 with_effects: Sequence[str] = (), effect_files: Sequence[str] = (), keep_lugre: bool = False,
                 torque_gain: bool = True, map_kind: str = "auto", force: bool = False, out=None, report=None,
                 quiet: bool = False, say: Say = console.say) -> FrictionFit:
    """`epsrig fit friction LOG...`: the pooled windows fit, then with `with_effects` the joint refit
    (LuGre again with the effects unless `keep_lugre`); writes the params file `out` and the report
    folder `report` when given. `map_kind` "auto" (4Q with preloads of both signs) or "2q";
    `torque_gain` false: the gain error is reported, not written; `force`: logs of other units are
    pooled with a warning. `quiet`: notes are not said as they come (warnings are)."""
    src = as_params_file(params)
    check_effects(with_effects, effect_files)
    if map_kind not in ("auto", "2q"):
        raise EpsrigError(f"map_kind {map_kind!r}: 'auto' or '2q'")
    paths = [str(p) for p in logs]
    res = fit_friction_logs(paths, src, quiet=quiet, torque_gain=torque_gain, four_quadrant=map_kind == "auto",
                            pool_check="warn" if force else "stop", say=say)
    if with_effects:
        res = _with_effects(res, src.params, paths, list(with_effects), list(effect_files), keep_lugre,
                            None if quiet else say)
    if out:
        write_params(out, res.params_doc)
        res.doc["out"] = str(out)
    if report and res.fit is not None:
        res.doc["report"] = str(friction_report(report, res.windows, res.fit, res.map))
    return res


def _with_effects(res: FrictionFit, start: EpsParams, paths: list[str], effects: list[str], effect_files: list[str],
                  keep_lugre: bool, say: Say | None) -> FrictionFit:
    """eq. (3) refitted jointly with the effects on the logs without a fault (a faulted run's samples
    after the fault are no data), then LuGre again with them."""
    logs, left, _ = pooling.screen(paths, "compare")
    for n in left if say is not None else ():
        say(f"note: {n} (of the joint fit with the effects)")
    r = refit_with(start, res.params_doc, logs, effects, effect_files, keep_lugre=keep_lugre)
    doc = res.doc
    doc = {**doc, "static_fit": {k: doc[k] for k in ("params", "ci95", "rmse")}, **r.doc,
           "notes": [*doc["notes"], *left, *r.notes]}
    return replace(res, doc=doc, params_doc=r.params_doc)


def collect_windows(paths: list[str], mech, notes: list[str], quiet: bool = False, say: Say = console.say):
    """Measuring windows of every static log; dynamic logs are returned apart (for effect fits).

    Returns (windows, per_log_info, dynamic_paths)."""
    windows, info, dynamic = [], [], []
    for path in paths:
        if not Path(path).exists():
            raise EpsrigError(f"{path}: no such log file")
        ws, meta = log_windows(path, mech)
        proc = meta.get("procedure", "")
        if is_dynamic(meta) or (not ws.windows and not ws.rejected and proc not in ("preload-id", "")):
            dynamic.append(path)
            _note(notes, f"{path}: dynamic log ({proc or 'no constant-speed windows'}) left out of the "
                  "static map", None if quiet else say)
            continue
        rej = ", ".join(f"{v} {k}" for k, v in sorted(ws.rejected.items()))
        info.append({"log": str(path), "source": ws.source, "windows": len(ws.windows),
                     "rejected": dict(ws.rejected), "dropped": dropped_levels(ws.dropped, ws.windows)})
        if rej:
            _note(notes, f"{path}: {len(ws.windows)} windows ({ws.source}), rejected: {rej}", None)
        windows += ws.windows
    return windows, info, dynamic


def fit_friction_logs(paths: list[str], params: ParamsFile | EpsParams, quiet: bool = False, torque_gain: bool = True,
                      four_quadrant: bool = True, pool_check: str | None = None, say: Say = console.say) -> FrictionFit:
    """The pooled friction fit: windows, torque-gain error, eq. (3) fit, static map (4Q with both load
    signs). `torque_gain` false: g is reported, not written (nor corrected for); `four_quadrant`
    false: the 2Q map whatever the load signs. `pool_check` "stop" or "warn": the logs are checked to
    come from one unit first (`identification.pooling`; None: not checked)."""
    src = as_params_file(params)
    params = src.params
    mech = params.mechanics
    notes: list[str] = []
    agreement = None

    def warn(msg: str) -> None:
        say(f"epsrig: warning: {msg}")

    if pool_check and len(paths) > 1:
        _, screened, facts = pooling.screen(paths, "static")
        for n in screened:
            _note(notes, n, None if quiet else say)
        pooling.enforce(pooling.metadata_mismatch(facts), pool_check == "warn", warn)
    windows, info, dynamic = collect_windows(paths, mech, notes, quiet, say)
    if pool_check and len(paths) > 1:
        agreement = pooling.static_agreement(windows, paths)
        pooling.enforce(agreement.message, pool_check == "warn", warn)
    if not windows:
        n_rej = sum(sum(i["rejected"].values()) for i in info)
        why = "; ".join(f"{k}: {v}" for i in info for k, v in i["rejected"].items())
        e = EpsrigError(f"no usable measuring window ({len(dynamic)} dynamic, "
                        f"{n_rej} candidate windows rejected{': ' + why if why else ''})")
        return _sliding_fit(paths, src, notes, info, dynamic, e, None if quiet else say)
    k_b = mech.T_em_gain
    tg = fit_torque_gain(windows, k_b)
    tg["written"] = bool(torque_gain and tg["determined"] and tg["significant"])
    if tg["written"]:  # the map and eq. (3) are then of the friction, not of friction + g T_em
        windows = corrected(windows, tg["value"], k_b)
        tg["T_em_gain"] = k_b * (1.0 + tg["value"])
    try:
        fit = fit_linear(windows)
    except EpsrigError as e:  # the windows cannot give eq. (3): the gross-sliding samples may
        return _sliding_fit(paths, src, notes, info, dynamic, e, None if quiet else say)
    notes += fit.notes
    qfit = fit_quadrants(windows, fit) if four_quadrant and both_load_signs(windows) else None
    smap = build_static_map(windows, qfit or fit, signed=qfit is not None)
    p = fit.params
    clipped = {k: v for k, v in p.items() if v < 0}
    for k in clipped:
        notes.append(f"{k} = {p[k]:.3g} < 0 (not significant: CI {fit.ci95[k]}): written as 0")
    p_out = {k: max(v, 0.0) for k, v in p.items()}
    doc = {"params": p_out, "ci95": fit.ci95, "rmse": fit.rmse, "se": fit.se,
           "metrics": fit.metrics(), "n_windows": len(windows), "logs": info,
           "dynamic_logs": [str(d) for d in dynamic], "map": "4Q" if qfit else "2Q",
           "torque_gain_error": tg, "notes": notes}
    if agreement is not None:
        doc["pooling"] = agreement.to_dict()
    if qfit:
        notes += qfit.notes
        doc["quadrants"] = {"params": qfit.quadrants, "ci95": qfit.ci95, "n_windows": qfit.n}
    params_doc = src.table()
    params_doc["friction"] = dict(p_out)
    params_doc["friction_map"] = smap.to_params()
    params_doc.setdefault("fit", {})
    params_doc["fit"]["friction"] = {"logs": [str(x) for x in paths], "rmse": fit.rmse,
                                     "n_windows": len(windows), "ci95": fit.ci95, "map": doc["map"]}
    if tg["written"]:
        params_doc.setdefault("mechanics", {})["T_em_gain"] = tg["T_em_gain"]
        params_doc["fit"]["torque_gain"] = {"logs": [str(x) for x in paths], "g": tg["value"], "ci95": tg["ci95"],
                                            "method": tg["method"]}
    return FrictionFit(doc, params_doc, params, windows, fit, smap, dynamic)


def _sliding_fit(paths, src: ParamsFile, notes, info, dynamic, why: EpsrigError, say: Say | None) -> FrictionFit:
    """Eq. (3) from the gross-sliding samples of the static logs (`identification.effect_fit`, the
    fit `epsrig investigate` falls back to) when the windows cannot give it: no static map then, and
    one note saying so. Refuses (one line) when the logs have no sliding samples either."""
    params = src.params
    static = [p for p in paths if str(p) not in {str(d) for d in dynamic}]
    rej = "; ".join(f"{k}: {v}" for i in info for k, v in i["rejected"].items())
    head = f"{', '.join(map(str, paths))}: {why}" + (f" (windows rejected: {rej})" if rej and rej not in str(why) else "")
    if not static:
        raise EpsrigError(head)
    try:
        _, fr = fit_effects([prepare_log(p, params) for p in static], params, [])
    except EpsrigError as e:
        raise EpsrigError(f"{head}; the sliding-sample fit fails too: {e}") from None
    # the samples must determine eq. (3) as the windows would have: a gain whose 95 % interval covers
    # zero (one speed level: kw is not seen) is no fit to write
    vague = [k for k in PARAM_NAMES if k not in fr.ci95 or fr.ci95[k] >= abs(fr.values[k])]
    if vague:
        raise EpsrigError(f"{head}; the sliding-sample fit does not determine {', '.join(vague)} either "
                          f"(95 % interval covers zero: " + ", ".join(
                              f"{k} {fr.values[k]:.3g} +- {fr.ci95.get(k, math.inf):.2g}" for k in vague) + ")")
    p_out = {k: max(float(fr.values[k]), 0.0) for k in PARAM_NAMES}
    ci = {k: [fr.values[k] - fr.ci95[k], fr.values[k] + fr.ci95[k]] for k in PARAM_NAMES if k in fr.ci95}
    _note(notes, f"eq. (3) cannot be fitted from the measuring windows ({why}): fitted on {fr.n} gross-sliding "
          f"blocks of {', '.join(map(str, static))} instead (no static map written)", say)
    params_doc = src.table()
    params_doc["friction"] = dict(p_out)
    params_doc.pop("friction_map", None)  # a map of other logs would override the new eq. (3)
    params_doc.setdefault("fit", {})["friction"] = {"logs": [str(x) for x in paths], "rmse": fr.rmse,
                                                   "n_windows": 0, "ci95": ci, "method": "sliding samples"}
    doc = {"params": p_out, "ci95": ci, "rmse": fr.rmse, "se": {k: (h[1] - h[0]) / 3.92 for k, h in ci.items()},
           "metrics": {}, "n_windows": 0, "logs": info, "dynamic_logs": [str(d) for d in dynamic], "map": "none",
           "method": "sliding samples", "notes": notes}
    return FrictionFit(doc, params_doc, params, [], None, None, dynamic)


def friction_lines(doc: dict) -> list[str]:
    """The text of a `fit friction` document."""
    out: list[str] = []
    for i in doc["logs"]:
        rej = ", ".join(f"{v} {k}" for k, v in sorted(i["rejected"].items()))
        out.append(f"{i['log']}: {i['windows']} windows from {i['source']}" + (f"; rejected: {rej}" if rej else ""))
        out += [f"  {line}" for line in i.get("dropped", ())]
    out.append(f"eq. (3) from the gross-sliding samples, rmse {doc['rmse']:.4g} Nm"
               if doc.get("method") == "sliding samples"
               else f"eq. (3) from {doc['n_windows']} windows, rmse {doc['rmse']:.4g} Nm")
    tested = [r for r in (doc.get("pooling") or {}).get("logs", []) if r.get("tested")]
    if tested and not doc["pooling"]["disagreeing"]:
        out.append(f"one unit: each log's eq. (3) within the other logs' intervals (Wald test, smallest p "
                   f"{min(r['p'] for r in tested):.2g}, level {doc['pooling']['level']:g})")
    out += param_lines(doc) + _gain_lines(doc)
    if doc.get("lugre_note"):
        out.append(f"note: {doc['lugre_note']}")
    for k, v in (doc.get("lugre_refit") or {}).get("params", {}).items():
        lo, hi = doc["lugre_refit"]["ci95"][k]
        out.append(f"  {k:12s} = {v:.4g}  95 % CI [{lo:.4g}, {hi:.4g}]")
    tm = doc.get("backlash_mass")
    if tm:
        out.append(f"backlash: m_t = {tm['m_t']:.3g} kg from the rack-force estimate of {', '.join(map(str, tm['logs']))} "
                   f"(RMS {tm['rack_force_rmse_without']:.1f} -> {tm['rack_force_rmse_with']:.1f} N there)")
    return out + [f"{k}: {doc[k]}" for k in ("out", "report") if k in doc]


def param_lines(doc: dict) -> list[str]:
    """One line per fitted parameter: value, unit, and its 95 % CI or the grid it was searched on."""
    out, searched = [], doc.get("searched", {})
    for k, v in doc["params"].items():
        unit = UNITS.get(k[:2], "") if "." not in k else ""
        if k in doc["ci95"]:
            lo, hi = doc["ci95"][k]
            out.append(f"  {k:7s} = {v:11.4e} {unit:8s} 95 % CI [{lo:.4e}, {hi:.4e}]")
        elif "grid" in searched.get(k, {}):
            s = searched[k]
            g = s["grid"]
            out.append(f"  {k:7s} = {v:11.4e} {unit:8s} searched: grid {g[0]:.4g} .. {g[-1]:.4g} ({len(g)} points), "
                       f"bounds [{s['bounds'][0]:.4g}, {s['bounds'][1]:.4g}]")
        else:
            out.append(f"  {k:7s} = {v:11.4e} {unit:8s} (no CI)")
    return out


def _gain_lines(doc: dict) -> list[str]:
    """The 4Q quadrants and the torque-gain error of `fit friction`'s text output."""
    q = doc.get("quadrants", {})
    lines = [f"  4Q {k}: k0 {c['k0']:.4e} Nm, kw {c['kw']:.4e} Nms/rad, kr {c['kr']:.4e} Nm/N "
             f"({q['n_windows'][k]} windows)" for k, c in q.get("params", {}).items()]
    return lines + (text_lines(doc["torque_gain_error"]) if "torque_gain_error" in doc else [])
