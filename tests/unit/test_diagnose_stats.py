"""The statistics of `diagnose` without a simulator: the corrected resampled t-test, the folds with a
gap, the identifiability gate and the physics-free competitor."""

from __future__ import annotations

import math

import numpy as np

from estimator.effects import library
from identification import diagnose_stats as st
from identification.effect_fit import FitResult
from identification.flexibility import free_params, input_basis


def test_corrected_t_is_more_conservative_than_the_naive_paired_t():
    rng = np.random.default_rng(1)
    d = 1e-3 + 0.5e-3 * rng.standard_normal(10)
    t_c, p_c = st.corrected_t(d, 100.0, 900.0, 0.0)
    naive = float(np.mean(d) / (np.std(d, ddof=1) / math.sqrt(10)))
    # variance factor (1/K + n_test/n_train) / (1/K) = (0.1 + 1/9) / 0.1
    assert math.isclose(naive / t_c, math.sqrt((0.1 + 1 / 9) / 0.1), rel_tol=1e-9)
    assert p_c > 0


def test_the_margin_is_the_null_hypothesis():
    d = np.array([0.9, 1.1, 1.0, 0.95, 1.05, 1.0, 0.98, 1.02, 1.0, 1.0]) * 1e-3
    assert st.corrected_t(d, 1, 9, 0.5e-3)[1] < 1e-4      # removes ~1 mNm > 0.5 mNm
    assert st.corrected_t(d, 1, 9, 1.5e-3)[1] > 0.999     # ... but not more than 1.5 mNm


def test_correct_t_false_alarm_rate_on_dependent_folds():
    """A useless regressor on AR(1) noise, 10 blocked folds: the corrected test at 5 % rejects H0
    ("removes nothing") in at most ~5 % of 300 trials (binomial 99 % bound: 9.6 %)."""
    rng = np.random.default_rng(7)
    n, K, rej = 2000, 10, 0
    f = np.minimum(np.arange(n) * K // n, K - 1)
    for _ in range(300):
        e = np.zeros(n)
        w = rng.standard_normal(n)
        for i in range(1, n):
            e[i] = 0.95 * e[i - 1] + w[i]
        x = np.cumsum(rng.standard_normal(n))
        A = np.column_stack([np.ones(n), x])
        d = []
        for j in range(K):
            te = f == j
            r0 = e[te] - e[~te].mean()
            th = np.linalg.lstsq(A[~te], e[~te], rcond=None)[0]
            r1 = e[te] - A[te] @ th
            d.append(math.sqrt(np.mean(r0 ** 2)) - math.sqrt(np.mean(r1 ** 2)))
        rej += st.corrected_t(np.array(d), n / K, n - n / K, 0.0)[1] < 0.05
    assert rej / 300 <= 0.096, rej


def test_folds_leave_a_gap_around_the_test_stretch():
    t = np.arange(1000) * 0.008
    log_id = np.zeros(1000, int)
    kind = np.zeros(1000, int)
    f, train = st.folds(t, log_id, kind, 10, gap=0.1)
    te = f == 3
    lo, hi = t[te].min(), t[te].max()
    near = (t > lo - 0.1) & (t < hi + 0.1)
    assert not (train[3] & near).any()
    assert train[3][~near].all()


def test_correlation_length_of_an_ar1_residual():
    rng = np.random.default_rng(0)
    n, a = 20000, 0.9
    e = np.zeros(n)
    w = rng.standard_normal(n)
    for i in range(1, n):
        e[i] = a * e[i - 1] + w[i]
    gap, tau = st.correlation_length(e, np.arange(n) * 0.01, np.zeros(n, int))
    # rho(L) = a^L < 1/e at L = ceil(1 / -ln a) = 10; tau = (1 + a) / (1 - a) = 19
    assert abs(gap - 0.10) < 0.021
    assert 15 < tau < 23


def test_identifiability_names_grid_edges_and_zero_intervals():
    lib = library([])
    eff = lib["stribeck"]
    lin = [p.name for p in eff.linear_params]
    nl = eff.nonlinear_params[0]
    grid = list(nl.grid)
    values = {f"stribeck.{k}": 0.001 for k in lin}
    ci = {f"stribeck.{k}": 0.01 for k in lin}
    fr = FitResult(["stribeck"], values, ci, 0.0, 100,
                   {"stribeck": {nl.name: grid[-1], **{k: 0.001 for k in lin}}})
    why = st.identifiability(fr, eff, tau=1.0)
    assert any("edge of its search range" in w for w in why)
    assert any("cover zero" in w for w in why)
    fr.effect_params["stribeck"][nl.name] = grid[len(grid) // 2]
    fr.ci95 = {k: 1e-4 for k in ci}
    assert st.identifiability(fr, eff, tau=1.0) == []
    # the interval is widened by sqrt(tau): 1e-4 * 20 > 1e-3
    assert st.identifiability(fr, eff, tau=400.0) != []


def test_physics_free_basis_has_as_many_parameters_as_the_effect():
    class Lg:
        sig = {"abs_omega": np.linspace(0, 50, 400), "u": np.ones(400), "t": np.arange(400) * 1e-3}

        def agg(self, x, smooth=True):
            return np.asarray(x)[::8]

    lib = library([])
    for name in ("stribeck", "load_quadratic", "inertia_error"):
        eff = lib[name]
        for b in input_basis(eff, [Lg()], free_params(eff)):
            cols = b.columns(Lg.sig, {})
            assert len(cols) == free_params(eff)
            assert all(np.ptp(c) > 0 for c in cols.values())   # no column is the constant


def _ar1(rng, n, a):
    e = np.zeros(n)
    w = rng.standard_normal(n)
    for i in range(1, n):
        e[i] = a * e[i - 1] + w[i]
    return e


def _cv_residuals(e, A, K=10):
    """Held-out residuals of the constant (e0) and of the constant + regressors (e1), blocked folds."""
    n = len(e)
    f = np.minimum(np.arange(n) * K // n, K - 1)
    e0, e1 = np.zeros(n), np.zeros(n)
    for j in range(K):
        te = f == j
        e0[te] = e[te] - e[~te].mean()
        th = np.linalg.lstsq(A[~te], e[~te], rcond=None)[0]
        e1[te] = e[te] - A[te] @ th
    return e0, e1


def test_batch_test_false_alarm_rate_on_dependent_rows():
    """The diagnosis' test: a useless (random-walk) regressor on AR(1) rows with tau = 39, held-out
    residuals of blocked folds, margin 0: it rejects H0 at 5 % in at most ~5 % of 300 trials
    (binomial 99 % bound 9.6 %). A test that took the rows as independent would reject far more."""
    rng = np.random.default_rng(11)
    n, rej = 3000, 0
    group = np.zeros(n, int)
    for _ in range(300):
        e = _ar1(rng, n, 0.95)
        A = np.column_stack([np.ones(n), np.cumsum(rng.standard_normal(n))])
        e0, e1 = _cv_residuals(e, A)
        rej += st.batch_test(e0, e1, group, 0.0)["p_value"] < 0.05
    assert rej / 300 <= 0.096, rej


def test_batch_test_finds_an_effect_the_fold_test_misses():
    """An effect term visible in the second half of the rows only (an effect a sweep excites at its
    high frequencies), AR(1) noise: the batch test rejects H0 "removes <= margin", the fold-level
    corrected t-test on the same held-out residuals does not at the Bonferroni level of ten candidates."""
    rng = np.random.default_rng(3)
    n = 4000
    x = np.where(np.arange(n) >= n // 2, np.sin(np.arange(n) * 0.05), 0.0)
    e = 0.6 * _ar1(rng, n, 0.9) + 2.0 * x
    A = np.column_stack([np.ones(n), x])
    e0, e1 = _cv_residuals(e, A)
    margin = 0.05
    bt = st.batch_test(e0, e1, np.zeros(n, int), margin)
    f = np.minimum(np.arange(n) * 10 // n, 9)
    d = np.array([math.sqrt(np.mean(e0[f == j] ** 2)) - math.sqrt(np.mean(e1[f == j] ** 2)) for j in range(10)])
    _, p_folds = st.corrected_t(d, n / 10, n - n / 10, margin)
    assert bt["p_value"] < 0.005 / 10
    assert p_folds > 0.005


def test_batch_test_margin_is_the_null_hypothesis():
    rng = np.random.default_rng(5)
    n = 4000
    e0 = rng.standard_normal(n)
    e1 = 0.5 * e0          # removes RMS 0.5 (exactly, to first order)
    g = np.zeros(n, int)
    assert st.batch_test(e0, e1, g, 0.4)["p_value"] < 1e-4
    assert st.batch_test(e0, e1, g, 0.6)["p_value"] > 0.999


def _ar1_tau(rng, n: int, tau: float) -> np.ndarray:
    """Unit-variance AR(1) rows with integrated autocorrelation time tau = (1 + a) / (1 - a)."""
    from scipy.signal import lfilter

    a = (tau - 1.0) / (tau + 1.0)
    x = lfilter([math.sqrt(1 - a * a)], [1.0, -a], rng.standard_normal(n + 2000))
    return x[2000:]  # past the filter's start-up


def test_batch_test_size_at_the_boundary_with_unequal_logs():
    """H0 at its boundary: the candidate's held-out residual is smaller than the baseline's by
    exactly the margin in RMS (independent AR(1) rows, sd 2 mNm against 2.5 mNm). Three logs of
    unequal length and correlation: 20 000 rows with a correlation time of 5 rows, 6000 with 40 and
    2000 with 150 (n tau: 1e5, 2.4e5, 3e5). Over 1000 draws the rejections at 5 % lie within the
    binomial 99.9 % band of the nominal level, on both sides: the stratified variance neither
    underestimates (a bold test) nor, with the logs' means equal here, overestimates it."""
    from scipy import stats

    rng = np.random.default_rng(0)
    sd, margin, n_draws = 2e-3, 0.5e-3, 1000
    sizes, taus = (20000, 6000, 2000), (5.0, 40.0, 150.0)
    group = np.concatenate([np.full(n, i) for i, n in enumerate(sizes)])
    rej = 0
    for _ in range(n_draws):
        e1 = np.concatenate([sd * _ar1_tau(rng, n, t) for n, t in zip(sizes, taus, strict=True)])
        e0 = np.concatenate([(sd + margin) * _ar1_tau(rng, n, t) for n, t in zip(sizes, taus, strict=True)])
        rej += st.batch_test(e0, e1, group, margin)["p_value"] < 0.05
    lo, hi = stats.binom.ppf(0.0005, n_draws, 0.05), stats.binom.ppf(0.9995, n_draws, 0.05)
    assert lo <= rej <= hi, (rej, lo, hi)
