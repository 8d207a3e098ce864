"""The measured 2-quadrant static friction map (paper Fig. 4): friction level per speed direction on a
|omega_rot| x |F_r| grid, with the spread and sample count of each cell.

Grid points are the procedure's targets (`omega_rot_target`, `F_preload`) when the windows carry
them, otherwise clusters of the measured window means (imported logs). A cell's value is the
mean of the per-window levels weighted by sample count; its spread is the standard deviation of all
friction samples in the cell (within-window noise plus the scatter between repetitions); its count
is the number of samples. Both directions share one grid (the `EpsParams.friction_map` schema);
a cell with no measurement is filled from the eq. (3) fit when one is given (count 0, spread 0), so
that the table the estimator interpolates has no holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epsrig.errors import EpsrigError

from .segments import Window


@dataclass
class StaticMap:
    omega: np.ndarray            # rad/s  |omega_rot| grid (ascending)
    F: np.ndarray                # N      |F_r| grid (ascending)
    T: dict[str, np.ndarray]     # "pos"/"neg": len(omega) x len(F) friction level (Nm, positive)
    spread: dict[str, np.ndarray]
    count: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]  # bool: cell has a measurement

    def to_params(self) -> dict:
        """The `[friction_map]` table of a params file (`estimator.params.FrictionMap`)."""

        def tab(a):
            return [[float(v) for v in row] for row in a]

        return {"omega": [float(v) for v in self.omega], "F": [float(v) for v in self.F],
                "T_pos": tab(self.T["pos"]), "T_neg": tab(self.T["neg"]),
                "spread_pos": tab(self.spread["pos"]), "spread_neg": tab(self.spread["neg"]),
                "count_pos": [[int(v) for v in row] for row in self.count["pos"]],
                "count_neg": [[int(v) for v in row] for row in self.count["neg"]]}


def cluster_levels(values, abs_tol: float, rel_tol: float) -> np.ndarray:
    """Centres of 1-D clusters: sorted values split where a gap exceeds abs_tol + rel_tol * value."""
    v = np.sort(np.asarray(values, float))
    if v.size == 0:
        return v
    groups, cur = [], [v[0]]
    for a in v[1:]:
        if a - cur[-1] > abs_tol + rel_tol * abs(cur[-1]):
            groups.append(cur)
            cur = [a]
        else:
            cur.append(a)
    groups.append(cur)
    return np.array([float(np.mean(g)) for g in groups])


def _nearest(grid: np.ndarray, x: float) -> int:
    return int(np.argmin(np.abs(grid - x)))


def build_static_map(windows: list[Window], fit=None, omega_tol=(0.05, 0.1), F_tol=(40.0, 0.05)
                     ) -> StaticMap:
    """Bin windows into the 2Q map. `fit` (a `LinearFit`) fills unmeasured cells."""
    if not windows:
        raise EpsrigError("no measuring windows for the static friction map")
    use_targets = all(w.omega_target is not None and w.F_target is not None for w in windows)
    if use_targets:
        om_vals = [abs(w.omega_target) for w in windows]
        F_vals = [abs(w.F_target) for w in windows]
        omega = np.unique(np.round(om_vals, 9))
        F = np.unique(np.round(F_vals, 6))
    else:
        om_vals = [abs(w.omega) for w in windows]
        F_vals = [abs(w.F) for w in windows]
        omega = cluster_levels(om_vals, *omega_tol)
        F = cluster_levels(F_vals, *F_tol)
    n, m = len(omega), len(F)
    acc = {d: [[[] for _ in range(m)] for _ in range(n)] for d in ("pos", "neg")}
    for w, ov, fv in zip(windows, om_vals, F_vals, strict=True):
        d = "pos" if w.direction > 0 else "neg"
        acc[d][_nearest(omega, ov)][_nearest(F, fv)].append(w)
    T, spread, count, measured = {}, {}, {}, {}
    for d in ("pos", "neg"):
        T[d] = np.zeros((n, m))
        spread[d] = np.zeros((n, m))
        count[d] = np.zeros((n, m), int)
        measured[d] = np.zeros((n, m), bool)
        for i in range(n):
            for j in range(m):
                ws = acc[d][i][j]
                if ws:
                    c = np.array([w.count for w in ws], float)
                    mu = np.array([w.T_fs for w in ws])
                    sd = np.array([w.spread for w in ws])
                    mean = float(np.sum(c * mu) / np.sum(c))
                    # pooled: within-window variance + scatter of the window means about the cell mean
                    var = float(np.sum(c * (sd**2 + (mu - mean) ** 2)) / np.sum(c))
                    T[d][i, j], spread[d][i, j], count[d][i, j] = mean, np.sqrt(var), int(c.sum())
                    measured[d][i, j] = True
                elif fit is not None:
                    sgn = 1.0 if d == "pos" else -1.0
                    T[d][i, j] = float(fit.predict(sgn * max(omega[i], 1e-12), F[j]))
    return StaticMap(omega=omega, F=F, T=T, spread=spread, count=count, measured=measured)
