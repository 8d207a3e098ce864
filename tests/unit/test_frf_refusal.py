"""`fit frf` refuses a record it cannot fit J_1m from (identification/frf.py, "Refusals"): too few
coherent bins, or a J_1m whose 95 % interval is wider than +-J_CI_REL_MAX; on synthetic records of
linear plants (a too-short sweep on the simulated rig: tests/sim/test_frf_short_sweep.py)."""

from __future__ import annotations

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from estimator.params import Mechanics
from identification.frf import J_CI_REL_MAX, MIN_BINS, analyse

MECH = Mechanics()


@pytest.fixture(scope="module")
def linear_1mass():
    """Linear 1-mass plant (eq. 1d with viscous friction) on a spring-damper load, 0.1-8 Hz chirp."""
    from scipy.signal import chirp

    fs, J, b, k_lm, d_lm, i = 1000.0, MECH.J_1m, 2e-3, 1e5, 6000.0, MECH.i_APA
    t = np.arange(0, 20, 1 / fs)
    T_em = chirp(t, 0.1, t[-1], 8.0)
    x = np.zeros(2)
    out = np.zeros((t.size, 3))
    h = 1e-4
    for n in range(t.size):
        for _ in range(10):
            Fr = (k_lm * x[0] + d_lm * x[1]) / i
            x[1] += (T_em[n] - Fr / i - b * x[1]) / J * h
            x[0] += x[1] * h
        out[n] = x[0], x[1], (k_lm * x[0] + d_lm * x[1]) / i
    rng = np.random.default_rng(3)
    return {"t": t, "T_em": T_em + rng.normal(0, 0.003, t.size), "T_sen": rng.normal(0, 0.01, t.size),
            "omega_rot": out[:, 1] + rng.normal(0, 0.1, t.size), "F_r": out[:, 2], "x_r": out[:, 0] / i,
            "phi_rot": out[:, 0]}


def test_linear_plant_is_accepted_and_tight(linear_1mass):
    res = analyse(linear_1mass, MECH)
    assert res.J_1m == pytest.approx(MECH.J_1m, rel=0.05)
    half = (res.ci95_J[1] - res.ci95_J[0]) / 2
    assert half < J_CI_REL_MAX * res.J_1m
    assert res.used.sum() >= MIN_BINS


def test_too_few_bins_refused(linear_1mass):
    # 2.0-3.2 Hz holds 6 coherent bins (0.2 Hz resolution): fewer than MIN_BINS
    with pytest.raises(EpsrigError, match=rf"only [4-7] frequency bins with coherence .*need >= {MIN_BINS}.*T_sweep"):
        analyse(linear_1mass, MECH, f_band=(2.0, 3.2))


def test_wide_interval_refused(linear_1mass):
    res = analyse(linear_1mass, MECH)
    rel = (res.ci95_J[1] - res.ci95_J[0]) / 2 / res.J_1m
    with pytest.raises(EpsrigError, match=r"J_1m not determined: .* from \d+ of \d+ coherent bins.*longer sweep"):
        analyse(linear_1mass, MECH, ci_rel_max=0.5 * rel)
    assert analyse(linear_1mass, MECH, ci_rel_max=2.0 * rel).J_1m == pytest.approx(res.J_1m)


def test_frf_interval_widens_when_the_inertia_depends_on_frequency():
    """A second inertia on a spring (resonance above the band) makes the apparent J_1m rise with
    frequency: the band estimates part and the total interval holds that, the noise one does not."""
    from scipy.signal import chirp

    from estimator.params import EpsParams
    from identification.frf import analyse

    mech = EpsParams().mechanics
    fs, i = 1000.0, mech.i_APA
    t = np.arange(0, 40, 1 / fs)
    T_em = 1.0 * chirp(t, 0.1, t[-1], 8.0)
    J, J2, c2, b, k_lm, d_lm = mech.J_1m, 0.3 * mech.J_1m, 0.3 * mech.J_1m * (2 * np.pi * 12.0) ** 2, 2e-3, 1e5, 6000.0
    x = np.zeros(4)  # phi, omega, phi2, omega2
    phi, om, F = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    h = 1 / fs / 10
    for n in range(t.size):
        for _ in range(10):
            Fr = k_lm * x[0] / i + d_lm * x[1] / i
            Tc = c2 * (x[2] - x[0])
            x[1] += (T_em[n] - Fr / i - b * x[1] + Tc) / J * h
            x[3] += -Tc / J2 * h
            x[0] += x[1] * h
            x[2] += x[3] * h
        phi[n], om[n], F[n] = x[0], x[1], k_lm * x[0] / i + d_lm * x[1] / i
    rng = np.random.default_rng(3)
    sig = {"t": t, "T_em": T_em + rng.normal(0, 0.003, t.size), "T_sen": rng.normal(0, 0.01, t.size),
           "omega_rot": om + rng.normal(0, 0.1, t.size), "F_r": F + rng.normal(0, 2.0, t.size),
           "x_r": phi / i, "phi_rot": phi}
    res = analyse(sig, mech, ci_rel_max=1.0)
    lo, hi = res.J_bands
    assert hi > lo * 1.05  # the apparent inertia rises toward the resonance
    noise = (res.ci95_J[1] - res.ci95_J[0]) / 2
    total = (res.ci95_J_total[1] - res.ci95_J_total[0]) / 2
    assert res.hJ_model > noise and total >= res.hJ_model
