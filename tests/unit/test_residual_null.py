"""The chance level of `compare`'s findings: shift-calibrated angle order and slices, prewhitened CCF.

Each size test draws R independent records under H0 and counts rejections at level 5 %; the count is
Binomial(R, 0.05) when the test is valid, and the asserted range is that distribution's central
99.9 % band, so a valid test fails it once in a thousand runs (the draws are seeded: it is
deterministic). Residuals are AR(1) with a correlation time far above one sample, where a naive
white-noise test rejects nearly always.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from identification import residual_null as R

REPS = 120
LEVEL = 0.05


def _band(reps: int = REPS, level: float = LEVEL) -> tuple[int, int]:
    lo, hi = stats.binom.ppf([0.0005, 0.9995], reps, level)
    return int(lo), int(hi)


def _ar1(rng, n: int, rho: float) -> np.ndarray:
    from scipy.signal import lfilter

    return lfilter([1.0], [1.0, -rho], rng.normal(size=n))


def _rotor_angle(n: int) -> np.ndarray:
    # a sweep-like speed: the angle advances unevenly, about 20 revolutions over the record
    return np.cumsum(0.05 * np.abs(np.sin(np.arange(n) / 300.0)))


def test_angle_order_search_has_its_nominal_size_on_a_correlated_residual():
    rng = np.random.default_rng(7)
    n = 2000
    phi = _rotor_angle(n)
    hits = sum(R.angle_order(phi, _ar1(rng, n, 0.9), n_shift=199).p < LEVEL for _ in range(REPS))
    lo, hi = _band()
    assert lo <= hits <= hi, f"{hits} rejections of {REPS} (valid: {lo}..{hi})"


def test_angle_order_finds_a_ripple_that_explains_a_few_percent():
    rng = np.random.default_rng(8)
    n = 4000
    phi = _rotor_angle(n)
    e = _ar1(rng, n, 0.9)
    ripple = 0.8 * np.sin(7 * phi + 0.3)  # about 5 % of the residual's variance
    got = R.angle_order(phi, e + ripple)
    assert got.order == 7 and got.p < 0.01
    assert R.angle_order(phi, e).p > 0.01  # the same noise without it does not pass


def test_angle_order_is_not_fooled_by_an_error_that_depends_on_speed():
    rng = np.random.default_rng(9)
    n = 4000
    w = 5.0 * np.sin(np.arange(n) / 150.0)
    phi = np.cumsum(w) * 1e-2
    e = 0.5 * np.sign(w) + 0.05 * w + _ar1(rng, n, 0.5)
    basis = np.column_stack([np.ones(n), np.sign(w), w])
    assert R.angle_order(phi, e, basis).p > 0.01


def test_slice_p_values_have_their_nominal_size_and_find_a_real_concentration():
    rng = np.random.default_rng(10)
    n = 2000
    masks = [(np.arange(n) // 250) == j for j in range(8)] + [np.sin(np.arange(n) / 40.0) > 0.5]
    hits = sum(R.slice_p_values(_ar1(rng, n, 0.8), masks, n_shift=199).min() < LEVEL for _ in range(REPS))
    lo, hi = _band()
    assert lo <= hits <= hi, f"{hits} rejections of {REPS} (valid: {lo}..{hi})"
    e = _ar1(rng, n, 0.8)
    e[masks[3]] *= 3.0  # the error is three times larger in one eighth of the record
    p = R.slice_p_values(e, masks)
    assert p[3] < 0.01 and np.argmin(p) == 3


def test_prewhitened_ccf_band_holds_for_two_independent_slow_series():
    from identification.compare import Z99, ccf

    rng = np.random.default_rng(11)
    naive, white = [], []
    for _ in range(20):
        e, x = _ar1(rng, 3000, 0.95), _ar1(rng, 3000, 0.95)
        naive.append(np.mean(np.abs(ccf(e, x, 40)) > Z99 / np.sqrt(3000)))
        ef, xf = R.prewhitened(e, x)
        white.append(np.mean(np.abs(ccf(ef, xf, 40)) > Z99 / np.sqrt(len(ef))))
    # independent series: 1 % of the lags outside a valid 99 % band; without prewhitening far more
    assert np.mean(naive) > 0.2
    assert np.mean(white) < 0.03


def test_predictable_share_parts_white_noise_from_slow_structure():
    rng = np.random.default_rng(12)
    assert R.predictable_share(rng.normal(size=4000)) < 0.01
    assert R.predictable_share(_ar1(rng, 4000, 0.95)) > 0.8
