"""Logs checked before they are pooled: one unit, no faulted or unsuitable run.

Every command that pools logs (`fit friction`, `fit lugre`, `compare`, `diagnose`) treats them as
measurements of one unit. Three checks keep a glob from pooling what does not belong together:

* **screening** (`screen`): a run that ended in a fault or an abort is left out of the dynamic steps
  (LuGre, compare, diagnose: a frozen load cell after a dropout is no measurement of the model's
  error); the static map keeps such a run's windows before the fault (the window finder ends them at
  the first fault, abort or safe-state event). A log that cannot serve the step is left out: a
  dynamic log in the static map (the fit says so itself), a log without gross sliding in a LuGre fit.
* **metadata** (`metadata_mismatch`): what the log records about the unit must agree where both
  logs record it: the lab's unit keys (``unit``, ``serial``..., e.g. `epsrig import --unit`), the
  rig (kind; a lab rig's name) and, for the simulated rig, its whole true physics (``rig_config.sim``:
  two simulated units differ there and nowhere else). The estimator's params (``model_params``) are
  no part of the unit: a new run of the same unit with refitted params is the README's loop.
* **static fit** (`static_agreement`, `fit friction`): each log's own eq. (3) fit against the fit
  of all the other logs, a Wald test per speed direction (below), on the windows at the speeds and
  loads both sides cover (`common_support`).

The Wald test. For log i and direction d, b_i and b_o are the eq. (3) parameter vectors (k0, kw, kr)
fitted on the log's windows and on the other logs' windows, with the fits' own covariances C_i, C_o
(`identification.linear_fit`: WLS with the between-window variance, Birge-scaled). The two window
sets are disjoint and their errors independent, so under H0 (one unit, one map) Cov(b_i - b_o) =
C_i + C_o and W = (b_i - b_o)' (C_i + C_o)^-1 (b_i - b_o) is chi-square with 3 degrees of freedom
when the covariances are known. They are estimated from the residual scatter with nu_i and nu_o
degrees of freedom, so W / 3 is referred to F(3, min(nu_i, nu_o)) (Hotelling's T^2 with the
smaller sample's degrees of freedom: a heavier tail than either fit's own, so the test errs towards
pooling). The p-value of a log is the smaller of its two directions' times 2, and the family (the
logs tested) is held at `LEVEL` by Bonferroni; with two logs the two comparisons are one. The fit's
intervals cover the truth at 97.5-100 % where 95 % is nominal (`linear_fit`), so the test's size is
at most its level. What it cannot tell apart: one unit whose friction changed between the runs
(temperature, running-in) - that is, by what the map can show, another unit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from epsrig.errors import EpsrigError

from .segments import DYNAMIC_PROCEDURES

#: family-wise level of the static-fit agreement test (a false stop costs a `--force`; a missed
#: second unit costs a wrong fit, so the level is not smaller)
LEVEL = 0.01
#: metadata keys a lab may record about the unit under test (`epsrig import --unit` writes `unit`)
UNIT_KEYS = ("unit", "unit_serial", "serial", "serial_number", "unit_id", "dut", "ecu_serial")
#: the bristle deflection reaches 95 % of its sliding value after 3 characteristic displacements
#: T_fs / sigma0 of travel in one direction (LuGre eq. 2: z = z_ss (1 - exp(-sigma0 phi / T_fs)))
SLIDING_DISPLACEMENTS = 3.0
STEPS = ("static", "lugre", "compare", "diagnose")
#: relative reach of a speed or load range's edge when two logs' ranges are intersected: a procedure
#: holds its level within a few percent, so windows of one nominal level fall inside it
SUPPORT_TOL = 0.1


@dataclass
class LogFacts:
    """What the checks read of one log: its metadata, how the run ended, when it faulted."""

    path: str
    metadata: dict
    exit_reason: str | None
    t_fault: float | None  # s  first fault / abort / safe-state event (None: none)

    @property
    def faulted(self) -> bool:
        r = self.exit_reason or ""
        return self.t_fault is not None or r.startswith(("fault", "abort"))


def log_facts(path: str | Path) -> LogFacts:
    """Metadata, exit reason and the first fault time of a log (EpsrigError when it is no log)."""
    from epsrig.log import LogReader

    if not Path(path).exists():
        raise EpsrigError(f"{path}: no such log file")
    with LogReader(path) as r:
        ts = [float(e["t"]) for e in r.events or () if e.get("kind") in ("fault", "abort", "safe_state")
              and isinstance(e.get("t"), int | float)]
        return LogFacts(str(path), dict(r.metadata or {}), r.exit_reason, min(ts) if ts else None)


# ---------------------------------------------------------------------------------------------------
# metadata
def unit_identity(metadata: dict) -> dict[str, Any]:
    """The metadata that name the unit, flattened to dotted keys (see the module docstring)."""
    out: dict[str, Any] = {k: metadata[k] for k in UNIT_KEYS if metadata.get(k) not in (None, "")}
    rc = metadata.get("rig_config")
    if isinstance(rc, dict):
        if rc.get("kind"):
            out["rig_config.kind"] = rc["kind"]
        if rc.get("kind") == "lab" and rc.get("name"):
            out["rig_config.name"] = rc["name"]
        if isinstance(rc.get("sim"), dict):
            out.update(_flat(rc["sim"], "rig_config.sim"))
    return out


def recording_rig(metadatas: Sequence[dict]) -> str | None:
    """The `--rig` that recorded every one of these logs ('sim', 'sim-direct', 'lab'), or None when
    a log does not say (an imported DAQ export) or they were recorded on different rigs."""
    rigs = set()
    for md in metadatas:
        rc = md.get("rig_config")
        kind = rc.get("kind") if isinstance(rc, dict) else None
        if kind not in ("sim", "lab"):
            return None
        rigs.add("sim-direct" if kind == "sim" and md.get("rig_transport") == "direct" else kind)
    return rigs.pop() if len(rigs) == 1 else None


def _flat(d: dict, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key))
        else:
            out[key] = v
    return out


def metadata_mismatch(facts: Sequence[LogFacts]) -> str | None:
    """One line naming the first log whose unit metadata differ from the first log's, or None."""
    if len(facts) < 2:
        return None
    ref = facts[0]
    ref_id = unit_identity(ref.metadata)
    for f in facts[1:]:
        ident = unit_identity(f.metadata)
        diff = [k for k in ref_id if k in ident and ident[k] != ref_id[k]]
        if diff:
            k = diff[0]
            more = f" (+{len(diff) - 1} more)" if len(diff) > 1 else ""
            return (f"{f.path}: another unit than {ref.path}: metadata {k} = {ident[k]!r} there "
                    f"{ref_id[k]!r}{more}")
    return None


# ---------------------------------------------------------------------------------------------------
# screening
def _travel_ok(path: str, params) -> str | None:
    """Why the log has no gross sliding for a LuGre fit (None: it has): no stretch between speed
    reversals travels `SLIDING_DISPLACEMENTS` times the presliding displacement T_fs / sigma0."""
    from epsrig.log import LogReader

    with LogReader(path) as r:
        if "phi_rot" not in r.signal_names():
            return None  # the fit names the missing signal itself
        phi = np.asarray(r.signals(["phi_rot"])["phi_rot"], float)
    phi = phi[np.isfinite(phi)]
    if phi.size < 2:
        return None
    fr = params.friction
    z_ss = max(fr.k0_pos, fr.k0_neg) / params.lugre.sigma0
    need = SLIDING_DISPLACEMENTS * z_ss
    best = _longest_travel(phi[:: max(1, phi.size // 200000)], z_ss)
    if best >= need:
        return None
    return (f"no gross sliding (largest rotor travel in one direction {best:.3g} rad, a LuGre fit needs "
            f"{need:.3g} rad = {SLIDING_DISPLACEMENTS:g} T_fs/sigma0)")


def _longest_travel(phi: np.ndarray, h: float) -> float:
    """The longest travel of `phi` in one direction, a reversal counted once the angle has come
    back by more than `h` from its extreme (so sensor noise does not split a run)."""
    start = peak = float(phi[0])
    up = None
    best = 0.0
    for p in map(float, phi):
        if up is None:
            if abs(p - start) > h:
                up, peak = p > start, p
        elif (p > peak) if up else (p < peak):
            peak = p
        elif abs(p - peak) > h:
            best, start, peak, up = max(best, abs(peak - start)), peak, p, not up
    return max(best, abs(peak - start))


def screen(paths: Sequence[str], step: str, params=None, facts: Sequence[LogFacts] | None = None
           ) -> tuple[list[str], list[str], list[LogFacts]]:
    """(the logs `step` uses, the notes on the others and on partly used ones, the facts of the kept).
    `step`: one of `STEPS`. EpsrigError when no log is left."""
    if step not in STEPS:
        raise ValueError(step)
    facts = list(facts) if facts is not None else [log_facts(p) for p in paths]
    kept, notes, kept_facts = [], [], []
    for f in facts:
        why = None
        if f.faulted and step != "static":
            at = f" at t = {f.t_fault:.3f} s" if f.t_fault is not None else ""
            why = f"faulted run ({f.exit_reason or 'fault event'}{at})"
        elif f.faulted and str(f.metadata.get("procedure", "")) not in DYNAMIC_PROCEDURES:
            at = f"t = {f.t_fault:.3f} s" if f.t_fault is not None else "the end"
            notes.append(f"{f.path}: faulted run ({f.exit_reason}): only its windows before {at} are used")
        elif step == "lugre" and params is not None:
            why = _travel_ok(f.path, params)
        if why:
            notes.append(f"{f.path}: left out: {why}")
            continue
        kept.append(f.path)
        kept_facts.append(f)
    if not kept:
        raise EpsrigError(f"{', '.join(map(str, paths))}: no log left to use ("
                          + "; ".join(n.split(': left out: ', 1)[-1] for n in notes) + ")")
    return kept, notes, kept_facts


# ---------------------------------------------------------------------------------------------------
# static fit agreement
@dataclass
class Agreement:
    """The static-fit agreement test of the logs of one pool (see the module docstring)."""

    level: float = LEVEL
    logs: list[dict] = field(default_factory=list)  # per log: p, W, nu, worst parameter (or why untested)
    disagreeing: str | None = None  # the log named when the test rejects
    message: str = ""

    def to_dict(self) -> dict:
        return {"test": "Wald, each log's eq. (3) against the other logs', F(3, nu) per direction, "
                "Bonferroni", "level": self.level, "logs": self.logs, "disagreeing": self.disagreeing}


def _wald(a, b) -> tuple[float, int, float, int]:
    """(W, parameters, p, nu) of two DirectionFits' parameter vectors (independent data)."""
    d = np.asarray(a.beta - b.beta, float)
    C = np.asarray(a.cov + b.cov, float)
    s = np.sqrt(np.maximum(np.diag(C), 1e-300))
    Cs = C / np.outer(s, s)  # correlation form: the columns' scales differ by 1e4
    ds = d / s
    w, V = np.linalg.eigh(Cs)
    keep = w > 1e-10 * max(float(w.max()), 1e-300)
    z = V[:, keep].T @ ds
    W = float(np.sum(z * z / w[keep]))
    k = int(keep.sum())
    nu = int(min(a.dof, b.dof))
    if nu <= 0 or k == 0:
        return W, k, float("nan"), nu
    return W, k, float(stats.f.sf(W / k, k, nu)), nu


def _worst(a, b, direction: str) -> str:
    names = ("k0", "kw", "kr")
    se = np.sqrt(np.maximum(np.diag(a.cov + b.cov), 1e-300))
    j = int(np.argmax(np.abs(a.beta - b.beta) / se))
    return (f"{names[j]}_{direction} {a.beta[j]:.4g} against {b.beta[j]:.4g}, "
            f"{abs(a.beta[j] - b.beta[j]) / se[j]:.1f} standard errors apart")


def _within(ws: Sequence, lo: float, hi: float, key) -> list:
    return [w for w in ws if lo <= abs(key(w)) <= hi]


def common_support(a: Sequence, b: Sequence) -> tuple[list, list]:
    """The windows of `a` and `b` at the speeds and loads both cover. Eq. (3) is a straight line in
    |omega_rot| and |F_r|; two logs of one unit that measured other ranges (a low-speed grid beside
    a preload run) disagree about the line wherever the friction is not straight (a Stribeck rise,
    a load-quadratic term), so their maps are compared where both measured. A range edge reaches
    SUPPORT_TOL further: two runs hold the same nominal level at slightly different mean speeds."""
    out_a, out_b = list(a), list(b)
    for key in (lambda w: w.omega, lambda w: w.F):
        va, vb = [abs(key(w)) for w in out_a], [abs(key(w)) for w in out_b]
        if not va or not vb:
            break
        lo, hi = max(min(va), min(vb)), min(max(va), max(vb))
        lo, hi = lo - SUPPORT_TOL * lo, hi + SUPPORT_TOL * hi
        out_a, out_b = _within(out_a, lo, hi, key), _within(out_b, lo, hi, key)
    return out_a, out_b


def static_agreement(windows: Sequence, order: Sequence[str], level: float = LEVEL) -> Agreement:
    """Each log's eq. (3) fit against the other logs' (windows carry their `log`); `order`: the
    logs as given (with two logs the second is named). Logs whose windows cannot be fitted on their
    own are listed as untested."""
    from .linear_fit import fit_linear

    by_log: dict[str, list] = {}
    for w in windows:
        by_log.setdefault(str(w.log), []).append(w)
    res = Agreement(level=level)
    logs = [str(p) for p in order if str(p) in by_log]
    if len(logs) < 2:
        return res
    tested = logs[1:] if len(logs) == 2 else logs
    rows = []
    for lg in tested:
        own, others = common_support(by_log[lg], [w for o in logs if o != lg for w in by_log[o]])
        try:
            fi, fo = fit_linear(own), fit_linear(others)
        except EpsrigError as e:
            res.logs.append({"log": lg, "tested": False, "why": str(e)})
            continue
        best = None
        for d in ("pos", "neg"):
            a, b = getattr(fi, d), getattr(fo, d)
            if not (a.rank_ok and b.rank_ok):
                continue
            W, k, p, nu = _wald(a, b)
            if math.isfinite(p) and (best is None or p < best[2]):
                best = (W, k, p, nu, _worst(a, b, d), d)
        if best is None:
            res.logs.append({"log": lg, "tested": False, "why": "no direction with a full-rank fit"})
            continue
        W, k, p, nu, worst, d = best
        rows.append({"log": lg, "tested": True, "W": W, "params": k, "nu": nu, "direction": d,
                     "p": min(1.0, 2.0 * p), "worst": worst})
    res.logs += rows
    m = max(1, len(rows))
    bad = [r for r in rows if r["p"] < level / m]
    if bad:
        r = min(bad, key=lambda r: r["p"])
        ref = "the other logs'" if len(logs) > 2 else logs[0] + "'s"
        res.disagreeing = r["log"]
        res.message = (f"{r['log']}: its static friction map disagrees with {ref} beyond their intervals "
                       f"(Wald test, direction {r['direction']}: W = {r['W']:.3g} on {r['params']} parameters, "
                       f"p = {r['p']:.2g} < {level / m:.2g}; {r['worst']}): another unit?")
    return res


# ---------------------------------------------------------------------------------------------------
def enforce(problem: str | None, force: bool, warn: Callable[[str], None]) -> None:
    """Stop on a pooling problem (one line), or with `force` warn and go on."""
    if not problem:
        return
    if not force:
        raise EpsrigError(f"{problem} (--force pools them anyway)")
    warn(f"{problem}; pooled anyway (--force)")


def check_pool(paths: Sequence[str], step: str, force: bool, say: Callable[[str], None], params=None
               ) -> tuple[list[str], list[str], list[LogFacts]]:
    """What a pooling command runs first: screen the logs for `step`, then the metadata check on
    the kept ones. Returns (kept logs, notes, the kept logs' facts) and says each note; stops (or
    warns) on another unit."""
    kept, notes, facts = screen(paths, step, params)
    for n in notes:
        say(f"note: {n}")
    enforce(metadata_mismatch(facts), force, lambda m: say(f"epsrig: warning: {m}"))
    return kept, notes, facts
