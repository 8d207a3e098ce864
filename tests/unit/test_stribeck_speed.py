"""The Stribeck level's speed is the sliding speed's magnitude, low-passed: a fast oscillation slides
at speed, so the raised level stays off there, in the estimator (causal) as in the fit (zero phase)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.effects import derive
from estimator.effects.builtin import STRIBECK
from estimator.effects.derived import TAU_SLOW
from estimator.params import EpsParams

FS = 1000.0


def _oscillation(f_hz: float, amp: float, seconds: float = 2.0) -> dict:
    t = np.arange(int(seconds * FS)) / FS
    w = amp * np.sin(2 * math.pi * f_hz * t)
    phi = np.cumsum(w) / FS
    zero = np.zeros_like(t)
    return {"t": t, "omega_rot": w, "phi_rot": phi, "T_sen": zero, "T_em": zero, "F_r": zero}


@pytest.mark.parametrize("causal", [True, False])
def test_a_fast_oscillation_is_not_slow_sliding(causal):
    """20 Hz at 10 rad/s amplitude: |omega| averages 6.4 rad/s and its 40 Hz ripple passes the 10 Hz
    low-pass at a quarter, so the Stribeck speed stays above 4 rad/s after the filter's start-up
    (the signed speed low-passed would swing through zero, 63 degrees late); the term's column
    with omega_s = 2 rad/s stays below exp(-4) of its standstill value."""
    sig = derive(_oscillation(20.0, 10.0), EpsParams().mechanics, causal=causal)
    settled = slice(200, -200)
    assert sig["abs_omega_slow"][settled].min() > 4.0
    cols = STRIBECK.columns_of(sig, {"omega_s": 2.0})
    assert np.abs(cols["dTs_pos"][settled] + cols["dTs_neg"][settled]).max() < math.exp(-4.0)


def test_slow_sliding_raises_the_level():
    """0.3 Hz at 1 rad/s amplitude: the Stribeck speed follows |omega| within a first-order low-pass's
    tracking error of a ramp, TAU_SLOW times the slope 2 pi f A (0.03 rad/s; 10 % for the reversal's
    cusp), so the level is raised near the slow reversals as the physics asks."""
    f, amp = 0.3, 1.0
    sig = derive(_oscillation(f, amp, seconds=7.0), EpsParams().mechanics, causal=True)
    w = np.abs(sig["omega_rot"])
    settled = slice(1000, None)
    lag = TAU_SLOW * 2 * math.pi * f * amp
    assert np.max(np.abs(sig["abs_omega_slow"][settled] - w[settled])) < 1.1 * lag
