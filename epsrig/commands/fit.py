"""`epsrig fit friction|lugre|frf`: identification from logs (docs/explanation/identification.md).

    epsrig fit friction LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json] [--per-log]
    epsrig fit lugre LOG... --params P [--out PARAMS.toml] [--report DIR] [--json]
    epsrig fit frf LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json]

A written params file starts from `--params` (or `config/eps.toml`), replaces what was fitted, records
the provenance under `[fit.<what>]` and is validated by `estimator.params.EpsParams` before it is
written, so it is always a valid `--params` file.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Any

from epsrig.errors import EpsrigError


def add_parser(sub) -> None:
    from epsrig.commands._fit_lugre import run as _lugre

    p = sub.add_parser("fit", help="fit the friction model, LuGre parameters or plant response from logs",
                       description="Offline identification from logs: the 2Q static friction map and "
                       "its eq. (3) linear approximation (friction), the LuGre dynamic parameters "
                       "(lugre), the plant frequency response and J_1m (frf).")
    fsub = p.add_subparsers(title="what", metavar="WHAT", parser_class=type(p))

    pf = fsub.add_parser("friction", help="2Q/4Q static map + eq. (3) six parameters with 95 %% CIs",
                         description="Fit the static friction map (paper Fig. 4) and its linear "
                         "approximation eq. (3) from constant-speed preload logs. Windows come from "
                         "procedure events, or from the signals alone for imported logs. Dynamic logs "
                         "(sweeps) are left out of the static map with a note. With preloads of both "
                         "signs the map has a signed load axis (4 quadrants, eq. 3 per quadrant) and the "
                         "motor torque-gain error is fitted against kr+/kr- (written as "
                         "mechanics.T_em_gain when it is determined and significant).")
    _common(pf)
    pf.add_argument("--per-log", action="store_true",
                    help="fit each log on its own (in parallel over the cores) and print a table")
    pf.add_argument("--jobs", type=int, default=0, metavar="N", help="worker processes for --per-log (0: all cores)")
    pf.add_argument("--with", dest="with_effects", action="append", default=[], metavar="EFFECT",
                    help="add a model effect (see `epsrig effects`), fitted jointly with eq. (3); repeatable")
    pf.add_argument("--effect-file", action="append", default=[], metavar="FILE",
                    help="user-defined effects for --with (repeatable)")
    pf.add_argument("--keep-lugre", action="store_true",
                    help="with --with: keep the LuGre parameters and estimator settings of --params (default: "
                    "refit them with the effects on the logs among LOG that they were fitted on)")
    pf.add_argument("--map", dest="map_kind", choices=("auto", "2q"), default="auto",
                    help="auto: a 4-quadrant map (signed load axis) when the preloads have both signs, "
                    "else the 2Q map; 2q: always the 2Q map over |F_r| (default auto)")
    pf.add_argument("--no-torque-gain", dest="torque_gain", action="store_false",
                    help="report the motor torque-gain error (preloads of both signs) but do not write it "
                    "as mechanics.T_em_gain: the friction fit then absorbs it")
    _force(pf)
    pf.set_defaults(func=_friction)

    pl = fsub.add_parser("lugre", help="LuGre sigma0, sigma1_0, omega_sigma1 from dynamic logs",
                         description="Fit the LuGre parameters (eq. 2) by simulation-error minimisation "
                         "over the estimator's compiled friction model, on sine-sweep or presliding logs; "
                         "the static part comes from --params.")
    _common(pl, params_required=True)
    pl.add_argument("--fit", default="sigma0,sigma1_0,omega_sigma1", metavar="NAMES",
                    help="comma-separated LuGre parameters to fit (default: all three)")
    _force(pl)
    pl.set_defaults(func=_lugre)

    pq = fsub.add_parser("frf", help="plant frequency response (H1, coherence) and J_1m",
                         description="Frequency response of freq-response logs (H1 estimate and "
                         "coherence), compared with the 1-mass and 2-mass models, and a fit of J_1m.")
    _common(pq)
    pq.add_argument("--coh-min", type=float, default=0.9, metavar="COH",
                    help="least coherence of the frequencies the J_1m fit uses (default 0.9)")
    pq.set_defaults(func=_frf)

    def _no_what(args) -> int:
        p.print_help(sys.stderr)
        return 2

    p.set_defaults(func=_no_what)


def _force(p) -> None:
    p.add_argument("--force", action="store_true",
                   help="pool logs that the checks say come from different units (metadata, or for friction "
                   "a per-log eq. (3) fit outside the others' intervals): warn instead of stop; faulted and "
                   "unsuitable logs are left out all the same")


def _common(p, params_required: bool = False) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log(s); several logs of one unit are pooled")
    p.add_argument("--params", required=params_required, metavar="PARAMS",
                   help="EPS params file to start from " + (
                       "(required: the static friction comes from it, e.g. from `epsrig fit friction`)"
                       if params_required else "(default: eps.toml of the config, the paper's values)"))
    p.add_argument("--out", metavar="PARAMS", help="write the fitted params file here")
    p.add_argument("--report", metavar="DIR", help="write PNG plots and report.html here")
    p.add_argument("--json", action="store_true", help="the result as one JSON document on stdout")


# ---------------------------------------------------------------------------------------------------
# params files
def base_params(path: str | None):
    """The validated params to start from: `--params` or config/eps.toml. The returned model
    carries the file's own table as `_doc` (see `params_doc_of`)."""
    from epsrig.config import read_toml, resolve
    from estimator.params import load_params

    path = resolve(path or "eps")
    params = load_params(path)
    object.__setattr__(params, "_epsrig_doc", read_toml(path))
    return params


def params_doc_of(params) -> dict:
    """The table a written params file starts from: the input file's own keys (not every default
    of the schema, so that a written file stays valid when defaults or optional sections of other
    parts change), else the model's explicitly set fields."""
    import copy

    doc = getattr(params, "_epsrig_doc", None)
    if doc is None:
        doc = params.model_dump(exclude_unset=True)
    return copy.deepcopy(doc)


def _strip_none(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _strip_none(v) for k, v in o.items() if v is not None}
    if isinstance(o, list):
        return [_strip_none(v) for v in o if v is not None]
    if hasattr(o, "tolist"):
        return o.tolist()
    return o


def write_params(path: str | Path, doc: dict) -> Path:
    """Validate `doc` against EpsParams and write it as TOML (tomli_w)."""
    import tomli_w

    from epsrig.config import validate
    from estimator.params import EpsParams

    doc = _strip_none(doc)
    validate(doc, EpsParams, str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(b"# written by `epsrig fit`; a valid --params file (estimator/params.py EpsParams)\n")
        tomli_w.dump(doc, f)
    return path


def _warn(msg: str) -> None:
    from epsrig.cli import say

    say(f"epsrig: warning: {msg}")


def _note(notes: list[str], msg: str, quiet: bool = False) -> None:
    notes.append(msg)
    if not quiet:
        from epsrig.cli import say

        say(f"note: {msg}")


# ---------------------------------------------------------------------------------------------------
# fit friction
def collect_windows(paths: list[str], mech, notes: list[str], quiet: bool = False):
    """Measuring windows of every static log; dynamic logs are returned apart (for effect fits).

    Returns (windows, per_log_info, dynamic_paths)."""
    from identification.segments import is_dynamic, log_windows
    from identification.static_map import dropped_levels

    windows, info, dynamic = [], [], []
    for path in paths:
        if not Path(path).exists():
            raise EpsrigError(f"{path}: no such log file")
        ws, meta = log_windows(path, mech)
        proc = meta.get("procedure", "")
        if is_dynamic(meta) or (not ws.windows and not ws.rejected and proc not in ("preload-id", "")):
            dynamic.append(path)
            _note(notes, f"{path}: dynamic log ({proc or 'no constant-speed windows'}) left out of the "
                  "static map", quiet)
            continue
        rej = ", ".join(f"{v} {k}" for k, v in sorted(ws.rejected.items()))
        info.append({"log": str(path), "source": ws.source, "windows": len(ws.windows),
                     "rejected": dict(ws.rejected)})
        if rej:
            _note(notes, f"{path}: {len(ws.windows)} windows ({ws.source}), rejected: {rej}", quiet=True)
        info[-1]["dropped"] = dropped_levels(ws.dropped, ws.windows)
        windows += ws.windows
    return windows, info, dynamic


def fit_friction_logs(paths: list[str], params, quiet: bool = False, torque_gain: bool = True,
                      four_quadrant: bool = True, pool_check: str | None = None) -> dict:
    """The pooled friction fit: windows, torque-gain error, eq. (3) fit, static map (4Q with both load
    signs). Returns a context dict with the JSON document (`doc`), the params-file dict
    (`params_doc`) and the pieces (for reports and for effect fits: `windows`, `fit`, `map`,
    `dynamic`, `params`). `torque_gain` false: g is reported, not written (nor corrected for);
    `four_quadrant` false: the 2Q map whatever the load signs. `pool_check` "stop" or "warn": the
    logs are checked to come from one unit first (`identification.pooling`; None: not checked)."""
    from identification.linear_fit import fit_linear
    from identification.static_map import both_load_signs, build_static_map, fit_quadrants
    from identification.torque_gain import corrected, fit_torque_gain

    mech = params.mechanics
    notes: list[str] = []
    agreement = None
    if pool_check and len(paths) > 1:
        from identification import pooling

        _, screened, facts = pooling.screen(paths, "static")
        for n in screened:
            _note(notes, n, quiet)
        pooling.enforce(pooling.metadata_mismatch(facts), pool_check == "warn", _warn)
    windows, info, dynamic = collect_windows(paths, mech, notes, quiet)
    if pool_check and len(paths) > 1:
        agreement = pooling.static_agreement(windows, paths)
        pooling.enforce(agreement.message, pool_check == "warn", _warn)
    if not windows:
        n_rej = sum(sum(i["rejected"].values()) for i in info)
        why = "; ".join(f"{k}: {v}" for i in info for k, v in i["rejected"].items())
        e = EpsrigError(f"no usable measuring window ({len(dynamic)} dynamic, "
                        f"{n_rej} candidate windows rejected{': ' + why if why else ''})")
        return _sliding_fit(paths, params, notes, info, dynamic, e, quiet)
    k_b = mech.T_em_gain
    tg = fit_torque_gain(windows, k_b)
    tg["written"] = bool(torque_gain and tg["determined"] and tg["significant"])
    if tg["written"]:  # the map and eq. (3) are then of the friction, not of friction + g T_em
        windows = corrected(windows, tg["value"], k_b)
        tg["T_em_gain"] = k_b * (1.0 + tg["value"])
    try:
        fit = fit_linear(windows)
    except EpsrigError as e:  # the windows cannot give eq. (3): the gross-sliding samples may
        return _sliding_fit(paths, params, notes, info, dynamic, e, quiet)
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
    params_doc = params_doc_of(params)
    params_doc["friction"] = dict(p_out)
    params_doc["friction_map"] = smap.to_params()
    params_doc.setdefault("fit", {})
    params_doc["fit"]["friction"] = {"logs": [str(x) for x in paths], "rmse": fit.rmse,
                                     "n_windows": len(windows), "ci95": fit.ci95, "map": doc["map"]}
    if tg["written"]:
        params_doc.setdefault("mechanics", {})["T_em_gain"] = tg["T_em_gain"]
        params_doc["fit"]["torque_gain"] = {"logs": [str(x) for x in paths], "g": tg["value"], "ci95": tg["ci95"],
                                            "method": tg["method"]}
    return {"doc": doc, "params_doc": params_doc, "windows": windows, "fit": fit, "map": smap,
            "dynamic": dynamic, "params": params, "notes": notes}


def _sliding_fit(paths, params, notes, info, dynamic, why: EpsrigError, quiet: bool) -> dict:
    """Eq. (3) from the gross-sliding samples of the static logs (`identification.effect_fit`, the
    fit `epsrig investigate` falls back to) when the windows cannot give it: no static map then, and
    one note saying so. Refuses (one line) when the logs have no sliding samples either."""
    from identification.effect_data import prepare_log
    from identification.effect_fit import fit_effects
    from identification.linear_fit import PARAM_NAMES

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
          f"blocks of {', '.join(map(str, static))} instead (no static map written)", quiet)
    params_doc = params_doc_of(params)
    params_doc["friction"] = dict(p_out)
    params_doc.pop("friction_map", None)  # a map of other logs would override the new eq. (3)
    params_doc.setdefault("fit", {})["friction"] = {"logs": [str(x) for x in paths], "rmse": fr.rmse,
                                                   "n_windows": 0, "ci95": ci, "method": "sliding samples"}
    doc = {"params": p_out, "ci95": ci, "rmse": fr.rmse, "se": {k: (h[1] - h[0]) / 3.92 for k, h in ci.items()},
           "metrics": {}, "n_windows": 0, "logs": info, "dynamic_logs": [str(d) for d in dynamic], "map": "none",
           "method": "sliding samples", "notes": notes}
    return {"doc": doc, "params_doc": params_doc, "windows": [], "fit": None, "map": None,
            "dynamic": dynamic, "params": params, "notes": notes}


def _friction(args) -> int:
    from epsrig.cli import emit_json, say

    params = base_params(args.params)
    if args.with_effects or args.effect_file:  # a bad effect name or effect file stops before the fit
        from estimator.effects import library

        lib = library(args.effect_file)
        unknown = [n for n in args.with_effects if n not in lib]
        if unknown:
            raise EpsrigError(f"--with {unknown[0]}: unknown effect (known: {', '.join(sorted(lib))}; "
                              "see `epsrig effects`)")
    if args.per_log:
        return _friction_per_log(args, params)
    ctx = fit_friction_logs(args.logs, params, quiet=args.json, torque_gain=args.torque_gain,
                            four_quadrant=args.map_kind == "auto", pool_check="warn" if args.force else "stop")
    doc, params_doc = ctx["doc"], ctx["params_doc"]
    if args.with_effects:  # eq. (3) refitted jointly with model effects, then LuGre again (_fit_effects.py)
        from epsrig.commands._fit_effects import refit_with
        from identification.pooling import screen

        logs, left, _ = screen(args.logs, "compare")  # a faulted run's samples after the fault are no data
        for n in left if not args.json else ():
            say(f"note: {n} (of the joint fit with the effects)")
        eff_doc, params_doc, more = refit_with(params, params_doc, logs, args.with_effects, args.effect_file,
                                               keep_lugre=args.keep_lugre)
        doc = {**doc, "static_fit": {k: doc[k] for k in ("params", "ci95", "rmse")}, **eff_doc,
               "notes": [*doc["notes"], *left, *more]}
    if args.out:
        write_params(args.out, params_doc)
        doc["out"] = str(args.out)
    if args.report and ctx["fit"] is not None:
        from identification.report import friction_report

        doc["report"] = str(friction_report(args.report, ctx["windows"], ctx["fit"], ctx["map"]))
    if args.json:
        emit_json(doc)
    else:
        _print_friction(doc, say)
    return 0


def _print_friction(doc: dict, say) -> None:
    units = {"k0": "Nm", "kw": "Nms/rad", "kr": "Nm/N"}
    for i in doc["logs"]:
        rej = ", ".join(f"{v} {k}" for k, v in sorted(i["rejected"].items()))
        say(f"{i['log']}: {i['windows']} windows from {i['source']}" + (f"; rejected: {rej}" if rej else ""))
        for line in i.get("dropped", ()):
            say(f"  {line}")
    say(f"eq. (3) from the gross-sliding samples, rmse {doc['rmse']:.4g} Nm" if doc.get("method") == "sliding samples"
        else f"eq. (3) from {doc['n_windows']} windows, rmse {doc['rmse']:.4g} Nm")
    tested = [r for r in (doc.get("pooling") or {}).get("logs", []) if r.get("tested")]
    if tested and not doc["pooling"]["disagreeing"]:
        say(f"one unit: each log's eq. (3) within the other logs' intervals (Wald test, smallest p "
            f"{min(r['p'] for r in tested):.2g}, level {doc['pooling']['level']:g})")
    searched = doc.get("searched", {})
    for k, v in doc["params"].items():
        unit = units.get(k[:2], "") if "." not in k else ""
        if k in doc["ci95"]:
            lo, hi = doc["ci95"][k]
            say(f"  {k:7s} = {v:11.4e} {unit:8s} 95 % CI [{lo:.4e}, {hi:.4e}]")
        elif "grid" in searched.get(k, {}):
            s = searched[k]
            g = s["grid"]
            say(f"  {k:7s} = {v:11.4e} {unit:8s} searched: grid {g[0]:.4g} .. {g[-1]:.4g} ({len(g)} points), "
                f"bounds [{s['bounds'][0]:.4g}, {s['bounds'][1]:.4g}]")
        else:
            say(f"  {k:7s} = {v:11.4e} {unit:8s} (no CI)")
    for line in _gain_lines(doc):
        say(line)
    if doc.get("lugre_note"):
        say(f"note: {doc['lugre_note']}")
    for k, v in (doc.get("lugre_refit") or {}).get("params", {}).items():
        lo, hi = doc["lugre_refit"]["ci95"][k]
        say(f"  {k:12s} = {v:.4g}  95 % CI [{lo:.4g}, {hi:.4g}]")
    tm = doc.get("backlash_mass")
    if tm:
        say(f"backlash: m_t = {tm['m_t']:.3g} kg from the rack-force estimate of {', '.join(map(str, tm['logs']))} "
            f"(RMS {tm['rack_force_rmse_without']:.1f} -> {tm['rack_force_rmse_with']:.1f} N there)")
    for k in ("out", "report"):
        if k in doc:
            say(f"{k}: {doc[k]}")


def _gain_lines(doc: dict) -> list[str]:
    """The 4Q quadrants and the torque-gain error of `fit friction`'s text output."""
    from identification.torque_gain import text_lines

    q = doc.get("quadrants", {})
    lines = [f"  4Q {k}: k0 {c['k0']:.4e} Nm, kw {c['kw']:.4e} Nms/rad, kr {c['kr']:.4e} Nm/N "
             f"({q['n_windows'][k]} windows)" for k, c in q.get("params", {}).items()]
    return lines + (text_lines(doc["torque_gain_error"]) if "torque_gain_error" in doc else [])


def _fit_one(path: str, params_json: str) -> dict:
    """Worker of --per-log: one log, one fit (runs in a child process)."""
    import json

    from epsrig.config import validate
    from estimator.params import EpsParams

    doc = json.loads(params_json)
    params = validate(doc, EpsParams, "params")
    object.__setattr__(params, "_epsrig_doc", doc)
    try:
        ctx = fit_friction_logs([path], params, quiet=True)
    except EpsrigError as e:
        return {"log": path, "error": str(e)}
    d = ctx["doc"]
    return {"log": path, "params": d["params"], "ci95": d["ci95"], "rmse": d["rmse"],
            "n_windows": d["n_windows"], "params_doc": ctx["params_doc"]}


def _friction_per_log(args, params) -> int:
    import json
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm import tqdm

    from epsrig.cli import emit_json, say

    pj = json.dumps(_strip_none(params_doc_of(params)))
    jobs = args.jobs or os.cpu_count() or 1
    jobs = max(1, min(jobs, len(args.logs)))
    rows: dict[str, dict] = {}
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futs = {ex.submit(_fit_one, str(p), pj): str(p) for p in args.logs}
        for fut in tqdm(as_completed(futs), total=len(futs), desc="fit friction", unit="log",
                        file=sys.stderr, disable=None):
            rows[futs[fut]] = fut.result()
    ordered = [rows[str(p)] for p in args.logs]
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for r in ordered:
            if "params_doc" in r:
                r["out"] = str(write_params(out / (Path(r["log"]).stem + ".toml"), r["params_doc"]))
    for r in ordered:
        r.pop("params_doc", None)
    n_bad = sum("error" in r for r in ordered)
    if args.json:
        emit_json({"logs": ordered, "failed": n_bad})
    else:
        names = ("k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg")
        w = max(12, *(len(Path(r["log"]).name) for r in ordered))
        say(f"{'log':{w}s} {'win':>4s} " + " ".join(f"{k:>10s}" for k in names) + f" {'rmse':>9s}")
        for r in ordered:
            name = Path(r["log"]).name
            if "error" in r:
                say(f"{name:{w}s} error: {r['error']}")
                continue
            say(f"{name:{w}s} {r['n_windows']:4d} " + " ".join(f"{r['params'][k]:10.3e}" for k in names)
                + f" {r['rmse']:9.2e}")
    if n_bad == len(ordered):
        raise EpsrigError(f"no log could be fitted ({n_bad} of {len(ordered)} failed; first: "
                          f"{ordered[0]['error']})")
    return 0


# ---------------------------------------------------------------------------------------------------
# fit lugre
# ---------------------------------------------------------------------------------------------------
# fit frf
def _frf(args) -> int:
    import numpy as np

    from epsrig.cli import emit_json, say
    from identification.frf import FRF_OPTIONAL, FRF_REQUIRED, analyse
    from identification.lugre_fit import dynamic_t_range
    from identification.measured import read_log

    params = base_params(args.params)
    mech = params.mechanics
    results = []
    for path in args.logs:
        lg = read_log(path, FRF_REQUIRED, FRF_OPTIONAL)
        try:
            results.append(analyse(lg.signals, mech, t_range=dynamic_t_range(lg.events), coh_min=args.coh_min))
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
           "J_1m_nominal": params.mechanics.J_1m,
           "b_eq": r0.b_eq, "k_eq": r0.k_eq, "k_lm": r0.k_lm, "d_lm": r0.d_lm, "column": r0.column,
           "bins_used": int(r0.used.sum()), "fit_rel_rmse": r0.fit_rmse,
           "model_error": {k: r0.model_error(k) for k in r0.models},
           "per_log": [{"log": str(p), "J_1m": r.J_1m, "ci95": r.ci95_J, "ci95_total": r.ci95_J_total,
                        "J_bands": list(r.J_bands)} for p, r in
                       zip(args.logs, results, strict=True)],
           "notes": [n for r in results for n in r.notes]}
    if args.out:
        pd = params_doc_of(params)
        pd.setdefault("mechanics", {})["J_1m"] = J
        pd.setdefault("fit", {})["frf"] = {"logs": [str(x) for x in args.logs], "ci95_J_1m": [J - h, J + h]}
        write_params(args.out, pd)
        doc["out"] = str(args.out)
    if args.report:
        from identification.report import frf_report

        doc["report"] = str(frf_report(args.report, results[0], params.mechanics.J_1m))
    if args.json:
        emit_json(doc)
    else:
        say(f"J_1m = {J:.4e} kg m^2, 95 % CI [{J - h:.4e}, {J + h:.4e}] from the noise, "
            f"[{J - h_tot:.4e}, {J + h_tot:.4e}] with the band difference (nominal "
            f"{params.mechanics.J_1m:.4e}); {int(r0.used.sum())} coherent bins")
        lo, hi = r0.J_bands
        say(f"  bands: J_1m {lo:.4e} below, {hi:.4e} above the middle bin; an error common to all bands "
            f"(T_em gain, spectral bias) is in neither interval")
        for k, v in doc["model_error"].items():
            say(f"  {k} model: median |H| error {100 * v:.1f} %")
        for n in doc["notes"]:
            say(f"note: {n}")
        for k in ("out", "report"):
            if k in doc:
                say(f"{k}: {doc[k]}")
    return 0

