"""The pointer's order analysis over the rotor angle (identification.rotor_orders): a ripple at a
non-integer order is found at its order and claimed against the shifted residuals' level with the
search over orders inside the null; without a ripple the claim is no more frequent than its level.

The rows are those of a sweep: the rotor angle goes back and forth over +-190 rad (the rack stroke
times i_APA), the residual is AR(1) with a correlation time of 20 blocks (what the 1-mass model
leaves), and an additive ripple changes sign with the speed in z = e / u.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from identification.pointer import _lags, _shifted, rank
from identification.rotor_orders import order_row

N, TAU, SHIFTS = 3000, 20.0, 200


def _rows(rng: np.random.Generator, ripple: float, order: float = 5.7):
    t = np.arange(N) * 0.008
    phi = 150 * np.sin(2 * np.pi * 0.05 * t) + 40 * np.sin(2 * np.pi * 0.7 * t)
    sgn = np.where(np.gradient(phi, t) >= 0, 1.0, -1.0)
    a = np.exp(-1 / TAU)
    x = rng.normal(0, np.sqrt(1 - a * a), N)
    e = np.empty(N)
    e[0] = rng.normal()
    for i in range(1, N):
        e[i] = a * e[i - 1] + x[i]
    z = 1e-3 * e + ripple * np.sin(order * phi + 0.3) * sgn
    folds = np.minimum(np.arange(N) * 10 // N, 9)
    return z, phi, sgn, folds


def _p(row: dict) -> float:
    return float((1 + np.sum(row["null"] >= row["explained"])) / (1 + len(row["null"])))


def test_a_fractional_ripple_is_found_at_its_order():
    z, phi, sgn, folds = _rows(np.random.default_rng(1), 0.5e-3)
    row = order_row(z, phi, sgn, folds, _shifted(z, _lags(N, 50, SHIFTS)))
    assert abs(row["order"] - 5.7) <= row["order_resolution"]
    assert row["explained"] > 5 * np.quantile(row["null"], 0.95)
    assert _p(row) <= 0.01


def test_without_a_ripple_the_claim_keeps_its_level():
    """20 independent residuals without a ripple: rejections at 5 % within the binomial 99.9 % bound
    (a null without the search over orders would reject nearly always)."""
    rng = np.random.default_rng(2)
    rejected = 0
    for _ in range(20):
        z, phi, sgn, folds = _rows(rng, 0.0)
        rejected += _p(order_row(z, phi, sgn, folds, _shifted(z, _lags(N, 50, SHIFTS)))) < 0.05
    assert rejected <= stats.binom.ppf(0.999, 20, 0.05), rejected


def test_the_ranking_holds_the_rotor_angle_row():
    z, phi, sgn, folds = _rows(np.random.default_rng(3), 0.5e-3)
    speed = np.abs(np.gradient(phi))
    rows = rank(z, sgn, speed, {"F_r": np.sin(phi / 30)}, folds, SHIFTS, 50, phi)
    assert rows[0]["signal"] == "phi_rot" and abs(rows[0]["order"] - 5.7) <= rows[0]["order_resolution"]
