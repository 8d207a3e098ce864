"""The population of units (identification/population.py) on synthetic numbers: median, robust sigma
(1.4826 MAD), the robust z-score and the Iglewicz-Hoaglin flag at 3.5."""

from __future__ import annotations

import numpy as np
import pytest

from identification.population import MIN_UNITS, Z_FLAG, population, spread

NAMES = ("k0_pos", "k0_neg", "kw_pos", "kw_neg", "kr_pos", "kr_neg")
TYPICAL = np.array([0.056, 0.1258, 4.195e-4, 6.658e-5, 4.993e-5, 4.345e-5])


def units(n: int, seed: int = 0, rel: float = 0.02) -> np.ndarray:
    """n units scattered by `rel` (normal, relative) around the paper's Table 2 values."""
    return TYPICAL * (1 + rel * np.random.default_rng(seed).standard_normal((n, TYPICAL.size)))


def test_a_unit_with_k0_far_out_is_flagged_and_only_it():
    V = units(12)
    V[4, 0] = 0.056 * 1.4  # unit 5's k0_pos: 40 % above the others
    names = [f"u{i + 1:02d}" for i in range(12)]
    pop = population(names, V, NAMES)
    assert pop.formed and pop.flagged_units == {"u05": ["k0_pos"]}
    k0 = pop.params[0]
    assert k0.flagged == (4,) and k0.z[4] > 10
    assert k0.median == pytest.approx(np.median(V[:, 0]))
    # the outlier does not widen the spread: it stays the others' scatter
    assert k0.sigma == pytest.approx(1.4826 * np.median(np.abs(V[:, 0] - np.median(V[:, 0]))))
    assert k0.sigma < 0.05 * 0.056
    doc = pop.to_json()
    assert doc["params"]["k0_pos"]["flagged"] == ["u05"] and doc["flagged"] == {"u05": ["k0_pos"]}
    assert doc["n"] == 12 and "3.5" in doc["rule"] and len(doc["params"]["kw_neg"]["z"]) == 12


def test_z_score_is_the_modified_z_of_iglewicz_hoaglin():
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    s = spread("k", x)
    mad = np.median(np.abs(x - 3.0))  # 1.0
    assert s.median == 3.0 and s.sigma == pytest.approx(1.4826 * mad)
    assert s.z == pytest.approx(tuple(0.6745 * abs(v - 3.0) / mad for v in x), rel=1e-3)
    assert s.flagged == (4,)
    edge = spread("k", np.array([0.0, -1.0, 1.0, 1.4826 * Z_FLAG + 1e-9, -1.4826 * Z_FLAG]))
    assert edge.flagged == (3,)  # strictly above 3.5


def test_fewer_than_three_units_form_no_population():
    pop = population(["a", "b"], units(2), NAMES)
    assert not pop.formed and not pop.flagged_units
    assert "2 fitted log" in pop.note and str(MIN_UNITS) in pop.note
    assert pop.to_json() == {"units": ["a", "b"], "n": 2, "note": pop.note}
    assert population(["a", "b", "c"], units(3), NAMES).formed


def test_half_the_units_equal_falls_back_to_the_mean_deviation():
    x = np.array([1.0, 1.0, 1.0, 1.0, 1.1, 5.0])  # MAD 0
    s = spread("k", x)
    assert s.sigma == pytest.approx(1.2533 * np.mean(np.abs(x - 1.0)))
    assert s.flagged == (5,)
    same = spread("k", np.ones(5))
    assert same.sigma == 0.0 and same.flagged == () and set(same.z) == {0.0}


def test_a_spread_below_the_fits_resolution_flags_nothing():
    """Units of one truth differ by their fits' noise only: a few fits agreeing more closely than they
    resolve must not make the others outliers."""
    x = np.array([5.0, 5.001, 4.999, 5.0005, 4.9995, 5.0002, 4.9998, 5.2, 4.8, 5.3, 4.7, 5.1]) * 1e-5
    assert spread("kr_pos", x).flagged  # the bare MAD of the seven close fits is tiny
    se = np.full((12, 1), 0.15e-5)  # each fit resolves 1.5e-6
    pop = population([f"u{i}" for i in range(12)], x[:, None], ("kr_pos",), se)
    s = pop.params[0]
    assert s.resolution == pytest.approx(0.15e-5) and s.scale == s.resolution and not pop.flagged_units
    x[3] = 8e-5  # 20 fit se out: flagged all the same
    assert population([f"u{i}" for i in range(12)], x[:, None], ("kr_pos",), se).flagged_units == {"u3": ["kr_pos"]}
