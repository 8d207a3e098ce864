"""The estimator over a whole log at once (arrays in, arrays out): the same compiled step as the
online `Estimator` (`estimator.core`), looped inside numba, and the RTS smoother over its result
(non-causal: the reference for what any causal estimator could do on that log)."""

from __future__ import annotations

import numpy as np

from epsrig.errors import EpsrigError
from estimator.core import N_OUT, OUT_NAMES, _rts, _run, build_config, initial_state
from estimator.layout import Cfg
from estimator.observer import rts_gain

_REQUIRED = ("T_sen", "T_em", "omega_rot", "phi_rot")


def _col(signals: dict, name: str, n: int, default: float) -> np.ndarray:
    v = signals.get(name)
    if v is None:
        return np.full(n, default)
    v = np.ascontiguousarray(np.asarray(v, dtype=float))
    if v.shape != (n,):
        raise EpsrigError(f"signal {name}: length {v.shape} differs from T_sen ({n},)")
    return v


def estimate_log_arrays(params, signals: dict, fc: bool = True, *, fs: float | None = None,
                        mode: str = "rack_force", adapt: bool | None = None, T_extra=None,
                        settings=None, smoother: bool = False) -> dict:
    """Offline estimator over whole arrays (identical to stepping `Estimator` online).

    `signals`: dict with T_sen, T_em, omega_rot, phi_rot (and F_r for mode="friction"; optional "t").
    `T_extra`: per-sample effect torque (Nm) or None. `fs` defaults to the estimator setting; when the
    signals carry "t", the sample rate is checked against it.
    Returns a dict of arrays: every name of OUT_NAMES (F_r_hat, T_f_hat, F_r_raw, T_f_model, z, ...),
    plus F_r_smooth (and omega_smooth, phi_smooth) when smoother=True: the RTS smoother on the same
    extended model with the same compensated input u (non-causal reference).
    """
    for name in _REQUIRED:
        if name not in signals:
            raise EpsrigError(f"estimate: signal {name} missing (needs {', '.join(_REQUIRED)})")
    n = np.asarray(signals["T_sen"]).shape[0]
    cfg, design = build_config(params, fs, fc, mode, adapt, settings)
    rate = 1.0 / cfg[Cfg.dt]
    t = signals.get("t")
    if t is not None and len(t) > 2:
        dt_med = float(np.median(np.diff(np.asarray(t, float))))
        if dt_med > 0 and abs(dt_med * rate - 1.0) > 0.05:
            raise EpsrigError(f"estimate: log sample rate {1 / dt_med:.1f} Hz differs from estimator fs "
                              f"{rate:.1f} Hz (set estimator.fs)")
    cols = [_col(signals, s, n, np.nan) for s in _REQUIRED]
    Tx = _col({"T_extra": T_extra} if T_extra is not None else {}, "T_extra", n, 0.0)
    if mode == "friction" and "F_r" not in signals:
        raise EpsrigError("estimate: friction mode needs the measured signal F_r")
    Fm = _col(signals, "F_r", n, np.nan) if mode == "friction" else np.full(n, np.nan)
    st = initial_state()
    out = np.empty((N_OUT, n))
    _run(st, cfg, *cols, Tx, Fm, out)
    res = {name: out[i] for i, name in enumerate(OUT_NAMES)}
    if smoother:
        s = settings if settings is not None else params.estimator
        res.update(rts_smooth(design, res, lead_samples=s.output_lead * rate))
    res["observer_gain"] = design.K
    return res


def rts_smooth(design, res: dict, lead_samples: float = 0.0) -> dict:
    """RTS smoother over the causal run `res` (its u and filtered states phi_hat, omega_hat, F_r_raw,
    F_r_rate), on the same extended model. Non-causal, so the output synchronisation (`output_lead`)
    is an exact time shift: F_r_smooth[k] = x_s,F(t_k + lead) (linear interpolation, end held)."""
    xf = np.ascontiguousarray(np.column_stack([res["phi_hat"], res["omega_hat"], res["F_r_raw"],
                                               res["F_r_rate"]]))
    u = np.ascontiguousarray(res["u"])
    good = np.isfinite(xf).all(axis=1) & np.isfinite(u)
    xs = np.full_like(xf, np.nan)
    if good.sum() > 1:
        i0 = int(np.argmax(good))
        sub = np.ascontiguousarray(xf[i0:])
        out = np.empty_like(sub)
        _rts(design.Ad, design.Bd, rts_gain(design), np.ascontiguousarray(u[i0:]), sub, out)
        xs[i0:] = out
    F = xs[:, 2]
    if lead_samples > 0:
        idx = np.arange(F.size, dtype=float)
        ok = np.isfinite(F)
        if ok.sum() > 1:
            F = np.where(ok, np.interp(idx + lead_samples, idx[ok], F[ok]), np.nan)
    return {"F_r_smooth": F, "omega_smooth": xs[:, 1], "phi_smooth": xs[:, 0]}
