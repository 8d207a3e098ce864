"""The pointer's ranking when two signals move together on one log (the rack force and the motor
torque that holds it in a preload-id run): the log where they part decides which the residual
follows, and a pair no log parts is reported as such."""

from __future__ import annotations

import math

import numpy as np

from identification.pointer import COLLINEAR, collinear_groups, rank


def _two_logs(rng, n=4000):
    """Log A: T_em a monotone function of F_r (held load). Log B: T_em partly independent of F_r."""
    F_a = np.repeat(np.linspace(-3000.0, 3000.0, 8), n // 8)
    T_a = F_a / 2400.0 * 0.9 + 0.02 * np.tanh(F_a / 1000.0)          # monotone in F_a
    t = np.linspace(0.0, 80.0, n)
    F_b = 2500.0 * np.sin(2 * np.pi * 0.3 * t)
    T_b = F_b / 2400.0 * 0.5 + 0.8 * np.sin(2 * np.pi * 1.7 * t + 1.0)  # driver's torque parts them
    return {"a": {"F_r": F_a, "T_em": T_a}, "b": {"F_r": F_b, "T_em": T_b}}


def _explained(sigs, rng):
    """Each log's held-out shares when the residual follows max(-F_r, 0), as `rank` computes them."""
    out = {}
    for lg, s in sigs.items():
        n = len(s["F_r"])
        z = 1e-4 * np.maximum(-s["F_r"], 0.0) + 0.02 * rng.standard_normal(n)
        sgn = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
        folds = np.minimum(np.arange(n) * 5 // n, 4)
        rows = rank(z, sgn, np.ones(n), s, folds)
        out[lg] = {r["signal"]: r["explained"] for r in rows}
    return out


def test_the_log_where_collinear_signals_part_orders_them():
    rng = np.random.default_rng(1)
    sigs = _two_logs(rng)
    ex = _explained(sigs, rng)
    assert ex["b"]["F_r"] > ex["b"]["T_em"] + 0.1, ex   # the parted log carries the evidence
    # on log a both explain the same (one set of bins); put T_em first, as a tie may fall
    pooled = [{"signal": "T_em", "explained": ex["a"]["F_r"] + 1e-3, "log": "a"},
              {"signal": "F_r", "explained": ex["a"]["F_r"], "log": "a"}]
    out = collinear_groups(pooled, sigs, ex)
    assert [r["signal"] for r in out] == ["F_r", "T_em"]
    assert out[0]["collinear_with"] == ["T_em"] and out[0]["parted_on"] == "b"


def test_signals_that_no_log_parts_keep_their_order_and_say_so():
    rng = np.random.default_rng(2)
    sigs = _two_logs(rng)
    sigs["b"]["T_em"] = sigs["b"]["F_r"] / 2400.0      # collinear on both logs now
    ex = _explained(sigs, rng)
    pooled = [{"signal": "T_em", "explained": 0.5, "log": "a"}, {"signal": "F_r", "explained": 0.49, "log": "a"}]
    out = collinear_groups(pooled, sigs, ex)
    assert [r["signal"] for r in out] == ["T_em", "F_r"] and out[0]["parted_on"] is None


def test_signals_that_do_not_move_together_are_not_grouped():
    # correlated, but below the grouping level: two signals that share much of their motion still
    # each get their own row (a level applied to the wrong side, or to |corr| of another pair, fails)
    rng = np.random.default_rng(3)
    x = rng.standard_normal(2000)
    y = 0.9 * x + math.sqrt(1 - 0.9 ** 2) * rng.standard_normal(2000)
    assert 0.85 < abs(np.corrcoef(x, y)[0, 1]) < COLLINEAR
    pooled = [{"signal": "x", "explained": 0.3, "log": "a"}, {"signal": "y", "explained": 0.2, "log": "a"}]
    out = collinear_groups(pooled, {"a": {"x": x, "y": y}}, {"a": {"x": 0.3, "y": 0.2}})
    assert [r["signal"] for r in out] == ["x", "y"] and "collinear_with" not in out[0]


def test_the_shifted_null_equals_the_held_out_share_of_each_shifted_residual():
    """All shifts in one sparse product (chunked to bound memory) give what the cell means of each
    shifted residual give one by one."""
    import identification.pointer as pt

    rng = np.random.default_rng(3)
    n, nc = 2000, 12
    cell = rng.integers(0, nc, n)
    folds = np.minimum(np.arange(n) * 10 // n, 9)
    z = np.cumsum(rng.standard_normal(n)) * 1e-3 + 0.01 * np.sin(cell)
    lags = pt._lags(n, 5, 37)
    one_by_one = [pt.explained_share(zs, pt.cell_cv(cell, nc, zs, folds)) for zs in (np.roll(z, int(L)) for L in lags)]
    chunk = pt.SHIFT_CHUNK
    try:
        pt.SHIFT_CHUNK = 10 * n  # 4 chunks of 10 shifts and one of 7
        got = pt._shifted_shares(cell, nc, pt._shifted(z, lags), folds)
    finally:
        pt.SHIFT_CHUNK = chunk
    np.testing.assert_allclose(got, one_by_one, rtol=1e-10, atol=1e-12)


def test_a_second_structure_is_claimed_beyond_the_first():
    """The residual follows F_r strongly and temp weakly (AR(1) noise, correlation time 10 rows): the
    first claim is F_r; with its binned mean taken out, temp is claimed beyond it, and no form of F_r
    (|F_r|, sign(F_r)) is claimed again."""
    from types import SimpleNamespace

    from identification.pointer import _beyond, _step

    rng = np.random.default_rng(4)
    n = 6000
    t = np.arange(n) * 0.008
    F = 2500.0 * np.sin(2 * np.pi * 0.11 * t + rng.uniform(0, 6)) * np.sin(2 * np.pi * 0.013 * t)
    temp = 30.0 + 20.0 * np.sin(2 * np.pi * 0.007 * t) + 2.0 * np.sin(2 * np.pi * 0.37 * t)
    a = np.exp(-0.1)
    noise = np.empty(n)
    noise[0] = 0.0
    w = rng.normal(0, 1e-3 * np.sqrt(1 - a * a), n)
    for i in range(1, n):
        noise[i] = a * noise[i - 1] + w[i]
    z = 4e-3 * np.tanh(F / 1000.0) + 1.5e-3 * np.sin((temp - 30.0) / 6.0) + noise
    sigs = {"F_r": F, "|F_r|": np.abs(F), "sign(F_r)": np.sign(F), "temp": temp, "t": t}
    d = {"z": z, "sgn": np.where(np.arange(n) % 2 == 0, 1.0, -1.0), "ok": np.ones(n, bool),
         "speed": np.ones(n), "phi": np.zeros(n), "folds": np.minimum(np.arange(n) * 10 // n, 9),
         "log_id": np.zeros(n, int), "sigs": sigs, "min_rows": 100}
    prob = SimpleNamespace(logs=[SimpleNamespace(name="sweep.mcap")])
    pooled, _, preds = _step(prob, d, z)
    top = next(r for r in pooled if r["p_value"] < 0.05)
    then = _beyond(prob, d, top, preds)
    assert top["signal"] == "F_r"
    assert then and then[0]["signal"] == "temp" and then[0]["p_value"] < 0.05, then
    assert not any(r["signal"] in ("F_r", "|F_r|", "sign(F_r)") for r in then)
