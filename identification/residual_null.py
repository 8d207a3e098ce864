"""What a residual shows by chance: circular-shift surrogates for `compare`'s "where it fails".

`compare` slices the model error by regime (speed, load, rack position, rotor-angle phase, ...) and
looks for a rotor-angle order that explains it. Any residual concentrates somewhere and some order
always explains a little of it, so each of these findings is judged against the same search run on
residuals that cannot be related to the regimes.

The surrogate: the residual e circularly shifted in time by s samples. A shift keeps e's own
autocorrelation and every regime signal exactly and breaks only their alignment, so under H0 ("e is
unrelated to the regime signal", e stationary) the observed alignment is one draw among the shifts
and the rank of the observed statistic among the shifted ones is a valid p-value for these dependent
samples (a Monte-Carlo permutation test over the cyclic group). Shifts within one correlation time
of zero are left out: they nearly reproduce the observed alignment. Searching many orders or many
slices is part of the statistic (the maximum over them), so the search is in the null too: the order
of a rotor-angle slice is not chosen after the fact.

The cross-correlation of the residual with an input is prewhitened (Box & Jenkins): the input's AR
filter, fitted by least squares, is applied to both series; once one of two series is white, the
sample cross-correlation of independent series has standard deviation 1/sqrt(N) whatever the
other's autocorrelation (Bartlett), so the +-2.576/sqrt(N) band is a valid 99 % band only then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

#: surrogate shifts per test; p-values have a resolution of 1/(N_SHIFT + 1)
N_SHIFT = 399
#: the fixed seed of the shifts: the same log gives the same p-values every time
SEED = 20150802
#: longest AR order of the prewhitening filter
AR_MAX = 10


def correlation_length(e: np.ndarray, max_lag: int | None = None) -> int:
    """Lags until the residual's autocorrelation first drops below 1/e (at least 1 sample)."""
    x = np.nan_to_num(np.asarray(e, float) - np.nanmean(e))
    n = len(x)
    if n < 4 or not (x @ x) > 0:
        return 1
    L = min(max_lag or n // 4, n // 4)
    f = np.fft.rfft(x, 2 * n)
    r = np.fft.irfft(f * np.conj(f))[: L + 1]
    below = np.flatnonzero(r / r[0] < math.exp(-1.0))
    return int(below[0]) if below.size else L


def shifts(n: int, gap: int, n_shift: int = N_SHIFT, seed: int = SEED) -> np.ndarray:
    """`n_shift` circular shifts drawn from [gap, n - gap] (none when the record is too short)."""
    if n - 2 * gap < 2:
        return np.zeros(0, int)
    return np.random.default_rng(seed).integers(gap, n - gap + 1, n_shift)


def orthogonalised(e: np.ndarray, X: np.ndarray) -> np.ndarray:
    """e less its least-squares projection on the columns of X (the part X cannot explain)."""
    if X.size == 0:
        return e - e.mean()
    th, *_ = np.linalg.lstsq(X, e, rcond=None)
    return e - X @ th


def _shifted_products(X: np.ndarray, e: np.ndarray, sh: np.ndarray) -> np.ndarray:
    """[X^T roll(e, s) for s in sh] as rows, by FFT (all circular shifts at once, no BLAS)."""
    n = len(e)
    r = np.fft.irfft(np.fft.rfft(X, axis=0) * np.conj(np.fft.rfft(e))[:, None], n=n, axis=0)
    return r[np.asarray(sh) % n]


def _p_value(obs: float, null: np.ndarray) -> float:
    return float((1 + np.sum(null >= obs)) / (1 + len(null))) if len(null) else 1.0


@dataclass(frozen=True)
class AngleOrder:
    """The rotor-angle order whose cos/sin explains most of the residual, and whether that is more
    than the best of as many orders explains in a residual unrelated to the angle."""

    order: int
    share: float       # 1   share of the residual's squared sum the order explains
    p: float           # 1   shift p-value of the best share (the search over orders included)
    max_order: int


def angle_order(phi: np.ndarray, e: np.ndarray, basis: np.ndarray | None = None, max_order: int = 60,
                n_shift: int = N_SHIFT) -> AngleOrder:
    """Best rotor-angle order of `e` with its shift-calibrated p-value.

    `basis` (columns): what the residual is first orthogonalised against (speed and load terms):
    an error that depends on the speed is also correlated with the angle's harmonics over a short
    record, and that must not pass for an angle effect."""
    phi = np.asarray(phi, float)
    e = np.asarray(e, float)
    e = orthogonalised(e, basis if basis is not None else np.ones((len(e), 1)))
    orders = np.arange(1, max_order + 1)
    C, S = np.cos(np.outer(phi, orders)), np.sin(np.outer(phi, orders))
    cc, ss, cs = (C * C).sum(0), (S * S).sum(0), (C * S).sum(0)
    det = cc * ss - cs * cs
    ok = det > 1e-12 * np.maximum(cc * ss, 1e-300)

    sh = np.concatenate(([0], shifts(len(e), correlation_length(e), n_shift)))
    a, b = _shifted_products(C, e, sh), _shifted_products(S, e, sh)  # (shifts, orders)
    q = np.where(ok, (ss * a * a - 2 * cs * a * b + cc * b * b) / np.where(ok, det, 1.0), 0.0)
    q /= max(float(e @ e), 1e-300)  # a circular shift keeps the squared sum
    obs, null = q[0], q[1:].max(1)
    k = int(np.argmax(obs))
    return AngleOrder(order=int(orders[k]), share=float(obs[k]), p=_p_value(float(obs[k]), null),
                      max_order=max_order)


def slice_p_values(e: np.ndarray, masks: list[np.ndarray], n_shift: int = N_SHIFT,
                   min_count: int = 10) -> np.ndarray:
    """Family-wise p-value of each slice's error concentration (max-T over the slices).

    Statistic of a slice: its mean squared error over the whole log's, studentised by the mean and
    spread of that ratio over the shifted residuals (small slices vary more by chance); a slice's
    p-value is the share of shifts whose largest studentised ratio over all slices reaches the
    slice's own (Westfall-Young max-T: valid for the family, whatever the slices' overlap). Slices
    with fewer than `min_count` rows get p = 1."""
    e2 = np.nan_to_num(np.asarray(e, float)) ** 2
    n = len(e2)
    p = np.ones(len(masks))
    use = [i for i, m in enumerate(masks) if min_count <= int(np.sum(m)) < n]
    sh = shifts(n, correlation_length(np.sqrt(e2) * np.sign(np.nan_to_num(e))), n_shift)
    if not use or not len(sh) or not e2.sum() > 0:
        return p
    M = np.stack([np.asarray(masks[i], float) for i in use], axis=1)  # rows x slices
    ratio = _shifted_products(M, e2, np.concatenate(([0], sh))) / M.sum(0) / e2.mean()
    obs, null = ratio[0], ratio[1:].T  # slices, slices x shifts
    mu, sd = null.mean(1), np.maximum(null.std(1), 1e-12)
    z_obs = (obs - mu) / sd
    z_max = ((null - mu[:, None]) / sd[:, None]).max(0)
    for j, i in enumerate(use):
        p[i] = _p_value(float(z_obs[j]), z_max)
    return p


# ---------------------------------------------------------------------------------------------------
def ar_whitener(x: np.ndarray, p_max: int = AR_MAX) -> np.ndarray:
    """Coefficients a (a[0] = 1) of the AR filter that whitens x, order by BIC (least squares)."""
    x = np.asarray(x, float) - np.mean(x)
    n = len(x)
    best, best_bic = np.ones(1), n * math.log(max(float(x @ x) / max(n, 1), 1e-300))
    for p in range(1, min(p_max, n // 10) + 1):
        X = np.column_stack([x[p - k - 1: n - k - 1] for k in range(p)])
        y = x[p:]
        th, *_ = np.linalg.lstsq(X, y, rcond=None)
        r = y - X @ th
        s2 = max(float(r @ r) / len(y), 1e-300)
        bic = len(y) * math.log(s2) + p * math.log(len(y))
        if bic < best_bic:
            best, best_bic = np.concatenate(([1.0], -th)), bic
    return best


def prewhitened(e: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e, x) both filtered by x's whitening AR filter, the filter's start-up samples dropped."""
    a = ar_whitener(x)
    k = len(a) - 1
    ef = lfilter(a, [1.0], np.asarray(e, float) - np.mean(e))[k:]
    xf = lfilter(a, [1.0], np.asarray(x, float) - np.mean(x))[k:]
    return ef, xf


def predictable_share(e: np.ndarray) -> float:
    """Share of the residual's variance its own past predicts (1 - innovation / total variance of
    its BIC-chosen AR fit): 0 for white noise, near 1 for slow structure left in the residual."""
    e = np.nan_to_num(np.asarray(e, float))
    a = ar_whitener(e)
    k = len(a) - 1
    if not k:
        return 0.0
    r = lfilter(a, [1.0], e - e.mean())[k:]
    v = float(np.var(e[k:]))
    return max(0.0, 1.0 - float(np.var(r)) / v) if v > 0 else 0.0
