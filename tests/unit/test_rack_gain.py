"""The rack-force objective's test (identification.rack_gain.score) on synthetic held-out errors with
the autocorrelation of an estimator's error: its size under H0 and its power on a real gain.

The estimator's rack-force error is a low-passed process (the observer and output filter): AR(1)
with a correlation time of ~100 samples at 1 kHz is what the sweeps show. The test's H0 is "the
candidate lowers the RMS by no more than the RMS's standard error", so with errors of equal RMS
(no gain at all) it must reject at most at the nominal rate; a gain of several bands must be found.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from identification.rack_gain import best_log, score

N, TAU, ALPHA, DRAWS = 8000, 100.0, 0.05, 200


def _ar1(rng: np.random.Generator, n: int, tau: float, rms: float) -> np.ndarray:
    a = np.exp(-1.0 / tau)
    w = rng.normal(0.0, rms * np.sqrt(1 - a * a), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, rms)
    for i in range(1, n):
        x[i] = a * x[i - 1] + w[i]
    return x


def test_no_gain_is_rejected_at_most_at_the_nominal_rate():
    """Two independent errors of equal RMS: the candidate gains nothing. Rejections at ALPHA over
    DRAWS independent draws stay within the binomial 99.9 % bound of the nominal rate (the margin
    of one standard error makes the test conservative, so far fewer is expected)."""
    rng = np.random.default_rng(7)
    g = np.zeros(N, int)
    rejected = sum(score(_ar1(rng, N, TAU, 40.0), _ar1(rng, N, TAU, 40.0), g)["p_value"] < ALPHA
                   for _ in range(DRAWS))
    assert rejected <= stats.binom.ppf(0.999, DRAWS, ALPHA), rejected


def test_a_gain_of_a_quarter_is_found_and_its_band_is_the_rms_uncertainty():
    rng = np.random.default_rng(3)
    g = np.zeros(N, int)
    e0 = _ar1(rng, N, TAU, 40.0)
    sc = score(e0, 0.75 * e0, g)
    assert sc["p_value"] < 1e-6 and abs(sc["gain"] - 0.25) < 1e-9
    # the band is the standard error of the RMS: for a Gaussian AR(1) error, Var(e^2) = 2 sigma^4 and
    # e^2 has the autocorrelation a^(2|k|), integrated time T = (1 + a^2) / (1 - a^2); the delta method
    # gives se(RMS) = sigma / 2 * sqrt(2 T / N). Batch means estimate it within a factor of two.
    a2 = np.exp(-2.0 / TAU)
    expected = 40.0 / 2 * np.sqrt(2 * (1 + a2) / (1 - a2) / N)
    assert expected / 2 < sc["band"] < 2 * expected, (sc["band"], expected)


def test_each_log_is_its_own_test_and_the_best_is_reported():
    """A long log where nothing changes does not drown a short one where the candidate gains."""
    rng = np.random.default_rng(11)
    long0 = _ar1(rng, 6 * N, TAU, 80.0)
    short0 = _ar1(rng, N, TAU, 40.0)
    e0 = np.concatenate([long0, short0])
    e1 = np.concatenate([long0, 0.7 * short0])
    g = np.concatenate([np.zeros(6 * N, int), np.ones(N, int)])
    pooled = score(e0, e1, g)
    best = best_log(e0, e1, g, {0: "preload.mcap", 1: "sweep.mcap"})
    assert best["log"] == "sweep.mcap" and best["logs"] == 2 and best["p_value"] < 1e-6
    assert best["gain"] > 5 * pooled["gain"]


class _Rack:
    """What `_against_given` reads of a RackForceCV: the logs' names, the group of each sample and
    the held-out errors of the params as given."""

    def __init__(self, given: np.ndarray, group: np.ndarray):
        self.names, self.group, self._given = {0: "preload.mcap", 1: "sweep.mcap"}, group, given

    def given(self) -> np.ndarray:
        return self._given


def test_an_effect_is_weighed_against_the_params_given_too():
    """A refit that beats a poor refitted baseline but not the params the user runs is no gain to the
    estimate: on the sweep the given params err as much as the refit with the effect (40 N each,
    independent errors) -> not beaten; where they err 60 N against the effect's 40 N -> beaten.
    The preload log's samples (another group) must not enter the sweep's figures."""
    from identification.rack_gain import _against_given

    rng = np.random.default_rng(3)
    group = np.repeat([0, 1], N)
    e1 = np.concatenate([_ar1(rng, N, TAU, 5.0), _ar1(rng, N, TAU, 40.0)])
    same = np.concatenate([_ar1(rng, N, TAU, 500.0), _ar1(rng, N, TAU, 40.0)])
    worse = np.concatenate([_ar1(rng, N, TAU, 5.0), _ar1(rng, N, TAU, 60.0)])
    a = _against_given(_Rack(same, group), e1, "sweep.mcap", ALPHA)
    b = _against_given(_Rack(worse, group), e1, "sweep.mcap", ALPHA)
    assert not a["beats_given"] and a["rmse_given"] < 50.0
    assert b["beats_given"] and b["p_given"] < 1e-3


class _PairRack(_Rack):
    """Held-out errors of effect lists where inertia dominates: the drift's own gain shows only once
    the inertia term is in (60 -> 40 N with it; 200 -> 195 N without it)."""

    def __init__(self):
        rng = np.random.default_rng(5)
        self.logs = [1]
        self.noise = _ar1(rng, 2 * N, TAU, 1.0)
        super().__init__(200.0 * self.noise, np.repeat([0, 1], N))
        self.names = {1: "sweep.mcap"}
        self.group = np.ones(2 * N, int)

    def __call__(self, effects: list[str]) -> np.ndarray:
        rms = {(): 200.0, ("drift",): 195.0, ("inertia",): 60.0, ("drift", "inertia"): 40.0}
        return rms[tuple(sorted(effects))] * self.noise


def test_each_named_effect_is_scored_with_the_others_in():
    """Two named effects: each one's figure is what it adds to the model with the other (drop one),
    not to the model of the step that named it, where the other's error hides it."""
    from identification.rack_gain import rack_figures

    rows = [{"name": "drift", "error_reduction": 0.2}, {"name": "inertia", "error_reduction": 0.1}]
    rack_figures(_PairRack(), rows, [], ["drift", "inertia"], ALPHA)
    drift, inertia = rows[0]["rack_force"], rows[1]["rack_force"]
    assert (drift["rmse_base"], drift["rmse"]) == pytest.approx((60.0, 40.0), rel=0.05)
    assert (inertia["rmse_base"], inertia["rmse"]) == pytest.approx((195.0, 40.0), rel=0.05)
    assert drift["passes_test"] and drift["beats_given"]
