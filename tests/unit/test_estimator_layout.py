"""The estimator kernel's vector layouts (estimator/layout.py): every name once, blocks laid end to
end from index 0, and each value where its name says: the config vector packed by name reads back
by name as the settings and matrices it came from, the state after a few samples holds each
quantity in its named slot (the same value the kernel reports as the output of that name), and
`Estimator.step` returns the outputs named F_r_hat and T_f_hat."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Estimator
from estimator.core import build_config
from estimator.effects.derived import DERIVED_NAMES, DERIVED_STATE_NAMES, Derived, DerivedState
from estimator.friction import friction_maps, friction_vector
from estimator.layout import (
    CFG_LAYOUT,
    CFG_LEN,
    N_LAST,
    OUT_NAMES,
    ST_LEN,
    STATE_LAYOUT,
    Cfg,
    Out,
    State,
    layout,
    pack,
)
from estimator.params import EpsParams


@pytest.mark.parametrize("blocks, enum, length", [(CFG_LAYOUT, Cfg, CFG_LEN), (STATE_LAYOUT, State, ST_LEN)])
def test_blocks_are_unique_and_laid_end_to_end(blocks, enum, length):
    names = [b for b, _n in blocks]
    assert len(set(names)) == len(names)
    assert [m.name for m in enum] == names
    at = 0
    for name, n in blocks:
        assert enum[name] == at, name
        at += n
    assert at == length


@pytest.mark.parametrize("names, enum", [(OUT_NAMES, Out), (DERIVED_NAMES, Derived),
                                         (DERIVED_STATE_NAMES, DerivedState)])
def test_name_tuples_are_unique_and_index_from_zero(names, enum):
    assert len(set(names)) == len(names)
    assert [enum[n] for n in names] == list(range(len(names)))


def test_a_packed_vector_reads_back_by_name_and_refuses_a_wrong_block():
    Lay, n = layout("Lay", (("a", 1), ("b", 3), ("c", 2)))
    v = pack((("a", 1), ("b", 3), ("c", 2)), {"c": [5.0, 6.0], "a": 1.0, "b": [2.0, 3.0, 4.0]})
    assert n == 6 and v[Lay.a] == 1.0 and list(v[Lay.b:Lay.b + 3]) == [2.0, 3.0, 4.0] and list(v[Lay.c:]) == [5, 6]
    with pytest.raises(ValueError, match="b: 2 values for 3"):
        pack((("a", 1), ("b", 3)), {"a": 1.0, "b": [2.0, 3.0]})
    with pytest.raises(ValueError, match="'c'"):
        pack((("a", 1),), {"a": 1.0, "c": 2.0})


def test_the_config_vector_reads_back_by_name():
    p = EpsParams()
    s, me = p.estimator, p.mechanics
    cfg, design = build_config(p, fs=2000.0, fc=False)
    assert cfg[Cfg.dt] == 1 / 2000.0 and cfg[Cfg.fc] == 0.0
    for name, want in (("i_APA", me.i_APA), ("i_pi", me.i_pi), ("J_1m", me.J_1m), ("T_em_gain", me.T_em_gain),
                       ("dead_zone", s.dead_zone), ("SP_A", s.SP_A), ("SP_B", s.SP_B), ("creep_play", s.creep_play),
                       ("delay_torque", s.delay_torque * 2000.0), ("delay_speed", s.delay_speed * 2000.0),
                       ("standstill_dwell", s.standstill_dwell * 2000.0), ("tau", s.adaptation.tau),
                       ("omega_min", s.adaptation.omega_min), ("omega_max", s.adaptation.omega_max),
                       ("T_sen_max", s.adaptation.T_sen_max), ("x_r_max", s.adaptation.x_r_max),
                       ("k0_min", s.adaptation.k0_min), ("k0_max", s.adaptation.k0_max)):
        assert cfg[Cfg[name]] == pytest.approx(want, rel=1e-15), name
    assert cfg[Cfg.a_acc] == pytest.approx(1 - math.exp(-2 * math.pi * s.accel_cutoff / 2000.0), rel=1e-15)
    for name, m in (("A_d", design.Ad), ("B_d", design.Bd), ("K", design.K)):
        np.testing.assert_array_equal(cfg[Cfg[name]:Cfg[name] + m.size], m.ravel(), err_msg=name)
    fp = friction_vector(p, s.friction_source)
    np.testing.assert_array_equal(cfg[Cfg.fp:Cfg.fp + fp.size], fp)
    om_g, F_g, _Tp, _Tn = friction_maps(p, s.friction_source)
    assert cfg[Cfg.map] == om_g.size and cfg[Cfg.map + 1] == F_g.size
    assert cfg.size == CFG_LEN + 2 + om_g.size + F_g.size + 2 * om_g.size * F_g.size


def test_the_state_holds_each_quantity_in_its_named_slot():
    p = EpsParams()
    p.estimator.adaptation.enable = True
    est = Estimator(p, fs=1000.0)
    assert np.isnan(est.st[State.last:State.last + N_LAST]).all() and est.st.size == ST_LEN
    k = np.arange(50)
    for T_sen, T_em, w in zip(0.3 * np.sin(k / 7), 0.5 + 0.01 * k, 2.0 + np.cos(k / 5), strict=True):
        F_hat, T_hat = est.step(T_sen, T_em, w, 0.01 * w, T_extra=0.002)
        assert (F_hat, T_hat) == (est.output("F_r_hat"), est.output("T_f_hat"))
    st, out = est.st, est.last
    np.testing.assert_array_equal(st[State.last:State.last + N_LAST], [T_sen, T_em, w, 0.01 * w, np.nan, 0.002])
    assert st[State.init] == 1.0 and st[State.k] == 50
    for state, name in (("phi", "phi_hat"), ("omega", "omega_hat"), ("d", "F_r_raw"), ("dd", "F_r_rate"),
                        ("z", "z"), ("u", "u"), ("acc", "domega_rot"), ("fout", "F_r_hat"),
                        ("k0_pos", "k0_pos"), ("k0_neg", "k0_neg")):
        assert st[State[state]] == out[Out[name]], (state, name)
    assert est.k0 == (out[Out.k0_pos], out[Out.k0_neg])
