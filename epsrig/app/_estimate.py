"""The rack-force estimator of paper Fig. 8 run offline over a log, exactly as it runs online:
LuGre friction compensation, dead zone, limiter, linear disturbance observer, output filter, time
sync (`estimator`), with the params' effects; the error figures against the load cell where the
log has F_r, and the estimate written as a log on request."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig import console
from epsrig.config import resolve
from epsrig.errors import EpsrigError
from epsrig.log import LogReader, LogWriter
from estimator.effects import estimate_with_effects, log_effect_signals
from estimator.params import EpsParams, load_params

from ._outputs import per_log_outputs
from ._params import ParamsFile, as_params_file

Say = Callable[[str], None]
#: what the estimator reads from every log (the params' effects may read more: x_r, temp, ...)
NEED = ("T_sen", "T_em", "omega_rot", "phi_rot")
#: the /estimator columns of a written estimate
COLUMNS = ("F_r_hat", "T_f_hat", "F_r_raw", "T_f_model", "z", "T_1m", "limiter", "k0_pos", "k0_neg")


@dataclass
class Estimate:
    """The estimate over one log: `doc` its JSON document (`rmse`, `rmse_rel_rms`, `max_abs` in N
    against F_r, None without F_r), `t` and the estimator's outputs `series` (F_r_hat, T_f_hat, ...)."""

    doc: dict
    t: np.ndarray
    series: dict[str, np.ndarray] = field(repr=False)

    @property
    def F_r_hat(self) -> np.ndarray:
        return self.series["F_r_hat"]

    @property
    def rmse(self) -> float | None:
        """Rack-force RMS error against the load cell (N), None without F_r in the log."""
        return self.doc.get("rmse")

    def to_json(self) -> dict:
        return dict(self.doc)

    def lines(self, several: bool = False) -> list[str]:
        """The text `epsrig estimate` prints for this log (`several`: the log's name leads each line)."""
        d, head, out = self.doc, f"{self.doc['log']}: " if several else "", []
        if d.get("rmse") is not None:
            out.append(f"{head}F_r_hat vs F_r: rmse {d['rmse']:.1f} N, rmse/RMS(F_r) {d['rmse_rel_rms']:.3f}, "
                       f"max |err| {d['max_abs']:.1f} N ({'with' if d['fc'] else 'without'} FC)")
            if "smoother" in d:
                out.append(f"{head}RTS smoother: rmse {d['smoother']['rmse']:.1f} N; causal / smoother "
                           f"{d.get('causal_to_smoother', float('nan')):.2f}")
        if "out" in d:
            out.append(f"wrote {d['out']}")
        return out

    def __repr__(self) -> str:
        figs = f"rmse {self.rmse:.1f} N" if self.rmse is not None else "no F_r"
        return f"<Estimate: {self.doc['log']}, {self.doc['n']} samples, {figs}>"


def errors(F_hat: np.ndarray, F_r: np.ndarray) -> dict | None:
    """RMS and largest error of `F_hat` against `F_r` (N) where both are finite; None where nowhere."""
    ok = np.isfinite(F_hat) & np.isfinite(F_r)
    if ok.sum() == 0:
        return None
    e = F_hat[ok] - F_r[ok]
    rmse = float(np.sqrt(np.mean(e * e)))
    ref = float(np.sqrt(np.mean(F_r[ok] ** 2)))
    return {"rmse": rmse, "rmse_rel_rms": rmse / ref if ref > 0 else None, "max_abs": float(np.max(np.abs(e)))}


def _params_of(params, sets: Sequence[str]) -> ParamsFile:
    """`params` as a ParamsFile, a file's with the KEY=VALUE overrides `sets` applied (read once for
    every log of `estimate_logs`)."""
    if isinstance(params, str | Path):
        path = resolve(params)
        return ParamsFile(load_params(path, list(sets) or None), path=Path(path))
    return as_params_file(params)


def estimate(log: str | Path, params, *, fc: bool = True, smoother: bool = False, out: str | Path | None = None,
             sets: Sequence[str] = (), say: Say = console.say) -> Estimate:
    """`epsrig estimate LOG --params P`: the estimate over one log; `params` a params file or config
    name, a `ParamsFile` or `EpsParams`; `sets` KEY=VALUE overrides of a params file; `out` writes
    the estimate (/signals inputs, /estimator outputs) as a log."""
    pf = _params_of(params, sets)
    P, params_path = pf.params, str(pf.path or "")
    r = LogReader(log)
    names = set(r.signal_names())
    missing = [n for n in NEED if n not in names]
    if missing:
        raise EpsrigError(f"{log}: signal {missing[0]} missing (the estimator needs {', '.join(NEED)})")
    sig = log_effect_signals(r)  # every signal an effect may use (x_r, temp, ...), as online
    t = sig["t"]
    if t.size < 2:
        raise EpsrigError(f"{log}: fewer than 2 samples on /signals")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise EpsrigError(f"{log}: time stamps on /signals do not increase")
    fs = 1.0 / dt
    if abs(fs / P.estimator.fs - 1.0) < 1e-3:  # time-stamp rounding: use the configured rate
        fs = P.estimator.fs
    res = estimate_with_effects(P, sig, fc, fs=fs, smoother=smoother)  # no effects: E's kernel alone
    doc: dict = {"log": str(log), "params": params_path, "fc": fc, "n": int(t.size),
                 "fs": fs, "duration": float(t[-1] - t[0])}
    if "F_r" in names:
        doc.update(_figures(res, np.asarray(sig["F_r"], float), smoother))
    else:
        doc.update({"rmse": None, "rmse_rel_rms": None, "max_abs": None})
        say(f"{log}: no F_r signal - estimate written without error figures")
    if out is not None:
        _write(out, log, P, fc, sig, res, smoother)
        doc["out"] = str(out)
    return Estimate(doc, t, {k: np.asarray(v) for k, v in res.items() if np.ndim(v) == 1})


def _figures(res: dict, F_r: np.ndarray, smoother: bool) -> dict:
    d = dict(errors(res["F_r_hat"], F_r) or {})
    if smoother:
        es = errors(res["F_r_smooth"], F_r)
        if es:
            d["smoother"] = es
            if es["rmse"] > 0 and "rmse" in d:
                d["causal_to_smoother"] = d["rmse"] / es["rmse"]
    return d


def estimate_logs(logs: Sequence[str], params, *, fc: bool = True, smoother: bool = False, out: str | None = None,
                  sets: Sequence[str] = (), say: Say = console.say,
                  each: Callable[[Estimate], None] | None = None) -> list[Estimate]:
    """`estimate` over each of `logs` with one params; `out` with several logs is a folder (DIR/ gets
    LOG-estimate.mcap) or a pattern with {stem}; `each(result)` is called as each log is done (a
    later log's error leaves the earlier results said)."""
    params = _params_of(params, sets)
    outs = per_log_outputs(logs, out, "-estimate.mcap", "est/{stem}.mcap")
    results = []
    for log, o in zip(logs, outs, strict=True):
        results.append(estimate(log, params, fc=fc, smoother=smoother, out=o, say=say))
        if each is not None:
            each(results[-1])
    return results


def _write(out, log, params: EpsParams, fc: bool, sig: dict, res: dict, smoother: bool) -> None:
    cols = list(COLUMNS) + (["F_r_smooth"] if smoother else [])
    meta = {"procedure": "estimate", "source_log": str(log), "model_params": params.model_dump(),
            "estimate_fc": fc}
    t = sig["t"]
    with LogWriter(out, metadata=meta) as w:
        sig_names = [n for n in [*NEED, "F_r"] if n in sig]
        w.add_signals("/signals", sig_names)
        w.write_block("/signals", t, np.column_stack([sig[n] for n in sig_names]))
        w.add_signals("/estimator", cols)
        w.write_block("/estimator", t, np.column_stack([res[c] for c in cols]))
