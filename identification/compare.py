"""Model against measurement (`epsrig compare`).

For each log and each params file:
  * friction: the model (LuGre eq. 2 with the eq. 3 / 2Q-map static level, driven by the measured
    omega_rot and F_r, plus the effects' T_extra) against the friction measured through the torque
    balance, eq. (1d): T_f,meas = T_1m - F_r/i_APA - J_1m domega_rot/dt;
  * rack force: the offline estimator (paper Fig. 8, with the effects) F_r_hat against F_r.
Metrics: RMSE, NRMSE fit % as MATLAB `compare` (100 (1 - |y - y_hat| / |y - mean(y)|)), max error.
Where it fails: the error sliced by regime, each slice's share of the total squared error with a
family-wise p-value against circularly shifted residuals (`residual_null`: what any residual shows by
chance), the worst time windows; the residual's autocorrelation (99 % band +-2.576/sqrt(N), the
share of it its own past predicts) and its prewhitened cross-correlation with each input, as MATLAB
`resid`. A rotor-angle phase slice is made only for an order known beforehand (a
`rotor_angle_ripple` effect in the params) or for a searched order whose share beats the search on
shifted residuals (p < ANGLE_P). Evaluation is on blocks of BLOCK samples
(block means: a zero-phase low-pass that removes sensor noise) of valid samples (no missing signal,
away from the end stops).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from estimator.effects import apply_effect_params, estimate_with_effects, model_terms

from .effect_data import BLOCK, LogData, prepare_log
from .measured import measured_friction
from .residual_null import angle_order, predictable_share, prewhitened, slice_p_values

Z99 = 2.576
CCF_INPUTS = ("T_sen", "T_em", "omega_rot", "F_r", "x_r", "temp")
#: family-wise level at which a slice counts as "where it fails" and a searched rotor-angle order
#: gets its phase slices (1 % keeps a clean log's report free of chance findings in 99 of 100 logs)
SLICE_P = 0.01
ANGLE_P = 0.01


def metrics(y: np.ndarray, yhat: np.ndarray) -> dict:
    y, yhat = np.asarray(y, float), np.asarray(yhat, float)
    ok = np.isfinite(y) & np.isfinite(yhat)
    y, yhat = y[ok], yhat[ok]
    if not len(y):
        return {"rmse": math.nan, "rmse_rel_std": math.nan, "fit_pct": math.nan, "max_abs": math.nan, "n": 0}
    e = y - yhat
    rmse = float(np.sqrt(np.mean(e * e)))
    dev = float(np.linalg.norm(y - y.mean()))
    fit = 100.0 * (1.0 - float(np.linalg.norm(e)) / dev) if dev > 0 else math.nan
    sd = float(np.std(y))
    return {"rmse": rmse, "rmse_rel_std": rmse / sd if sd > 0 else math.nan, "fit_pct": fit,
            "max_abs": float(np.max(np.abs(e))), "bias": float(np.mean(e)), "n": int(len(y))}


# ---------------------------------------------------------------------------------------------------
def sweep_frequency(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Instantaneous frequency (Hz) of an oscillating signal from its rising zero crossings (with a
    hysteresis of 10 % of its spread); NaN where not oscillating."""
    x = np.asarray(x, float) - np.nanmedian(x)
    h = 0.1 * np.nanstd(x)
    f = np.full(len(x), np.nan)
    if not h > 0:
        return f
    state, ups = 0, []
    for i in range(len(x)):
        if state <= 0 and x[i] > h:
            if state < 0:
                ups.append(i)
            state = 1
        elif state >= 0 and x[i] < -h:
            state = -1
    for a, b in zip(ups[:-1], ups[1:], strict=False):
        if t[b] > t[a]:
            f[a:b] = 1.0 / (t[b] - t[a])
    return f


def best_angle_order(phi: np.ndarray, e: np.ndarray, max_order: int = 60) -> tuple[int, float]:
    """Order n (periods per rotor revolution) whose cos/sin(n phi) explains most of e, and the share."""
    ss = float(e @ e)
    best, bf = 1, 0.0
    if not ss > 0:
        return best, bf
    for n in range(1, max_order + 1):
        c, s = np.cos(n * phi), np.sin(n * phi)
        A = np.column_stack([c, s])
        th, *_ = np.linalg.lstsq(A, e, rcond=None)
        r = e - A @ th
        f = 1.0 - float(r @ r) / ss
        if f > bf:
            best, bf = n, f
    return best, bf


def regimes(b: dict, procedure: str = "") -> list[tuple[str, str, np.ndarray]]:
    """(family, slice label, mask) over block-level signals `b` (omega_rot, F_r, x_r, phi_rot,
    domega, t, temp, freq)."""
    out: list[tuple[str, str, np.ndarray]] = []
    w = b["omega_rot"]
    aw = np.abs(w)
    out += [("speed direction", "omega_rot >= 0", w >= 0), ("speed direction", "omega_rot < 0", w < 0)]
    for lab, lo, hi in (("standstill |w| < 0.5", 0, 0.5), ("low 0.5-3 rad/s", 0.5, 3), ("mid 3-15 rad/s", 3, 15),
                        ("high > 15 rad/s", 15, np.inf)):
        out.append(("speed", lab, (aw >= lo) & (aw < hi)))
    aF = np.abs(b["F_r"])
    for lo, hi in ((0, 250), (250, 1000), (1000, 2000), (2000, np.inf)):
        out.append(("load |F_r|", f"{lo:.0f}-{hi:.0f} N" if math.isfinite(hi) else f"> {lo:.0f} N",
                    (aF >= lo) & (aF < hi)))
    x = b.get("x_r")
    if x is not None:
        xm = b.get("x_r_max", 0.075)
        edges = np.array([-1, -0.5, -0.15, -0.02, 0.02, 0.15, 0.5, 1.0]) * xm
        edges[0], edges[-1] = -np.inf, np.inf
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            lab = f"{lo * 1e3:.0f}..{hi * 1e3:.0f} mm".replace("-inf", "<").replace("inf", ">")
            out.append(("rack position", lab, (x >= lo) & (x < hi)))
    if "phi_phase" in b:
        ph = b["phi_phase"]
        n = b.get("phi_order", 1)
        for k in range(8):
            lo, hi = 2 * np.pi * k / 8, 2 * np.pi * (k + 1) / 8
            out.append((f"rotor-angle phase (order {n})", f"{k * 45}-{(k + 1) * 45} deg", (ph >= lo) & (ph < hi)))
    a = np.abs(b["domega"])
    for lo, hi in ((0, 20), (20, 200), (200, 2000), (2000, np.inf)):
        out.append(("acceleration |domega|", f"{lo}-{hi} rad/s^2" if math.isfinite(hi) else f"> {lo} rad/s^2",
                    (a >= lo) & (a < hi)))
    t = b["t"]
    if len(t):
        q = np.quantile(t, [0, 0.25, 0.5, 0.75, 1.0])
        for k in range(4):
            m = (t >= q[k]) & ((t < q[k + 1]) if k < 3 else (t <= q[k + 1]))
            out.append(("time", f"{q[k]:.0f}-{q[k + 1]:.0f} s", m))
    temp = b.get("temp")
    if temp is not None and np.all(np.isfinite(temp)) and np.ptp(temp) > 0.2:
        q = np.quantile(temp, [0, 1 / 3, 2 / 3, 1.0])
        for k in range(3):
            m = (temp >= q[k]) & ((temp < q[k + 1]) if k < 2 else (temp <= q[k + 1]))
            out.append(("temperature", f"{q[k]:.1f}-{q[k + 1]:.1f} degC", m))
    f = b.get("freq")
    if f is not None and np.isfinite(f).mean() > 0.3:
        for lo, hi in ((0, 0.5), (0.5, 1), (1, 2), (2, 3), (3, 4), (4, np.inf)):
            out.append(("frequency band", f"{lo}-{hi} Hz" if math.isfinite(hi) else f"> {lo} Hz",
                        np.isfinite(f) & (f >= lo) & (f < hi)))
    return out


def slice_table(e: np.ndarray, regs) -> list[dict]:
    """One row per non-empty slice: its error, share of the squared error and of the time, and `p`,
    the family-wise shift p-value of its concentration (`residual_null.slice_p_values`)."""
    e = np.nan_to_num(np.asarray(e, float))
    tot = float(e @ e) or 1.0
    regs = [r for r in regs if int(r[2].sum())]
    p = slice_p_values(e, [m for _, _, m in regs])
    rows = []
    for (fam, lab, m), pk in zip(regs, p, strict=True):
        n = int(m.sum())
        em = e[m]
        rows.append({"regime": fam, "slice": lab, "n": n, "fraction_of_time": n / len(e),
                     "rmse": float(np.sqrt(np.mean(em * em))), "bias": float(em.mean()),
                     "share": float(em @ em) / tot, "p": float(pk)})
    return rows


def failing_slices(rows: list[dict], k: int = 5) -> list[dict]:
    """The slices where the model fails beyond chance (p < SLICE_P), most concentrated first."""
    hot = [r for r in rows if r["p"] < SLICE_P and r["share"] > r["fraction_of_time"]]
    return sorted(hot, key=lambda r: -r["share"] / max(r["fraction_of_time"], 1e-9))[:k]


def worst_windows(t: np.ndarray, e: np.ndarray, win: float = 1.0, k: int = 5) -> list[dict]:
    if len(t) < 2:
        return []
    e = np.nan_to_num(e)
    edges = np.arange(t[0], t[-1] + win, win)
    idx = np.digitize(t, edges) - 1
    nb = len(edges)
    ss = np.bincount(idx, e * e, minlength=nb)
    cnt = np.bincount(idx, minlength=nb)
    rms = np.sqrt(ss / np.maximum(cnt, 1))
    order = [i for i in np.argsort(-rms) if cnt[i] > 0][:k]
    tot = float(e @ e) or 1.0
    return [{"t0": float(edges[i]), "t1": float(edges[i] + win), "rms": float(rms[i]),
             "share": float(ss[i]) / tot} for i in sorted(order, key=lambda i: -rms[i])]


def acf(e: np.ndarray, maxlag: int) -> np.ndarray:
    e = np.nan_to_num(e - np.nanmean(e))
    d = float(e @ e)
    n = len(e)
    if not d > 0:
        return np.zeros(maxlag + 1)
    return np.array([float(e[: n - k] @ e[k:]) / d for k in range(maxlag + 1)])


def ccf(e: np.ndarray, x: np.ndarray, maxlag: int) -> np.ndarray:
    """Normalised cross-correlation r_ex(k) for k = -maxlag..maxlag (x leading e for k > 0)."""
    e = np.nan_to_num(e - np.nanmean(e))
    x = np.nan_to_num(x - np.nanmean(x))
    d = math.sqrt(float(e @ e) * float(x @ x))
    n = len(e)
    out = np.zeros(2 * maxlag + 1)
    if not d > 0:
        return out
    for i, k in enumerate(range(-maxlag, maxlag + 1)):
        out[i] = float(e[k:] @ x[: n - k]) / d if k >= 0 else float(e[: n + k] @ x[-k:]) / d
    return out


def whiteness(e: np.ndarray, inputs: dict[str, np.ndarray], maxlag: int = 40) -> dict:
    """Residual autocorrelation and cross-correlation with each input.

    The ACF band +-2.576/sqrt(N) is the 99 % band of white noise; `predictable` says how much of the
    residual its own past predicts, which is what "not white" costs. Each CCF is of the prewhitened
    pair (`residual_null.prewhitened`): only then is the same band valid for an autocorrelated input."""
    maxlag = max(1, min(maxlag, len(e) // 2))  # a lag needs overlapping samples (short records)
    n = int(np.isfinite(e).sum())
    band = Z99 / math.sqrt(max(n, 1))
    a = acf(e, maxlag)
    out = {"band99": band, "lags": maxlag, "acf": a.tolist(),
           "acf_outside": float(np.mean(np.abs(a[1:]) > band)), "white": bool(np.mean(np.abs(a[1:]) > band) <= 0.05),
           "predictable": predictable_share(e), "ccf": {}}
    for k, x in inputs.items():
        if x is None or not np.all(np.isfinite(x)) or np.ptp(x) == 0:
            continue
        ef, xf = prewhitened(np.nan_to_num(e), x)
        lag = max(1, min(maxlag, len(ef) // 2))
        c = ccf(ef, xf, lag)
        bk = Z99 / math.sqrt(max(len(ef), 1))
        out["ccf"][k] = {"ccf": c.tolist(), "max_abs": float(np.max(np.abs(c))), "lags": lag,
                         "band99": bk, "outside": float(np.mean(np.abs(c) > bk)), "prewhitened": True}
    return out


# ---------------------------------------------------------------------------------------------------
def _blocks_of(mask: np.ndarray) -> np.ndarray:
    n = len(mask) // BLOCK
    idx = np.arange(n * BLOCK).reshape(n, BLOCK)
    return idx[mask[idx].all(axis=1)] if n else idx


def model_friction(lg: LogData, params) -> tuple[np.ndarray, np.ndarray]:
    """(T_f model, T_f measured) at full rate for one log and one params set (effects included)."""
    from estimator.friction import lugre_run

    sig = lg.sig
    p2 = apply_effect_params(params)
    T_lugre = lugre_run(np.nan_to_num(sig["omega_rot"]), np.nan_to_num(sig["F_r"]), p2, sig["dt"])
    T_extra = model_terms(params, sig)
    meas = measured_friction(sig, p2.mechanics)
    return T_lugre + T_extra, meas


def _angle_slices(b: dict, e_f: np.ndarray, params) -> dict | None:
    """Sets b["phi_order"] / b["phi_phase"] for the rotor-angle slices when an order is known from
    the params or a searched one beats chance; returns what was found (None: no rotor angle)."""
    if "phi_rot" not in b or len(e_f) <= 20:
        return None
    known = [float(fx.params["order"]) for fx in params.effects
             if fx.name == "rotor_angle_ripple" and "order" in fx.params]
    w, F = b["omega_rot"], b["F_r"]
    basis = np.column_stack([np.ones_like(w), np.sign(w), w, F, np.sign(w) * np.abs(F)])
    found = angle_order(b["phi_rot"], e_f, basis)
    doc = {"order": found.order, "share": found.share, "p": found.p, "searched": f"1..{found.max_order}",
           "slices_order": None, "from": None}
    if known:
        doc["slices_order"], doc["from"] = known[0], "params"
    elif found.p < ANGLE_P:
        doc["slices_order"], doc["from"] = found.order, "search"
    if doc["slices_order"] is not None:
        n = doc["slices_order"]
        b["phi_order"] = int(n) if float(n).is_integer() else n
        b["phi_phase"] = np.mod(n * b["phi_rot"], 2 * np.pi)
    return doc


def compare_one(lg: LogData, params, label: str = "") -> dict:
    sig = lg.sig
    Tm, Tmeas = model_friction(lg, params)
    blocks = _blocks_of(lg.valid_full)
    agg = (lambda x: np.asarray(x, float)[blocks].mean(axis=1)) if len(blocks) else (lambda x: np.zeros(0))
    fr_meas, fr_mod = agg(Tmeas), agg(Tm)
    e_f = fr_meas - fr_mod
    sl = _blocks_of(lg.sliding_full)
    fr_sl = metrics(np.asarray(Tmeas)[sl].mean(axis=1), np.asarray(Tm)[sl].mean(axis=1)) if len(sl) else {}
    # the estimator sees the log's signals as read, as `estimate` and the online estimator do (its
    # output lead syncs F_r_hat with the load cell's F_r as logged, not the ECU-aligned one)
    try:
        est = estimate_with_effects(params, lg.raw)
    except EpsrigError as e:  # the estimator names the signal, the user needs the file too
        raise EpsrigError(f"{lg.name}: {e}") from None
    F_hat = np.asarray(est["F_r_hat"], float)
    rack = metrics(lg.raw["F_r"], F_hat)
    F = np.asarray(lg.raw["F_r"], float)
    e_F = agg(F) - agg(F_hat)
    b = {k: agg(sig[k]) for k in ("t", "omega_rot", "F_r", "domega", "phi_rot") if k in sig}
    if "x_r" in sig:
        b["x_r"] = agg(sig["x_r"])
    b["x_r_max"] = sig["x_r_max"]
    if "temp" in sig:
        b["temp"] = agg(sig["temp"])
    if "sine" in lg.procedure or "sweep" in lg.procedure:
        b["freq"] = agg(sweep_frequency(sig["t"], np.nan_to_num(F)))
    angle = _angle_slices(b, e_f, params)
    regs = regimes(b, lg.procedure)
    inputs = {k: b.get(k) if k in b else (agg(sig[k]) if k in sig else None) for k in CCF_INPUTS}
    return {
        "params": label,
        "friction": metrics(fr_meas, fr_mod),
        "friction_sliding": fr_sl,
        "rack_force": rack,
        "slices": {"friction": slice_table(e_f, regs), "rack_force": slice_table(e_F, regs)},
        "worst_windows": {"friction": worst_windows(b["t"], e_f), "rack_force": worst_windows(b["t"], e_F)},
        "whiteness": {"friction": whiteness(e_f, inputs), "rack_force": whiteness(e_F, inputs)},
        "rotor_angle": angle,
        "_series": {"t": b["t"], "T_f_meas": fr_meas, "T_f_model": fr_mod, "F_r": agg(F), "F_r_hat": agg(F_hat),
                    "signals": {k: v for k, v in b.items() if isinstance(v, np.ndarray)}},
    }


def compare(log_paths: list[str], params_list: list[tuple[str, object]],
            ecu_delay: float | None = None, progress=None) -> dict:
    """`epsrig compare`: one entry per log, one model per params file (before/after side by side);
    `ecu_delay` (s; None: each log's own, `measured.ecu_delay_of`): the ECU filter delay F_r is
    aligned by (`measured.align`);
    `progress(what)`: called after each (log, params) comparison."""
    out = {"logs": []}
    base = params_list[0][1]
    for path in log_paths:
        lg = prepare_log(path, base, ecu_delay=ecu_delay)
        models = []
        for label, p in params_list:
            models.append(compare_one(lg, p, label))
            if progress is not None:
                progress(f"{Path(path).name} / {label}")
        out["logs"].append({"log": str(path), "procedure": lg.procedure,
                            "duration": float(lg.sig["t"][-1] - lg.sig["t"][0]) if len(lg.sig["t"]) else 0.0,
                            "models": models})
    out["summary"] = summary(out)
    return out


def summary(doc: dict) -> list[dict]:
    rows = []
    for L in doc["logs"]:
        for m in L["models"]:
            rows.append({"log": Path(L["log"]).name, "params": m["params"],
                         "friction_rmse": m["friction"]["rmse"], "friction_fit_pct": m["friction"]["fit_pct"],
                         "rack_force_rmse": m["rack_force"]["rmse"], "rack_force_fit_pct": m["rack_force"]["fit_pct"],
                         "rack_force_max_abs": m["rack_force"]["max_abs"]})
    return rows


def strip_series(doc: dict) -> dict:
    """The JSON document without the plotting series."""
    import copy

    d = copy.copy(doc)
    d["logs"] = [{**L, "models": [{k: v for k, v in m.items() if not k.startswith("_")} for m in L["models"]]}
                 for L in doc["logs"]]
    return d


def write_report(doc: dict, out_dir: str | Path) -> Path:
    """PNG plots and one self-contained HTML page (images embedded) for a `compare` document:
    summary (before/after) table, regime tables, overlays with the worst windows marked, residual
    against each signal, ACF/CCF."""
    from .report import Report, pyplot

    plt = pyplot()
    rep = Report(out_dir, "Model against measurement", verdict_of(doc))
    rep.table(["log", "params", "T_f RMSE (Nm)", "fit %", "F_r RMSE (N)", "fit %", "max (N)"],
              [[r["log"], r["params"], f"{r['friction_rmse']:.4f}", f"{r['friction_fit_pct']:.1f}",
                f"{r['rack_force_rmse']:.1f}", f"{r['rack_force_fit_pct']:.1f}", f"{r['rack_force_max_abs']:.1f}"]
               for r in doc["summary"]], head="Before / after")

    img = rep.figure
    for li, L in enumerate(doc["logs"]):
        rep.section(f"{L['log']} ({L['procedure']})")
        fig, ax = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
        for m in L["models"]:
            s = m["_series"]
            ax[0].plot(s["t"], s["T_f_model"], lw=0.7, label=f"model {Path(m['params']).name}")
            ax[1].plot(s["t"], s["F_r_hat"], lw=0.7, label=f"F_r_hat {Path(m['params']).name}")
        s0 = L["models"][0]["_series"]
        ax[0].plot(s0["t"], s0["T_f_meas"], "k", lw=0.5, label="measured (eq. 1d)")
        ax[1].plot(s0["t"], s0["F_r"], "k", lw=0.5, label="F_r")
        for w in L["models"][0]["worst_windows"]["friction"]:
            ax[0].axvspan(w["t0"], w["t1"], color="r", alpha=0.15)
        for w in L["models"][0]["worst_windows"]["rack_force"]:
            ax[1].axvspan(w["t0"], w["t1"], color="r", alpha=0.15)
        ax[0].set_ylabel("T_f (Nm)")
        ax[1].set_ylabel("F_r (N)")
        ax[1].set_xlabel("t (s)")
        ax[0].legend(fontsize=7)
        ax[1].legend(fontsize=7)
        img(fig, f"log{li}_overlay.png")
        for m in L["models"]:
            rep.table(["regime", "slice", "time %", "RMSE (Nm)", "bias", "share of error %"],
                      [[r["regime"], r["slice"], f"{100 * r['fraction_of_time']:.1f}", f"{r['rmse']:.4f}",
                        f"{r['bias']:.4f}", f"{100 * r['share']:.1f}"] for r in m["slices"]["friction"]],
                      head=f"{m['params']}: friction error by regime", level=3)
        m = L["models"][0]
        s = m["_series"]
        e = s["T_f_meas"] - s["T_f_model"]
        sigs = {k: v for k, v in s["signals"].items() if k in ("omega_rot", "F_r", "x_r", "phi_rot", "domega", "temp", "t")}
        ncol = min(4, len(sigs))  # rows of four: the figure stays the width of the page
        nrow = -(-len(sigs) // ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(11, 2.6 * nrow), sharey=True, squeeze=False)
        for a, (k, v) in zip(axs.flat, sigs.items(), strict=False):
            a.plot(v, e, ".", ms=1)
            a.set_xlabel(k)
        for a in list(axs.flat)[len(sigs):]:
            a.set_visible(False)
        for a in axs[:, 0]:
            a.set_ylabel("friction residual (Nm)")
        fig.tight_layout()
        img(fig, f"log{li}_resid_vs_signals.png")
        w = m["whiteness"]["friction"]
        fig, ax = plt.subplots(1, 2, figsize=(11, 3))
        ax[0].bar(range(len(w["acf"])), w["acf"], width=0.6)
        ax[0].axhline(w["band99"], color="r", ls="--")
        ax[0].axhline(-w["band99"], color="r", ls="--")
        ax[0].set_title("residual ACF (99 % band)")
        for k, c in w["ccf"].items():
            lags = np.arange(-w["lags"], w["lags"] + 1)
            ax[1].plot(lags, c["ccf"], lw=0.8, label=k)
        ax[1].axhline(w["band99"], color="r", ls="--")
        ax[1].axhline(-w["band99"], color="r", ls="--")
        ax[1].legend(fontsize=7)
        ax[1].set_title("cross-correlation with inputs")
        img(fig, f"log{li}_acf_ccf.png")
    return rep.write()


def verdict_of(doc: dict) -> str:
    """The report's first line: with two params files, how much the second lowers the errors on
    each log; with one, how well the model fits."""
    rows = doc["summary"]
    names = list(dict.fromkeys(r["params"] for r in rows))
    if len(names) < 2:
        first = {r["log"]: r for r in reversed(rows)}  # one line per log
        return "; ".join(f"{log}: friction fit {r['friction_fit_pct']:.1f} %, rack-force RMSE "
                         f"{r['rack_force_rmse']:.1f} N" for log, r in reversed(first.items()))
    a, b = names[0], names[1]
    out = []
    for log in dict.fromkeys(r["log"] for r in rows):
        ra = next(r for r in rows if r["log"] == log and r["params"] == a)
        rb = next(r for r in rows if r["log"] == log and r["params"] == b)
        df = 100 * (1 - rb["friction_rmse"] / ra["friction_rmse"]) if ra["friction_rmse"] > 0 else 0.0
        dF = 100 * (1 - rb["rack_force_rmse"] / ra["rack_force_rmse"]) if ra["rack_force_rmse"] > 0 else 0.0
        out.append(f"{log}: {b} against {a}: friction RMSE {'-' if df >= 0 else '+'}{abs(df):.0f} %, "
                   f"rack-force RMSE {'-' if dF >= 0 else '+'}{abs(dF):.0f} %")
    return "; ".join(out)
