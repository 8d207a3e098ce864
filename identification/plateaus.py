"""Constant-speed plateaus of a preload log, found from the signals: stretches whose *mean* speed
holds, not stretches whose sample speed has a small spread.

A cogging motor, a torque ripple or a compliant torsion bar modulates the speed inside every window
of a real rig (on an EPS with the torsion bar between the speed-holding robot and the rotor, several
rad/s of ripple at a few rad/s of mean speed). Eq. (3) needs the mean friction at the mean speed, and
such a ripple does not bias it: the map is linear in |omega_rot| while the speed keeps its sign, the
inertia term of eq. (1d) averages to J (omega_end - omega_start) / T, and a ripple torque periodic in
the rotor angle averages to zero over whole periods of it. What does break a window is

- the speed reversing inside it: stick-slip, the bristles stick again and the friction leaves the
  sliding level (a limit cycle of it removes the whole plateau, one isolated reversal splits it);
- the window not being one level: a transient (acceleration, a reversal's wind-up) or a drift.

So a plateau is found in four steps (`find_plateaus`):

1. runs: stretches where the speed averaged over `LEVEL_LEN` keeps its sign above `omega_min` while
   the preload is steady and the rack is clear of its end stops;
2. stick-slip: reversals of the speed (its `SLIP_LEN` average beyond `SLIP_SIGMAS` of its noise
   against the run's direction); two or more inside a run's level are a limit cycle and drop the run,
   one splits it there;
3. settle: a window opens `settle` after the smoothed speed first reaches the run's level and
   closes where it last reaches it (the acceleration before, the deceleration after);
4. whole periods: the window runs from the first to the last upward crossing of its mean level by
   the smoothed speed, so that it holds whole periods of whatever modulates the speed.

The acceptance test of a window's speed (`mean_holds`) compares the means of its two halves, cut at
the crossing nearest the middle: the mean holds when they agree within the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

#: s  the sign of the speed averaged over this long defines a run. The shortest plateau that can give
#: a window is smooth + settle + min_duration (0.05 + 0.2 + 0.25 s = 0.5 s): a centred average this
#: long keeps the sign of such a plateau's mean, and an excursion shorter than it (the slip phase of a
#: stick-slip cycle, a ripple trough) is not a reversal of the held speed
LEVEL_LEN = 0.5
#: s  averaging of the speed for the reversal test: 20 ms (the smoothing of domega/dt in eq. 1d)
#: resolves a slip's rebound (tens of ms on a rotor + torsion bar) and divides white sensor noise by
#: sqrt(20) at 1 kHz
SLIP_LEN = 0.02
#: 1  a reversal is the averaged speed beyond this many of its noise standard deviations against the
#: run's direction: 4 sigma is exceeded by Gaussian noise in 3e-5 of the samples, under one false
#: event per 30 s of 1 kHz samples near zero speed (and only where the speed already comes near zero)
SLIP_SIGMAS = 4.0
#: reversal events inside one run's level that make it a stick-slip limit cycle (one event is an
#: isolated disturbance: the run is split there instead)
SLIP_CYCLE = 2


@dataclass
class Plateau:
    """One candidate window [a, b) (sample indices) of a run, or a rejected run (`why` set)."""

    a: int
    b: int
    why: str = ""
    omega: float = math.nan   # rad/s  mean speed of the run (for the dropped-levels report)
    F: float = math.nan       # N      mean rack force of the run


def speed_noise(omega: np.ndarray) -> float:
    """Standard deviation of the white part of the speed noise, from second differences (a ripple or
    a ramp hardly shows in them at 1 kHz): median |d2| / 0.6745 / sqrt(6)."""
    d2 = np.diff(np.asarray(omega, float), 2)
    return float(np.median(np.abs(d2)) / 0.6745 / math.sqrt(6.0)) if d2.size else 0.0


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[a, b) of every run of True in `mask`."""
    e = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(e[::2], e[1::2], strict=True)]


def _up_crossings(x: np.ndarray) -> np.ndarray:
    """Indices i where x goes from < 0 to >= 0 (x[i-1] < 0 <= x[i])."""
    return np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0)) + 1


def settle_and_whole_periods(om_f: np.ndarray, a: int, b: int, d: int, n_settle: int) -> tuple[int, int]:
    """Steps 3 and 4 of the module docstring on the stretch [a, b) of direction d: (a2, b2), empty
    (a2 >= b2) when the speed never settles at a level."""
    x = d * om_f[a:b]
    n = b - a
    if n < 4:
        return a, a
    level = float(np.mean(x[n // 4: n - n // 4]))  # the middle half: the level, not the transients
    at = np.flatnonzero(x >= level)
    if at.size == 0:
        return a, a
    lo, hi = int(at[0]) + n_settle, int(at[-1]) + 1
    if hi - lo < 4:
        return a, a
    level = float(np.mean(x[lo:hi]))
    c = _up_crossings(x[lo:hi] - level)
    if c.size >= 2:  # at least one whole period of the modulation, both crossing samples in it
        lo, hi = lo + int(c[0]), lo + int(c[-1]) + 1
    return a + lo, a + hi


def mean_holds(om_f: np.ndarray, omega: np.ndarray, i0: int, i1: int, rel_tol: float, abs_tol: float) -> bool:
    """The mean speed of [i0, i1) holds within rel_tol |mean| + abs_tol: the means of the two halves
    agree, cut at the upward crossing of the mean nearest the middle so that each half holds whole
    periods of a modulation. A window with no such crossing inside (one whole period of a slow
    modulation: a cogging period lasts seconds at the slowest level, and its halves are its lobes,
    not a drift of the mean) must instead start and end at its mean speed: for a drift that is the
    stricter test (the ends lie the whole drift apart, the halves' means half of it)."""
    x = omega[i0:i1]
    n = len(x)
    if n < 4:
        return False
    mean = float(np.mean(x))
    tol = rel_tol * abs(mean) + abs_tol
    d = 1.0 if mean >= 0 else -1.0
    c = _up_crossings(d * (om_f[i0:i1] - mean))
    c = c[(c > n // 20) & (c < n - n // 20)]
    if c.size == 0:
        return abs(om_f[i0] - mean) <= tol and abs(om_f[i1 - 1] - mean) <= tol
    mid = int(c[np.argmin(np.abs(c - n // 2))])
    return abs(float(np.mean(x[:mid])) - float(np.mean(x[mid:]))) <= tol


def find_plateaus(omega: np.ndarray, F: np.ndarray, ok: np.ndarray, fs: float, omega_min: float,
                  smooth: float, settle: float, min_duration: float) -> list[Plateau]:
    """Candidate windows of a log (module docstring, steps 1-4): `ok` marks the samples with a steady
    preload and the rack clear of the end stops; `smooth` s is the averaging of the speed for the
    level and crossing tests."""
    omega = np.asarray(omega, float)
    om_c = uniform_filter1d(omega, max(1, int(round(LEVEL_LEN * fs))), mode="nearest")
    om_f = uniform_filter1d(omega, max(1, int(round(smooth * fs))), mode="nearest")
    n_slip = max(1, int(round(SLIP_LEN * fs)))
    om_r = uniform_filter1d(omega, n_slip, mode="nearest")
    thr = SLIP_SIGMAS * speed_noise(omega) / math.sqrt(n_slip)
    n_settle = int(round(settle * fs))
    n_min = int(math.ceil(min_duration * fs))
    n_lvl = int(round(LEVEL_LEN * fs))
    out: list[Plateau] = []
    for d in (1, -1):
        for a, b in true_runs(ok & (d * om_c >= omega_min)):
            if b - a < n_min:
                continue
            # stops: the speed at creep (below omega_min) or reversed; they separate the levels of a
            # run (the speed hold passes through a stop between two levels of one sign) and they
            # are the stick phases of stick-slip
            stop = (d * om_f[a:b] < omega_min) | (d * om_r[a:b] < -thr)
            for p in _pieces(omega, F, om_f, a, b, d, [(a + i, a + j) for i, j in true_runs(stop)],
                             n_min + n_settle, n_min, n_settle):
                out += _by_level(p, omega, F, om_c, d, 2 * n_lvl) if p.why == "stick-slip" else [p]
    out.sort(key=lambda p: p.a)
    return out


def _by_level(p: Plateau, omega, F, om_c, d: int, n_part: int, depth: int = 3) -> list[Plateau]:
    """A stick-slip stretch split where its speed passes from one level to the next (the speed hold
    passes through a stop between two levels, which stick-slip hides), so that each dropped level is
    reported at its own speed: at the change point of the mean (the maximum of the CUSUM of the
    LEVEL_LEN-averaged speed) when the two parts' means are a factor 1.5 or more apart (the levels of
    a preload grid are 2x or more apart; averaged over many cycles, one level's speed far less) and
    each part is `n_part` samples or longer."""
    x = d * om_c[p.a:p.b]
    if depth == 0 or x.size < 2 * n_part:
        return [p]
    S = np.cumsum(x - np.mean(x))[n_part - 1: x.size - n_part]
    k = n_part + int(np.argmax(np.abs(S)))
    m1, m2 = float(np.mean(x[:k])), float(np.mean(x[k:]))
    if min(m1, m2) <= 0 or max(m1, m2) < 1.5 * min(m1, m2):
        return [p]
    parts = []
    for a, b in ((p.a, p.a + k), (p.a + k, p.b)):
        parts += _by_level(Plateau(a, b, p.why, float(np.mean(omega[a:b])), float(np.mean(F[a:b]))),
                           omega, F, om_c, d, n_part, depth - 1)
    return parts


def _pieces(omega, F, om_f, a: int, b: int, d: int, stops: list[tuple[int, int]], n_window: int, n_min: int,
            n_settle: int) -> list[Plateau]:
    """The candidates of the run [a, b) split at its stops. Consecutive stops with less than a
    window's length (`n_window`) between them are a stick-slip stretch when there are SLIP_CYCLE of
    them or more: rejected as one candidate, at its mean speed and load."""
    bounds = [a] + [x for s in stops for x in s] + [b]
    gaps = [(bounds[2 * k], bounds[2 * k + 1]) for k in range(len(bounds) // 2)]  # moving stretches
    out: list[Plateau] = []
    k = 0
    while k < len(gaps):
        j = k
        while j + 1 < len(gaps) and gaps[j + 1][1] - gaps[j + 1][0] < n_window and gaps[j][1] - gaps[j][0] < n_window:
            j += 1
        if j - k + 1 > SLIP_CYCLE:  # SLIP_CYCLE stops or more between short moving stretches
            s0, s1 = gaps[k][0], gaps[j][1]
            out.append(Plateau(s0, s1, "stick-slip", float(np.mean(omega[s0:s1])), float(np.mean(F[s0:s1]))))
            k = j + 1
            continue
        pa, pb = gaps[k]
        info = {"omega": float(np.mean(omega[pa:pb])), "F": float(np.mean(F[pa:pb]))} if pb > pa else {}
        if pb - pa < n_min:
            out.append(Plateau(pa, max(pa, pb), "too short", **info))
        else:
            a2, b2 = settle_and_whole_periods(om_f, pa, pb, d, n_settle)
            out.append(Plateau(a2, b2, "" if b2 > a2 else "not settled", **info))
        k += 1
    return out
