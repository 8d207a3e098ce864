"""A population of units: per parameter the median, a robust spread and the units outside it.

Per parameter over the n units: the median, the spread as the median absolute deviation scaled to a
normal sigma, ``sigma = 1.4826 * MAD`` (MAD = median |x - median|; 1.4826 = 1 / Phi^-1(3/4)), and
each unit's robust z-score ``z = |x - median| / sigma``. A unit is flagged when ``z > 3.5``, the
modified z-score rule of Iglewicz and Hoaglin (*How to Detect and Handle Outliers*, ASQC 1993):
median and MAD are not pulled by the outliers themselves, so with a few units out of many the
others still set the spread (a mean and standard deviation would widen around the outliers and hide
them). When at least half the units have the same value, MAD is 0; the spread is then the mean
absolute deviation scaled to sigma (``1.2533 * mean |x - median|``, sqrt(pi/2)), and when that is 0
too, every unit has the median and none is flagged.

The units' own fits set a floor: a spread smaller than what one fit resolves is the fits' noise,
not the units'. Given each unit's standard error (`se`, from its 95 % interval), z divides by
``max(1.4826 MAD, median se)``; on real units, which differ by more than one fit resolves, that is
the MAD itself. Without the floor, units that are the same up to their fits' noise (a batch from
one line, simulated units) would have a unit flagged by chance whenever a few fits happen to agree
more closely than the fits resolve (measured on 12 synthetic units of one truth: two flagged in
kr_pos at z 3.9 and 4.7, each within its own 95 % interval of the median).

With fewer than `MIN_UNITS` units there is no population to speak of (the median of two is their
mean and the MAD half their distance: each would be exactly 1 sigma out): `population` then says so
and forms none.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: MAD -> sigma of a normal distribution
MAD_TO_SIGMA = 1.4826
#: mean absolute deviation -> sigma of a normal distribution (the fallback when MAD is 0)
MEANAD_TO_SIGMA = 1.2533
#: Iglewicz-Hoaglin: |x - median| / (1.4826 MAD) above this is an outlier
Z_FLAG = 3.5
MIN_UNITS = 3
RULE = f"robust z = |x - median| / max(1.4826 MAD, fit se) > {Z_FLAG:g} (Iglewicz-Hoaglin)"


@dataclass(frozen=True)
class Spread:
    """One parameter over the units: `values` and `z` in the order of `Population.units`."""

    name: str
    median: float
    sigma: float  # 1.4826 MAD (or the mean-deviation fallback)
    values: tuple[float, ...]
    z: tuple[float, ...]
    flagged: tuple[int, ...]  # indices into Population.units
    resolution: float = 0.0  # the median standard error of the units' fits (0: not given)

    @property
    def scale(self) -> float:
        """What z divides by: the robust sigma, at least the fits' resolution."""
        return max(self.sigma, self.resolution)


@dataclass(frozen=True)
class Population:
    """The units (names), per parameter its `Spread`; `note` says why none was formed (`formed`)."""

    units: tuple[str, ...]
    params: tuple[Spread, ...] = ()
    note: str = ""
    rule: str = RULE
    flagged_units: dict[str, list[str]] = field(default_factory=dict)  # unit -> its flagged parameters

    @property
    def formed(self) -> bool:
        return bool(self.params)

    def to_json(self) -> dict:
        if not self.formed:
            return {"units": list(self.units), "n": len(self.units), "note": self.note}
        return {"units": list(self.units), "n": len(self.units), "rule": self.rule,
                "params": {s.name: {"median": s.median, "spread": s.sigma, "resolution": s.resolution, "z": list(s.z),
                                    "flagged": [self.units[i] for i in s.flagged]} for s in self.params},
                "flagged": self.flagged_units}


def spread(name: str, x: np.ndarray, resolution: float = 0.0) -> Spread:
    """Median, robust sigma, z-scores and flagged indices of the values `x` of one parameter;
    `resolution`: the fits' typical standard error, the least spread z divides by."""
    x = np.asarray(x, dtype=float)
    med = float(np.median(x))
    dev = np.abs(x - med)
    sigma = MAD_TO_SIGMA * float(np.median(dev))
    if sigma == 0.0:
        sigma = MEANAD_TO_SIGMA * float(np.mean(dev))
    scale = max(sigma, resolution)
    z = dev / scale if scale > 0 else np.zeros_like(dev)
    flagged = tuple(int(i) for i in np.flatnonzero(z > Z_FLAG))
    return Spread(name, med, sigma, tuple(float(v) for v in x), tuple(float(v) for v in z), flagged,
                  float(resolution))


def population(units: Sequence[str], values: np.ndarray, names: Sequence[str],
               se: np.ndarray | None = None) -> Population:
    """The population of `units` (one row of `values` per unit, one column per parameter `names`;
    `se` the same shape, each fit's standard error, sets the resolution floor); not formed (with a
    `note`) for fewer than `MIN_UNITS` units."""
    units = tuple(str(u) for u in units)
    V = np.asarray(values, dtype=float).reshape(len(units), len(names))
    if len(units) < MIN_UNITS:
        return Population(units, note=f"no population: {len(units)} fitted log(s), it needs at least {MIN_UNITS}")
    if not np.isfinite(V).all():
        bad = sorted({units[i] for i in np.flatnonzero(~np.isfinite(V).all(axis=1))})
        return Population(units, note=f"no population: {', '.join(bad)} has a parameter that is not finite")
    res = np.zeros(len(names))
    if se is not None:
        S = np.asarray(se, dtype=float).reshape(V.shape)
        res = np.array([float(np.median(c[np.isfinite(c)])) if np.isfinite(c).any() else 0.0 for c in S.T])
    params = tuple(spread(n, V[:, j], res[j]) for j, n in enumerate(names))
    flagged: dict[str, list[str]] = {}
    for s in params:
        for i in s.flagged:
            flagged.setdefault(units[i], []).append(s.name)
    return Population(units, params, flagged_units={u: flagged[u] for u in units if u in flagged})
