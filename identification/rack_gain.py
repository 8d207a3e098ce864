"""What a candidate effect does for the rack-force estimate, on data its fit has not seen.

The friction balance can miss an effect that matters to the estimator: a few ms of delay between
T_sen and the load cell removes little of the friction residual's RMS, yet the estimator (paper
Fig. 8) integrates the torque balance and carries the error into F_r_hat. So each candidate is also
scored on the estimator's own output: for every training set of diagnose's blocked cross-validation
the model (eq. 3 and the effects, searched on their grids as `cv_model` does) is written as
EpsParams, the offline estimator runs over each log with F_r, and its error F_r - F_r_hat is kept on
the samples of the test stretch only (the time span of the fold's blocks in that log). The
estimator is causal: the estimate on a held-out sample comes from params that did not see it.

Test (`score`), per log: H0 "the candidate lowers the log's held-out rack-force RMS error by no
more than that RMS's own standard error" — an improvement inside the error figure's sampling band
is immaterial to the estimate, and the band is measured on the user's log, not set. The statistic
is diagnose_stats.batch_test on the log's full-rate samples (batches of BATCH_TAU integrated
autocorrelation times of the loss difference: valid for these dependent samples as for the
friction rows); the standard error comes from the same batching of e0^2. Each log is its own test
(`best_log`), counted in diagnose's Bonferroni family as a kind of observation: the logs differ in
what they excite (a long quasi-static preload run has rack-force errors of its own that no dynamic
effect changes, and pooled by samples it would drown the sweep where a delay acts).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from . import diagnose_stats as st
from .effect_data import LogData
from .effect_fit import Problem, params_with_fit
from .load_direction import NAME as LOAD_DIR

#: what a log needs for the estimator's error: its inputs (paper Fig. 8), the load cell, time
ESTIMATOR_SIGNALS = ("t", "T_sen", "T_em", "omega_rot", "phi_rot", "F_r")


def sample_folds(lg: LogData, t_rows: np.ndarray, fold_rows: np.ndarray, k: int) -> np.ndarray:
    """Per full-rate sample of `lg`: the fold whose test stretch (time span of its sliding blocks in
    this log) holds it, -1 outside every stretch (the gaps, rest before the first block)."""
    t = np.asarray(lg.raw["t"], float)
    out = np.full(t.size, -1, int)
    for j in range(k):
        tj = t_rows[fold_rows == j]
        if tj.size:
            out[(t >= tj.min()) & (t <= tj.max())] = j
    return out


class RackForceCV:
    """Held-out rack-force errors of effect lists on diagnose's folds, each list computed once."""

    def __init__(self, prob: Problem, folds: np.ndarray, train: list[np.ndarray], k: int, params):
        self.prob, self.train, self.k, self.params = prob, train, k, params
        self.logs = [i for i, lg in enumerate(prob.logs) if all(n in lg.raw for n in ESTIMATOR_SIGNALS)]
        slide = prob.kind == 0
        self.sample_fold = {i: sample_folds(prob.logs[i], prob.t[slide & (prob.log_id == i)],
                                            folds[slide & (prob.log_id == i)], k) for i in self.logs}
        self.span = (max(float(np.nanmax(np.abs(lg.sig["omega_rot"]))) for lg in prob.logs),
                     max(float(np.nanmax(np.abs(lg.sig["F_r"]))) for lg in prob.logs))
        self._memo: dict[tuple[str, ...], np.ndarray] = {}
        self._given: np.ndarray | None = None

    @property
    def names(self) -> dict[int, str]:
        """The name of each log with F_r, by its index in the problem."""
        return {i: self.prob.logs[i].name for i in self.logs}

    @property
    def group(self) -> np.ndarray:
        """The log of each sample of the concatenated errors (the batch test's groups)."""
        return np.concatenate([np.full(self.sample_fold[i].size, i) for i in self.logs]) if self.logs \
            else np.zeros(0, int)

    def __call__(self, effects: list[str]) -> np.ndarray:
        """F_r - F_r_hat per sample of every log with F_r, concatenated; NaN outside the test stretches."""
        key = tuple(effects)
        if key not in self._memo:
            out = {i: np.full(self.sample_fold[i].size, np.nan) for i in self.logs}
            for j in range(self.k):
                if not any((self.sample_fold[i] == j).any() for i in self.logs):
                    continue
                fr = self.prob.fit(list(effects), rows=self.train[j], refine=False)
                P = params_with_fit(self.params, fr, self.prob.lib, span=self.span if LOAD_DIR in fr.effects else None)
                for i in self.logs:
                    te = self.sample_fold[i] == j
                    if te.any():
                        stop = int(np.flatnonzero(te)[-1]) + 1  # nothing after the test stretch is kept
                        out[i][:stop][te[:stop]] = self.prob.logs[i].rack_force_error(P, stop)[te[:stop]]
            self._memo[key] = np.concatenate([out[i] for i in self.logs]) if self.logs else np.zeros(0)
        return self._memo[key]

    def given(self) -> np.ndarray:
        """F_r - F_r_hat of the params as given (not refitted: the model the user runs now) on the same
        samples as `__call__`, NaN outside the test stretches; one estimator run per log."""
        if self._given is None:
            parts = [np.where(self.sample_fold[i] >= 0, self.prob.logs[i].rack_force_error(self.params), np.nan)
                     for i in self.logs]
            self._given = np.concatenate(parts) if parts else np.zeros(0)
        return self._given


def rms_se(e: np.ndarray, group: np.ndarray, tau: float) -> float:
    """Standard error of RMS(e) (N) from batch means of e^2 within each group, batches of
    BATCH_TAU * `tau` samples (the delta method: se(R) = se(mean e^2) / (2 R))."""
    ok = np.isfinite(e)
    e, group = e[ok], group[ok]
    if e.size < 4:
        return math.inf
    R = math.sqrt(float(e @ e) / e.size)
    m = st.batch_means([e[group == i] ** 2 for i in np.unique(group)], st.batch_rows(tau))
    if m.size < 2 or R <= 0:
        return math.inf
    return math.sqrt(float(np.var(m, ddof=1)) / m.size) / (2 * R)


def score(e0: np.ndarray, e1: np.ndarray, group: np.ndarray) -> dict:
    """The candidate's held-out rack-force figures against the baseline's (module docstring): RMS
    before/after (N), the band (the baseline RMS's standard error, the test's margin), p-value."""
    ok = np.isfinite(e0) & np.isfinite(e1)
    if ok.sum() < 4:
        return {"rmse_base": math.nan, "rmse": math.nan, "band": math.nan, "p_value": 1.0, "gain": 0.0}
    bt = st.batch_test(e0, e1, group, 0.0)  # the batching and its standard error; the margin below
    band = rms_se(e0[ok], group[ok], bt["tau_rows"])
    R0 = math.sqrt(float(np.mean(e0[ok] ** 2)))
    R1 = math.sqrt(float(np.mean(e1[ok] ** 2)))
    t, p = 0.0, 1.0
    if "se" in bt and math.isfinite(band):  # batch_test's t-test of R0 - R1 against the band as margin
        diff = (R0 - R1) - band
        se = bt["se"]
        t = diff / se if se > 0 else (math.inf if diff > 0 else -math.inf)
        p = float(stats.t.sf(t, bt["df"]))
    return {"rmse_base": R0, "rmse": R1, "band": band, "p_value": p, "t": float(t),
            "gain": (R0 - R1) / R0 if R0 > 0 else 0.0, "samples": int(ok.sum()), "batches": bt["batches"]}


def best_log(e0: np.ndarray, e1: np.ndarray, group: np.ndarray, names: dict[int, str]) -> dict | None:
    """`score` on each log (`group` the log of each sample, `names` its name) and the one with the
    smallest p-value, with `log` its name and `logs` the number tested (its Bonferroni count)."""
    rows = []
    for i, name in names.items():
        m = group == i
        sc = score(e0[m], e1[m], group[m])
        if sc.get("samples", 0):
            rows.append({**sc, "log": name})
    if not rows:
        return None
    return {**min(rows, key=lambda r: (r["p_value"], -r["gain"])), "logs": len(rows)}


#: candidates scored beside the named effects: the first step's best by held-out friction reduction.
#: One: the text reports the best unnamed candidate's figure only, and each candidate scored costs
#: 2 k estimator runs over the logs (measured: a diagnose of two logs 28.6 s with three, 20.0 s with
#: one, the same text printed)
TOP = 1


def rack_figures(rack: RackForceCV, rows: list[dict], base: list[str], named: list[str], alpha: float) -> None:
    """`rack_force` in each named row (the model with every named effect against the same model
    without this one: what it adds to the model a refit with all of them gives; the effects named
    before it are not enough, since one named later can dominate the error it is scored on: on an
    independent rig's pair, inertia 1.5x and a friction drift, the drift lowered the sweep's error
    only from 110 to 105 N without the inertia term, while the held-out second sweep's error with
    both was 9.8 N against 34.1 N with the inertia term alone) and in the TOP best other rows
    (against the baseline):
    `best_log`'s figures with `passes_test` at `alpha` / the number of (row, log) tests, the test
    against the params as given (`_against_given`) and `material`: both passed. Reported, not
    a test that names: on the project's mismatch world with no hidden effect a delay term lowers the
    rack-force error of the 1-mass model's unmodelled lags too (measured: `signal_delay` beyond its
    band in the `all` variant), so a gain on the estimate alone is no evidence of which physics it is."""
    if not rack.logs:
        return
    others = [r for r in rows if r["name"] not in named and r["error_reduction"] > 0][:TOP]
    chosen = [r for r in rows if r["name"] in named] + others
    m = max(len(chosen) * len(rack.logs), 1)
    for r in chosen:
        if r["name"] in named:
            e0, e1 = rack(base + [n for n in named if n != r["name"]]), rack(base + named)
        else:
            e0, e1 = rack(base), rack(base + [r["name"]])
        rf = best_log(e0, e1, rack.group, rack.names)
        if rf is not None:
            rf["passes_test"] = bool(rf["p_value"] < alpha / m)
            rf["tests"] = m
            rf.update(_against_given(rack, e1, rf["log"], alpha / m))
            rf["material"] = rf["passes_test"] and rf["beats_given"]
        r["rack_force"] = rf


def _against_given(rack: RackForceCV, e1: np.ndarray, log: str, level: float) -> dict:
    """The step's refit against the params as given, on the log `best_log` chose: `rmse_given`,
    `p_given` and `beats_given` (the same test at `level`). The refitted baseline is the controlled
    comparison (same data, same search, without the effect), but it can be worse than what the user
    runs: eq. (3) refitted on a low-speed grid without a Stribeck term is pulled up by the rise
    (measured on an independent rig: 49.7 N on its sweep against 12.6 N with the params given, 12.1 N
    with the term), and the gain over a model nobody runs is no gain to the estimate. The given
    params' LuGre part was fitted on one of these logs, which favours them: the comparison errs
    toward "immaterial"."""
    i = next(k for k, name in rack.names.items() if name == log)
    msk = rack.group == i
    sc = score(rack.given()[msk], e1[msk], rack.group[msk])
    return {"rmse_given": sc["rmse_base"], "p_given": sc["p_value"], "beats_given": bool(sc["p_value"] < level)}
