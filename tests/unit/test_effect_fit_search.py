"""The grid search inside a cross-validation fold: it scores each trial on the fold's training rows
only, and the per-atom cross-products it uses give the same normal equations as the design matrix."""

from __future__ import annotations

import numpy as np
from test_compare_arrays import synth

from estimator.effects import library
from estimator.params import EpsParams
from identification import diagnose_stats as st
from identification.diagnose import profile_sets
from identification.effect_data import prepare
from identification.effect_fit import Problem
from identification.gram import AtomGrams

P = EpsParams()


def _ripple_problem():
    sig = synth(seed=4, T=30.0, extra=lambda w, F, phi: 0.01 * np.sin(6 * phi + 0.3))
    prob = Problem([prepare(sig, P, "ripple")], library())
    f, train = st.folds(prob.t, prob.log_id, prob.kind, 10, gap=0.5)
    return prob, f, train


def test_atom_products_equal_the_products_of_the_rows():
    rng = np.random.default_rng(0)
    n = 3000
    t = np.arange(n) * 1e-3
    log_id = (np.arange(n) >= 1800).astype(int)
    f, train = st.folds(t, log_id, np.zeros(n, int), 10, gap=0.02)
    X, Y = rng.standard_normal((n, 4)), rng.standard_normal((n, 2))
    one_by_one, at_once = AtomGrams(n), AtomGrams(n)
    tests = [f == j for j in range(10)]
    at_once.register([*train, *tests])  # the atoms cut once for all sets
    for g in (one_by_one, at_once):
        for rows in [*train, *tests, None]:
            idx = g.set_index(rows)
            m = slice(None) if rows is None else rows
            H = g.gram(idx, [("x", X), ("y", Y)])
            Z = np.column_stack([X[m], Y[m]])
            # float64 sums of a few thousand products in another order: relative 1e-12 is 1e4 eps
            np.testing.assert_allclose(H, Z.T @ Z, rtol=1e-12, atol=1e-12 * np.abs(Z.T @ Z).max())
            assert g.count(idx) == (n if rows is None else int(rows.sum()))


def test_a_trial_is_scored_on_the_training_rows_it_was_fitted_on():
    prob, f, train = _ripple_problem()
    rows = train[3]
    for order in (4.0, 6.0, 9.0):
        nl = {"rotor_angle_ripple": {"order": order}}
        sse, names, theta = prob.sse(["rotor_angle_ripple"], nl, rows)
        names_d, theta_d, A, off = prob.solve(["rotor_angle_ripple"], nl, rows)
        r = prob.y[rows] - off[rows] - A[rows] @ theta_d
        assert names == names_d
        # the same normal equations: the solutions agree to the conditioning of the scaled problem
        np.testing.assert_allclose(theta, theta_d, rtol=1e-7, atol=1e-12)
        assert abs(sse - float(r @ r)) <= 1e-9 * float(r @ r)
        # and not on every row: the held-out rows would add their own squared residual
        r_all = prob.y - off - A @ theta_d
        assert sse < float(r_all @ r_all) * (rows.sum() / len(rows) + 0.05)


def test_the_searched_order_does_not_depend_on_the_held_out_rows():
    prob, f, train = _ripple_problem()
    rows = train[7]
    before = prob.fit(["rotor_angle_ripple"], rows=rows, refine=False).effect_params["rotor_angle_ripple"]["order"]
    assert before == 6.0
    # on the held-out stretch the ripple turns over and grows: there, the order-6 model fitted on
    # the training rows doubles the error instead of removing it (residual 6 A where the other
    # orders leave 5 A). Scored on every row, that loss (11 A^2 on ~10 % of the rows) outweighs what
    # order 6 removes on the training rows (A^2 on ~85 %), and the search would pick another order.
    fresh, _, _ = _ripple_problem()
    phi = np.concatenate([lg.agg(lg.sig["phi_rot"]) for lg in fresh.logs])
    held = ~rows & (fresh.kind == 0)
    fresh.y[held] -= 6 * 0.01 * np.sin(6 * phi[held] + 0.3)
    after = fresh.fit(["rotor_angle_ripple"], rows=rows, refine=False).effect_params["rotor_angle_ripple"]["order"]
    assert after == before


def _ripple_gate(extra):
    prob = Problem([prepare(synth(seed=4, T=30.0, extra=extra), P, "log")], library())
    full = prob.fit(["rotor_angle_ripple"])
    r = prob.residual(full)
    ns = prob.n_slide
    _, tau = st.correlation_length(r[:ns], prob.t[:ns], prob.log_id[:ns])
    pr = profile_sets(prob, full, "rotor_angle_ripple", tau)
    return pr["order"], st.identifiability(full, prob.lib["rotor_angle_ripple"], tau, pr)


def test_a_ripple_order_is_located_only_where_there_is_a_ripple():
    # 10 mNm of cogging at order 6 against ~2 mNm of torque noise: the profile set is that order
    located, why = _ripple_gate(lambda w, F, phi: 0.01 * np.sin(6 * phi + 0.3))
    assert (located["lo"], located["hi"], located["spans"]) == (6.0, 6.0, False)
    assert why == []
    # no ripple: every order fits the noise about as well, the set reaches both ends of the grid
    # and the gate says the data do not locate the order
    flat, why = _ripple_gate(None)
    assert flat["spans"] and any("profile-likelihood set of order spans" in w for w in why)


def test_the_held_out_support_carries_the_effect_that_is_there_and_no_other():
    from identification.diagnose import diagnose

    ripple = synth(seed=5, T=40.0, extra=lambda w, F, phi: 0.01 * np.sin(6 * phi + 0.3))
    sup = diagnose([prepare(ripple, P, "ripple")], P, rack_force=False).support
    assert sup.inclusion["rotor_angle_ripple"] > 0.99
    # every other candidate removes less than the margin next to it: outside Occam's window
    assert max(v for k, v in sup.inclusion.items() if k != "rotor_angle_ripple") < 0.01, sup.inclusion
    assert len(sup.models) == 1 + 9 + 36 + 84   # every subset of up to three of the nine built-in effects
    none = diagnose([prepare(synth(seed=6, T=40.0), P, "plain")], P, rack_force=False).support
    assert max(none.inclusion.values()) < 0.01 and none.models[0].effects == ()
