"""Where to look when no library effect is named: the structure left in the residual.

The baseline's held-out residual e (Nm) of the friction balance is divided by the friction
direction u (`estimator.effects.derive`; +-1 in gross sliding), so that a friction-like term that
flips with the speed sign reads the same in both directions: z = e / u, per speed sign. The dynamics
leave a speed dependence in every residual (the 1-mass model misses the compliances), so a marginal
ranking would put omega first even with no effect. The pointer therefore first removes the binned
conditional mean of z given |omega_rot| per speed sign (in sample: all it can explain), and ranks
every other signal by the held-out share of what is left that *its* binned mean (per speed sign)
explains. Each signal enters itself, as its magnitude and as its sign (F_r, |F_r|, sign(F_r), ...);
the rotor angle enters by its orders, a ripple's phase n phi_rot (`rotor_orders`).
The ranking is made on each log; a signal's figure is that of the log where it explains most (an
effect may be excited in one run only: the rack force changes sign in a sweep, not in preload-id).

No-effect level (`calibrate`): the same statistic with the residual circularly shifted within each
log, N_SHIFTS shifts spread evenly over the log beyond its correlation length (a shift keeps the
residual's own autocorrelation and every signal as it is, and breaks only their alignment: under
"the residual follows no signal" the observed alignment is one draw among the shifts). Each
signal's share is standardised by its shifted shares, the largest over all signals is taken shift by
shift (max-T), and a signal's p-value is the share of shifts whose largest beats it: family-wise
over the signals ranked. Its no-effect level is where that p-value reaches ALPHA; `beyond` =
explained minus the no-effect level.

Load direction: when diagnose's load-direction test is significant (the friction's load term
differs between pushing and pulling; `identification.load_direction`), the params' model lacks that
term, so the pointer names sign(F_r) first with that test's p-value and ranks the residual with the
term for what is left beyond it; otherwise a load-direction mismatch is all the ranking shows.

Two signals that move together on a log (the load and the motor torque that holds it in preload-id)
get the same quantile bins there, so that log cannot tell which one the residual follows. Signals
whose blocks have |Spearman rho| >= COLLINEAR on the log that ranks the first of them are reported
as one group, ordered by what each explains on the log where they are furthest apart (a sweep,
where inertia and the driver's torque part them); when no log parts them the group says so.

Structure is claimed only with a calibrated p-value: a signal whose family-wise p-value is below
ALPHA (or the load-direction test). The residual's whiteness (Ljung-Box over lags LB_LAGS) is
reported beside it when nothing is claimed: a residual that is not white but follows no signal
binned alone.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import stats

from .diagnose_stats import K_FOLDS, correlation_length
from .rotor_orders import explained_share, order_row

NB = 6                # quantile bins per signal and speed sign
ALPHA = 0.05          # family-wise level over the signals ranked
N_SHIFTS = 200        # circular shifts of the residual against the signals (the no-effect level)
LB_LAGS = (5, 25)     # blocks: the 15 Hz low-pass correlates the blocks over ~4 lags (8 ms blocks)
#: the torques' rates: a torque that reaches the ECU late (a delay, an analogue low-pass) leaves a
#: residual that follows its rate of change, which the torque's own level does not show. A lag
#: leaves d dT/dt, linear in the rate: the rates enter as themselves only, not by magnitude and
#: sign (each signal ranked widens the max-T family and raises every signal's no-effect level)
BASE = ("F_r", "x_r", "T_sen", "T_em", "delta_sw", "domega", "dT_sen", "dT_em", "temp", "t")
SIGNED = {"F_r", "x_r", "T_sen", "T_em", "delta_sw", "domega"}
#: |Spearman rho| at which two signals' quantile bins on a log are nearly the same, so are their binned
#: means: one log cannot tell them apart
COLLINEAR = 0.95
GROUP_WINDOW = 8      # entries of the pooled ranking searched for a group's members
MAX_CLAIMS = 3        # structures claimed, each beyond the ones before


def _cells(x: np.ndarray, sgn: np.ndarray, nb: int = NB) -> tuple[np.ndarray, int]:
    vals = np.unique(x)
    if len(vals) <= nb:  # a discrete signal (a sign): one cell per value
        return np.searchsorted(vals, x) * 2 + (sgn > 0), 2 * len(vals)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, nb + 1)))
    if len(edges) < 2:
        return np.zeros(len(x), int) + (sgn > 0), 2
    cell = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, max(len(edges) - 2, 0))
    return cell * 2 + (sgn > 0), 2 * max(len(edges) - 1, 1)


def cell_cv(cell: np.ndarray, nc: int, z: np.ndarray, folds: np.ndarray) -> np.ndarray:
    """Held-out prediction of z by its mean per cell, the cell means of each fold's training rows
    (all folds in one pass: training sums are the totals minus the fold's own)."""
    nf = int(folds.max()) + 1 if len(folds) else 1
    idx = folds * nc + cell
    s = np.bincount(idx, z, minlength=nf * nc).reshape(nf, nc)
    c = np.bincount(idx, minlength=nf * nc).reshape(nf, nc)
    s_tr, c_tr = s.sum(axis=0) - s, c.sum(axis=0) - c
    mean = np.where(c_tr > 0, s_tr / np.maximum(c_tr, 1), 0.0)
    return mean[folds, cell]


def ljung_box(e: np.ndarray, log_id: np.ndarray) -> float:
    """p-value of the Ljung-Box statistic over lags LB_LAGS, pooled over the logs."""
    q, n_tot, dof = 0.0, 0, LB_LAGS[1] - LB_LAGS[0] + 1
    for i in np.unique(log_id):
        x = e[log_id == i] - e[log_id == i].mean()
        n = len(x)
        if n <= LB_LAGS[1] + 2 or not (x @ x) > 0:
            continue
        for L in range(LB_LAGS[0], LB_LAGS[1] + 1):
            rho = float(x[:-L] @ x[L:]) / float(x @ x)
            q += n * (n + 2) * rho * rho / (n - L)
        n_tot += 1
    return float(stats.chi2.sf(q, dof * max(n_tot, 1))) if n_tot else 1.0


def candidates(prob) -> dict[str, np.ndarray]:
    """Block-averaged signals of all logs: each of BASE present in every log, its magnitude and sign."""
    out = {}
    for name in BASE:
        if not all(name in lg.sig for lg in prob.logs):
            continue
        x = np.concatenate([lg.agg(lg.sig[name]) for lg in prob.logs])
        out[name] = x
        if name in SIGNED:
            out[f"|{name}|"] = np.abs(x)
            out[f"sign({name})"] = np.sign(x)
    return out


def _off_speed(v: np.ndarray, cell: np.ndarray, nc: int) -> np.ndarray:
    """v minus its mean per speed cell (in sample): what speed does not explain of it."""
    mean = np.bincount(cell, v, minlength=nc) / np.maximum(np.bincount(cell, minlength=nc), 1)
    return v - mean[cell]


def _signal_cells(x: np.ndarray, sgn: np.ndarray, cell_w: np.ndarray, nc_w: int) -> tuple[np.ndarray, int] | None:
    """The cells of a signal orthogonalised against speed as the residual is (its mean per speed
    cell removed): a signal that moves with the speed then gets no credit for the speed dependence
    the in-sample speed correction leaves inside each speed bin. None: nothing left of it."""
    if np.ptp(x) == 0:
        return None
    x1 = _off_speed(np.asarray(x, float), cell_w, nc_w)
    if not np.ptp(x1) > 1e-12 * max(np.ptp(x), 1e-300):
        return None
    # a signal of both signs gets NB bins per sign, as its magnitude gets NB
    nb = 2 * NB if x.min() < 0 < x.max() else NB
    return _cells(x1, sgn, nb)


def _lags(n: int, min_lag: int, k: int) -> np.ndarray:
    """k circular shifts of a log of n rows, spread evenly over [min_lag, n - min_lag]."""
    lo = min(max(min_lag, 1), n // 2)
    return np.round(lo + (n - 2 * lo) * (np.arange(k) + 0.5) / k).astype(int)


#: shifted residuals held at once by `_shifted_shares` (rows x shifts), to bound its memory
SHIFT_CHUNK = 2_000_000


def _shifted(z: np.ndarray, lags: np.ndarray) -> list[np.ndarray]:
    """z circularly shifted by each of `lags`, as columns, in chunks of at most SHIFT_CHUNK values."""
    step = max(1, SHIFT_CHUNK // max(len(z), 1))
    return [np.stack([np.roll(z, int(L)) for L in lags[k:k + step]], axis=1) for k in range(0, len(lags), step)]


def _shifted_shares(cell: np.ndarray, nc: int, chunks: list[np.ndarray], folds: np.ndarray) -> np.ndarray:
    """`rotor_orders.explained_share` of `cell_cv` for every shifted residual of `chunks` (`_shifted`): the cell sums of
    all shifts in one sparse product (cell-by-row indicator times the shifted residuals)."""
    from scipy import sparse

    n = len(cell)
    if not chunks or not n:
        return np.zeros(sum(Z.shape[1] for Z in chunks))
    nf = int(folds.max()) + 1
    idx = folds * nc + cell
    A = sparse.csr_matrix((np.ones(n), (idx, np.arange(n))), shape=(nf * nc, n))
    c = np.bincount(idx, minlength=nf * nc).reshape(nf, nc)
    c_tr = (c.sum(axis=0) - c)[..., None]
    out = []
    for Z in chunks:
        S = np.asarray(A @ Z).reshape(nf, nc, -1)
        mean = np.where(c_tr > 0, (S.sum(axis=0) - S) / np.maximum(c_tr, 1), 0.0)
        R = Z - mean[folds, cell]
        tot = np.einsum("ij,ij->j", Z, Z)
        out.append(np.where(tot > 0, 1.0 - np.einsum("ij,ij->j", R, R) / np.where(tot > 0, tot, 1.0), 0.0))
    return np.concatenate(out)


def rank(z, sgn, speed, sigs: dict, folds, n_shifts: int = 0, min_lag: int = 1, phi=None):
    """Signals ranked by the share of the speed-corrected z their (speed-orthogonalised) binned mean
    explains, held out. With `n_shifts`, also each signal's share under that many circular shifts
    of the residual against the signals (`null`: an array per signal, shift by shift). With the
    rotor angle `phi`, also its best order's held-out share (`rotor_orders.order_row`). `pred`: each
    signal's held-out prediction of the speed-corrected z."""
    cell_w, nc_w = _cells(speed, sgn)
    z1 = _off_speed(z, cell_w, nc_w)   # what speed explains, in sample: the part not to be credited
    lags = _lags(len(z1), min_lag, n_shifts) if n_shifts else np.zeros(0, int)
    chunks = _shifted(z1, lags)
    rows = []
    for name, x in sigs.items():
        cc = _signal_cells(np.asarray(x, float), sgn, cell_w, nc_w)
        if cc is None:
            continue
        pred = cell_cv(*cc, z1, folds)
        c = np.corrcoef(pred, x)[0, 1] if np.std(pred) > 0 and np.std(x) > 0 else 0.0
        null = _shifted_shares(*cc, chunks, folds)
        rows.append({"signal": name, "explained": float(explained_share(z1, pred)), "sign": "+" if c >= 0 else "-",
                     "null": null, "pred": pred})
    orders = order_row(z1, np.asarray(phi, float), sgn, folds, chunks) if phi is not None else None
    if orders is not None:
        rows.append(orders)
    rows.sort(key=lambda r: -r["explained"])
    return rows


def calibrate(pooled: list[dict], nulls: dict[str, np.ndarray], alpha: float = ALPHA) -> None:
    """Family-wise no-effect levels and p-values over the signals ranked (max-T over the shifts):
    each signal's share is standardised by the mean and spread of its own shifted shares, the
    largest standardised share over all signals is taken shift by shift, and a signal's corrected
    p-value is the share of shifts whose largest beats it ((1 + count) / (1 + shifts)); its
    no-effect level is where that p-value reaches alpha. A shift moves the residual against every
    signal at once, so the correlations between the signals are kept in the maximum."""
    names = [r["signal"] for r in pooled if r["signal"] in nulls]
    if not names or not len(nulls[names[0]]):
        for r in pooled:
            r.update(no_effect_level=math.nan, p_value=1.0, beyond=math.nan)
        return
    N = np.vstack([nulls[n] for n in names])
    mu, sd = N.mean(axis=1), N.std(axis=1, ddof=1)
    sd = np.where(sd > 0, sd, 1e-12)
    zmax = ((N - mu[:, None]) / sd[:, None]).max(axis=0)
    q = float(np.quantile(zmax, 1 - alpha))
    for r in pooled:
        if r["signal"] not in nulls:
            continue
        i = names.index(r["signal"])
        zo = (r["explained"] - mu[i]) / sd[i]
        r["no_effect_level"] = float(mu[i] + q * sd[i])
        r["p_value"] = float((1 + np.sum(zmax >= zo)) / (1 + len(zmax)))
        r["beyond"] = float(r["explained"] - r["no_effect_level"])


def _rho(a: np.ndarray, b: np.ndarray) -> float:
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0  # a constant signal's bins say nothing: it moves with nothing
    return abs(float(stats.spearmanr(a, b)[0]))


def collinear_groups(pooled: list[dict], sigs: dict[str, dict[str, np.ndarray]],
                     explained: dict[str, dict[str, float]]) -> list[dict]:
    """`pooled` (best first) with collinear signals grouped (module docstring). `sigs[log][signal]`
    the blocks of each log, `explained[log][signal]` each log's held-out share."""
    out: list[dict] = []
    rest = list(pooled)
    while rest:
        head = rest.pop(0)
        x = sigs[head["log"]]
        # the rotor angle's orders are a phase, not a level: never collinear with a level (phi_rot's
        # level moves with x_r, its ripple does not)
        group = [head] + [r for r in rest[:GROUP_WINDOW] if head["signal"] in x and r["signal"] in x
                          and _rho(x[head["signal"]], x[r["signal"]]) >= COLLINEAR]
        rest = [r for r in rest if r not in group]
        if len(group) > 1:
            names = [r["signal"] for r in group]
            apart = {lg: max(_rho(v[a], v[b]) for i, a in enumerate(names) for b in names[i + 1:])
                     for lg, v in sigs.items()}
            sep = min(apart, key=apart.get)
            parted = apart[sep] < COLLINEAR
            if parted:
                group.sort(key=lambda r: -explained[sep].get(r["signal"], -np.inf))
            for r in group:
                r["collinear_with"] = [n for n in names if n != r["signal"]]
                r["collinear_on"] = head["log"]
                r["parted_on"] = sep if parted else None
                r["explained_parted"] = explained[sep].get(r["signal"]) if parted else None
        out += group
    return out


def _top_text(top: dict, m: int) -> str:
    if top["signal"] == "phi_rot":
        return _order_text(top, m)
    s = (f"{top['signal']} explains {100 * top['explained']:.0f} % of the speed-corrected residual against a "
         f"no-effect level of {100 * top['no_effect_level']:.0f} % (p = {top['p_value']:.2g} over {m} signals "
         f"and {N_SHIFTS} shifts)")
    with_ = top.get("collinear_with", [])
    others, verb = ", ".join(with_), "moves" if len(with_) == 1 else "move"
    if with_ and top["parted_on"]:
        s += (f"; {others} {verb} with it in {Path(top['collinear_on']).name}, {Path(top['parted_on']).name} "
              f"parts them ({100 * top['explained_parted']:.0f} % for {top['signal']})")
    elif with_:
        s += (f"; {others} {verb} with it on every log: a run that moves one while holding the other "
              f"(torque injection at a held load) tells them apart")
    return s + f"; try `epsrig effects new NAME --from {top['signal']}`"


def _order_text(top: dict, m: int) -> str:
    n = top["order"]
    s = (f"the residual is periodic in the rotor angle phi_rot at order {n:.2f} per revolution, which explains "
         f"{100 * top['explained']:.0f} % of the speed-corrected residual against a no-effect level of "
         f"{100 * top['no_effect_level']:.0f} % (p = {top['p_value']:.2g} over {m} signals and {N_SHIFTS} shifts, "
         "the search over orders included)")
    if abs(n - round(n)) > top["order_resolution"]:
        s += ("; not an integer order, which `rotor_angle_ripple` cannot follow: a ripple geared to the rotor "
              "(ball-screw balls, a belt); an effect file with cos and sin of that order times phi_rot "
              "models it (docs/how-to/add-an-effect.md)")
    return s


def _rows_lag(z: np.ndarray) -> int:
    """The residual's correlation length in rows (first lag with autocorrelation below 1/e)."""
    n = len(z)
    return max(1, int(round(correlation_length(z, np.arange(n, dtype=float), np.zeros(n, int))[0])))


def _base(signal: str) -> str:
    """The signal a ranked form is made of: |F_r| and sign(F_r) of F_r."""
    return signal.strip("|").removeprefix("sign(").removesuffix(")")


def _inputs(prob, e: np.ndarray) -> dict:
    """The pointer's rows (module docstring): z = e / u of the sliding rows, the speed sign, |omega|,
    phi_rot, the rows used, the folds (K_FOLDS contiguous per log), the log of each row and the
    candidate signals."""
    ns = prob.n_slide
    log_id = prob.log_id[:ns]
    u = np.concatenate([lg.agg(lg.sig["u"]) for lg in prob.logs])
    ok = np.isfinite(e) & (np.abs(u) > 0.5)
    folds = np.zeros(ns, int)
    for i in np.unique(log_id):
        m = log_id == i
        folds[m] = np.minimum((np.arange(int(m.sum())) * K_FOLDS) // max(int(m.sum()), 1), K_FOLDS - 1)
    return {"z": np.where(ok, np.nan_to_num(e) / np.where(ok, u, 1.0), 0.0), "sgn": np.sign(u), "ok": ok,
            "speed": np.concatenate([lg.agg(lg.sig["abs_omega"]) for lg in prob.logs]),
            "phi": np.concatenate([lg.agg(lg.sig["phi_rot"]) for lg in prob.logs]),
            "folds": folds, "log_id": log_id, "sigs": candidates(prob)}


def _step(prob, d: dict, z: np.ndarray, skip: set[str] = frozenset()) -> tuple[list, list, dict]:
    """One ranking of z on every log and pooled, calibrated and grouped: (pooled, per_log, preds),
    `preds[signal]` its held-out prediction per log as (rows, values). `skip`: base signals left out
    (those claimed before)."""
    per_log, log_sigs, nulls, preds = [], {}, {}, {}
    for i, lg in enumerate(prob.logs):
        m = d["ok"] & (d["log_id"] == i)
        if m.sum() < 4 * NB * K_FOLDS:
            continue
        name = lg.name if lg.name not in log_sigs else f"{lg.name}#{i}"  # two logs of one name
        log_sigs[name] = {k: v[m] for k, v in d["sigs"].items() if _base(k) not in skip}
        ranking = rank(z[m], d["sgn"][m], d["speed"][m], log_sigs[name], d["folds"][m], N_SHIFTS,
                       _rows_lag(z[m]), d["phi"][m] if "phi_rot" not in skip else None)
        for r in ranking:  # shift k of every log together: the pooled figure's null, shift by shift
            nulls[r["signal"]] = np.maximum(nulls.get(r["signal"], -np.inf), r.pop("null"))
            preds.setdefault(r["signal"], []).append((m, r.pop("pred")))
        per_log.append({"log": name, "ranking": ranking})
    # a signal counts on the log where it shows most (an effect may be excited in one run only)
    best: dict[str, dict] = {}
    for pl in per_log:
        for r in pl["ranking"]:
            if r["signal"] not in best or r["explained"] > best[r["signal"]]["explained"]:
                best[r["signal"]] = {**r, "log": pl["log"]}
    pooled = sorted(best.values(), key=lambda r: -r["explained"])
    calibrate(pooled, nulls)
    pooled = collinear_groups(pooled, log_sigs, {pl["log"]: {r["signal"]: r["explained"] for r in pl["ranking"]}
                                                 for pl in per_log})
    return pooled, per_log, preds


def _beyond(prob, d: dict, top: dict, preds: dict) -> list[dict]:
    """Further claims, each beyond the ones before: the claimed signal's held-out binned mean taken
    out of z on every log, its forms and collinear group left out, ranked and calibrated again with
    fresh shifts, up to MAX_CLAIMS in all. A residual carries more than one structure (the 1-mass
    model's own lag and a hidden effect), and the largest alone would hide the second."""
    out, skip, z = [], set(), d["z"].copy()
    while top is not None and len(out) < MAX_CLAIMS - 1:
        skip |= {_base(top["signal"]), *map(_base, top.get("collinear_with", []))}
        for m, pred in preds.get(top["signal"], []):
            z[m] = z[m] - pred
        pooled, _, preds = _step(prob, d, z, skip)
        top = next((r for r in pooled if r["p_value"] < ALPHA), None)
        if top is not None:
            out.append({k: top[k] for k in ("signal", "explained", "no_effect_level", "p_value", "log", "order")
                        if k in top} | {"signals": len(pooled)})
    return out


def _beyond_text(then: list[dict]) -> str:
    return "".join(f"; beyond it, {r['signal']}"
                   + (f" (order {r['order']:.2f})" if r["signal"] == "phi_rot" else "")
                   + f" explains {100 * r['explained']:.0f} % of what is left against "
                   f"{100 * r['no_effect_level']:.0f} % (p = {r['p_value']:.2g} over {r['signals']} signals)"
                   for r in then)


def pointer(prob, e: np.ndarray, load_direction: dict | None = None) -> dict:
    """The "unexplained structure" report for a verdict none (module docstring); `e` the baseline's
    held-out residual of the sliding rows. `load_direction`: the load-direction test's row when it
    is significant (`e` is then the residual with that term): it comes first, the ranking is of
    what is left beyond it."""
    d = _inputs(prob, e)
    pooled, per_log, preds = _step(prob, d, d["z"])
    for pl in per_log:
        pl["ranking"] = pl["ranking"][:8]
    ok, log_id = d["ok"], d["log_id"]
    p_white = ljung_box(np.nan_to_num(e[ok]), log_id[ok])
    top = next((r for r in pooled if r["p_value"] < ALPHA), None)
    then = _beyond(prob, d, top, preds)
    if top is not None:
        text = "unexplained structure: " + _top_text(top, len(pooled)) + _beyond_text(then)
    else:
        b = pooled[0] if pooled else None
        text = ("no signal explains more than its no-effect level"
                + (f" (best {b['signal']}: {100 * b['explained']:.0f} % against {100 * b['no_effect_level']:.0f} %, "
                   f"p = {b['p_value']:.2g} over {len(pooled)} signals and {N_SHIFTS} shifts)" if b else "")
                + (f"; the residual is not white (Ljung-Box p = {p_white:.2g}): what is left follows no logged "
                   "signal binned alone" if p_white < ALPHA else ""))
    out = {"structure": top is not None, "signal": top["signal"] if top else None,
            "p_value": top["p_value"] if top else (pooled[0]["p_value"] if pooled else 1.0), "then": then,
            "whiteness_p": p_white, "ranking": pooled, "per_log": per_log, "text": text, "shifts": N_SHIFTS,
            "how": "binned mean of residual/u per speed sign, both orthogonalised against |omega_rot|; no-effect "
                   "levels from circular shifts of the residual, max-T over the signals; each further claim "
                   "beyond the ones before"}
    return _with_load_direction(out, load_direction) if load_direction else out


def _with_load_direction(out: dict, ld: dict) -> dict:
    """The load-direction finding first (structure the params' model lacks, found by its own
    held-out test), the signal ranking's finding after it as what is left beyond it."""
    beyond = {k: out[k] for k in ("structure", "signal", "p_value", "text")}
    text = (f"unexplained structure: the friction depends on the sign of F_r (pushing against pulling; the "
            f"load-direction term removes {1e3 * ld['rms_removed']:.2f} mNm held out, p = {ld['p_value']:.2g}); "
            f"beyond it, {out['text'].removeprefix('unexplained structure: ')}")
    return {**out, "structure": True, "signal": "sign(F_r)", "p_value": ld["p_value"], "text": text,
            "beyond": beyond, "load_direction": True}
