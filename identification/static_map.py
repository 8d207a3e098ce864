"""The measured static friction map (paper Fig. 4): friction level per speed direction on a
|omega_rot| x F grid, with the spread and sample count of each cell.

2Q map (the paper's; every preload of one sign): F = |F_r|. 4Q map (preloads of both signs): F is
the signed F_r, so the map has the four quadrants (sign omega_rot, sign F_r) and the level may
depend on the direction of the load; a 0 N column is always part of a 4Q grid (filled from the
fit when not measured) so that the two load signs are not interpolated across a gap. Eq. (3) is
then also fitted per quadrant (`fit_quadrants`), for the cells and for the estimator's continuation
outside the grid.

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

from .linear_fit import MIN_PER_DIRECTION, SPEED_LEVEL_ABS, SPEED_LEVEL_REL, cluster_levels, fit_direction
from .segments import Window


@dataclass
class StaticMap:
    omega: np.ndarray            # rad/s  |omega_rot| grid (ascending)
    F: np.ndarray                # N      |F_r| grid, or signed F_r (4Q), ascending
    T: dict[str, np.ndarray]     # "pos"/"neg": len(omega) x len(F) friction level (Nm, positive)
    spread: dict[str, np.ndarray]
    count: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]  # bool: cell has a measurement
    quadrants: dict[str, dict[str, float]] | None = None  # 4Q: eq. (3) per quadrant (k0, kw, kr)

    @property
    def signed(self) -> bool:
        return bool(self.F[0] < 0.0)

    def to_params(self) -> dict:
        """The `[friction_map]` table of a params file (`estimator.params.FrictionMap`)."""

        def tab(a):
            return [[float(v) for v in row] for row in a]

        quads = ({"quadrants": {q: {k: max(float(v), 0.0) for k, v in c.items()} for q, c in self.quadrants.items()}}
                 if self.quadrants else {})
        return {"omega": [float(v) for v in self.omega], "F": [float(v) for v in self.F], **quads,
                "T_pos": tab(self.T["pos"]), "T_neg": tab(self.T["neg"]),
                "spread_pos": tab(self.spread["pos"]), "spread_neg": tab(self.spread["neg"]),
                "count_pos": [[int(v) for v in row] for row in self.count["pos"]],
                "count_neg": [[int(v) for v in row] for row in self.count["neg"]]}


def _nearest(grid: np.ndarray, x: float) -> int:
    return int(np.argmin(np.abs(grid - x)))


def both_load_signs(windows: list[Window], F_zero: float = 100.0) -> bool:
    """Windows with the load of either sign (beyond F_zero N): the map gets a signed load axis."""
    F = [w.F_target if w.F_target is not None else w.F for w in windows]
    return min(F) < -F_zero and max(F) > F_zero


def build_static_map(windows: list[Window], fit=None, omega_tol=(0.05, 0.1), F_tol=(40.0, 0.05),
                     signed: bool = False) -> StaticMap:
    """Bin windows into the 2Q map (or the 4Q map, `signed`: the load axis is the signed F_r).
    `fit` (anything with `predict(omega, F)`: a `LinearFit`, or a `QuadrantFit` for a 4Q map) fills
    unmeasured cells."""
    if not windows:
        raise EpsrigError("no measuring windows for the static friction map")
    load = (lambda v: v) if signed else abs
    use_targets = all(w.omega_target is not None and w.F_target is not None for w in windows)
    if use_targets:
        om_vals = [abs(w.omega_target) for w in windows]
        F_vals = [load(w.F_target) for w in windows]
        omega = np.unique(np.round(om_vals, 9))
        F = np.unique(np.round(F_vals, 6))
    else:
        om_vals = [abs(w.omega) for w in windows]
        F_vals = [load(w.F) for w in windows]
        omega = cluster_levels(om_vals, *omega_tol)
        F = cluster_levels(F_vals, *F_tol)
    if signed and F[0] < 0.0 < F[-1] and not np.any(np.abs(F) <= F_tol[0]):
        F = np.sort(np.append(F, 0.0))   # the unloaded column between the two load signs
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
    quads = fit.quadrants if isinstance(fit, QuadrantFit) else None
    return StaticMap(omega=omega, F=F, T=T, spread=spread, count=count, measured=measured, quadrants=quads)


#: quadrant -> (speed direction, load sign), as `estimator.params.FrictionMap` numbers them
QUADRANT_SIGNS = {"q1": (1, 1), "q2": (-1, 1), "q3": (-1, -1), "q4": (1, -1)}


@dataclass
class QuadrantFit:
    """Eq. (3) per quadrant: {"q1": {"k0", "kw", "kr"}, ...}, with each quadrant's ci95 and windows."""

    quadrants: dict[str, dict[str, float]]
    ci95: dict[str, dict[str, list[float]]]
    n: dict[str, int]
    notes: list[str]

    def predict(self, omega, F) -> np.ndarray:
        """Level of the quadrant of (sign omega, sign F), F >= 0 counting as positive."""
        omega, F = np.broadcast_arrays(np.asarray(omega, float), np.asarray(F, float))
        out = np.empty(omega.shape)
        for q, (d, s) in QUADRANT_SIGNS.items():
            c = self.quadrants[q]
            sel = ((omega >= 0) == (d > 0)) & ((F >= 0) == (s > 0))
            out[sel] = c["k0"] + c["kw"] * np.abs(omega[sel]) + c["kr"] * np.abs(F[sel])
        return out


def fit_quadrants(windows: list[Window], fit, F_zero: float = 100.0) -> QuadrantFit:
    """Eq. (3) on each quadrant's windows; the unloaded windows (|F| <= F_zero) belong to both
    quadrants of their direction (they fix the k0 the two share at F = 0). A quadrant with too few
    windows for three parameters keeps its direction's eq. (3) from `fit` (a `LinearFit`), noted."""
    quads, ci, n, notes = {}, {}, {}, []
    p = fit.params
    for q, (d, s) in QUADRANT_SIGNS.items():
        ws = [w for w in windows if w.direction == d and (abs(w.F) <= F_zero or np.sign(w.F) == s)]
        dname = "pos" if d > 0 else "neg"
        # three parameters need windows at two speeds and two loads at least, and one more window
        # for a residual: fewer (a ripple or stick-slip can leave a few windows at constant speed)
        # gives a quadrant level anything the noise wants
        spans = (len(ws) >= max(MIN_PER_DIRECTION, 4)
                 and len(cluster_levels([abs(w.omega) for w in ws], SPEED_LEVEL_ABS, SPEED_LEVEL_REL)) >= 2
                 and len(cluster_levels([abs(w.F) for w in ws], 2 * F_zero, 0.05)) >= 2)
        df = fit_direction(ws, dname) if spans else None
        if df is None or not df.rank_ok:
            quads[q] = {k: p[f"{k}_{dname}"] for k in ("k0", "kw", "kr")}
            ci[q] = {k: fit.ci95[f"{k}_{dname}"] for k in ("k0", "kw", "kr")}
            notes.append(f"quadrant {q}: {len(ws)} windows do not span speed and load: eq. (3) of omega {dname}")
        else:
            quads[q] = {k: float(df.beta[j]) for j, k in enumerate(("k0", "kw", "kr"))}
            ci[q] = {k: [float(df.ci95[j, 0]), float(df.ci95[j, 1])] for j, k in enumerate(("k0", "kw", "kr"))}
        n[q] = len(ws)
    return QuadrantFit(quads, ci, n, notes)


#: why a level was dropped, for the note of `fit friction`
DROP_WHY = {"stick-slip": "stick-slip: the speed stops or reverses again and again (not gross sliding)",
            "speed not constant": "the mean speed does not hold",
            "not settled": "the speed never settles at its level",
            "speed reverses": "the speed reverses",
            "friction spread outlier": "friction spread far above the other windows'"}


def dropped_levels(dropped: list[tuple[float, float, str]], kept: list[Window], F_zero: float = 100.0) -> list[str]:
    """One line per reason: the (speed, load) levels whose candidate windows were rejected, with the
    count, and "level lost" where no window of that direction, speed and load was kept. Levels are
    clusters of |omega| (as in eq. 3's speed-level test) and of F_r (F_zero apart)."""
    if not dropped:
        return []
    om_all = [abs(o) for o, _, _ in dropped] + [abs(w.omega) for w in kept]
    F_all = [F for _, F, _ in dropped] + [w.F for w in kept]
    om_lv = cluster_levels(om_all, SPEED_LEVEL_ABS, SPEED_LEVEL_REL)
    F_lv = cluster_levels(F_all, F_zero, 0.05)

    def key(om: float, F: float) -> tuple[int, int, int]:
        return (1 if om >= 0 else -1, _nearest(om_lv, abs(om)), _nearest(F_lv, F))

    have = {key(w.omega, w.F) for w in kept}
    by_why: dict[str, dict[tuple[int, int, int], int]] = {}
    for om, F, why in dropped:
        k = key(om, F)
        by_why.setdefault(why, {})[k] = by_why.setdefault(why, {}).get(k, 0) + 1
    out = []
    for why, cells in by_why.items():
        parts = []
        for d, i in sorted({(d, i) for d, i, _ in cells}):
            js = sorted(j for dd, ii, j in cells if (dd, ii) == (d, i))
            lost = [j for j in js if (d, i, j) not in have]
            parts.append(f"{'+' if d > 0 else '-'}{om_lv[i]:.3g} rad/s at {', '.join(f'{F_lv[j]:.0f}' for j in js)} N "
                         f"({sum(cells[(d, i, j)] for j in js)}; "
                         + ("level lost" if len(lost) == len(js) else
                            f"lost at {', '.join(f'{F_lv[j]:.0f}' for j in lost)} N" if lost else "others kept") + ")")
        out.append(f"dropped {sum(cells.values())} window(s), {DROP_WHY.get(why, why)}: " + "; ".join(parts))
    return out
