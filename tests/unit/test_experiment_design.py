"""What diagnose cannot tell and the experiment that can (identification.experiment_design): the
suggested `epsrig run` lines parse and pass the plan checks, collinearity and fold-score groups, and
the lash test on the gap phi_rot/i_APA - x_r. On the simulated standard pair:
tests/sim/test_experiment_advice.py."""

from __future__ import annotations

import math
import shlex

import numpy as np
import pytest

from epsrig.cli import main
from identification import experiment_design as X
from identification.effect_data import BLOCK, LogData


@pytest.mark.parametrize("quick", [False, True])
def test_every_suggested_command_parses_and_passes_the_plan_checks(quick, capsys):
    unexcited = [{"effect": e, "figure": "test"} for e in X.EXPERIMENTS]
    sugg = X.next_experiments(unexcited, [], rig="sim", quick=quick)
    procs = {s["procedure"] for s in sugg}
    assert {"low-speed-grid", "centre-reversal", "preload-id", "sine-sweep"} <= procs
    for s in sugg:
        argv = shlex.split(s["command"])
        assert argv[:3] == ["epsrig", "run", s["procedure"]]
        assert main(argv[1:] + ["--dry-run"]) == 0, s["command"]
    # one preload-id run does what every preload-id suggestion asks (merged parameters)
    pre = next(s for s in sugg if s["procedure"] == "preload-id")
    assert "torque_gain" in pre["separates"] and pre["params"]["order"] == "random"
    assert min(float(v) for v in pre["params"]["preloads"].strip("[]").split(",")) < 0


def test_merge_params_unites_lists_and_takes_the_longer_duration():
    m = X.merge_params({"preloads": "[0.0, 3000.0]", "t_measure": "0.4", "order": "given"},
                       {"preloads": "[-3000.0, 0.0]", "t_measure": "1.5", "order": "random"})
    assert m == {"preloads": "[-3000.0, 0.0, 3000.0]", "t_measure": "1.5", "order": "random"}


def test_a_named_late_speed_lowers_the_low_speed_grids_bandwidth():
    """A named `signal_delay` with omega_rot 4 ms late: the suggested low-speed grid keeps the
    default loop's phase lag, 40 Hz * 4.5 / 8.5 ms = 21 Hz (the procedure test runs it on the rig).
    Not named, or another signal late: the default stays."""
    unexcited = [{"effect": "stribeck", "figure": "no steady sliding below 1.5 rad/s"}]

    def delay(named, **d):
        return [{"name": "signal_delay", "named": named, "error_reduction": 0.5,
                 "params": {"d_T_em": 0.0, "d_T_sen": 0.0, "d_omega_rot": 0.0, **d}}]

    s = X.next_experiments(unexcited, [], rows=delay(True, d_omega_rot=0.004))[0]
    assert s["procedure"] == "low-speed-grid" and s["params"]["bandwidth"] == "21", s
    assert "--set bandwidth=21" in s["command"] and "omega_rot is late" in s["why"]
    for rows in (delay(False, d_omega_rot=0.004), delay(True, d_omega_rot=0.004, d_T_em=0.006),
                 delay(True, d_omega_rot=0.0005)):
        assert "bandwidth" not in X.next_experiments(unexcited, [], rows=rows)[0]["params"], rows


def test_max_cosine_is_the_angle_between_column_spaces():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(500), rng.standard_normal(500)
    b -= (a @ b) / (a @ a) * a                       # b orthogonal to a
    b *= np.linalg.norm(a) / np.linalg.norm(b)
    c = np.cos(np.pi / 6) * a + np.sin(np.pi / 6) * b
    assert X.max_cosine(a[:, None], c[:, None]) == pytest.approx(np.cos(np.pi / 6), abs=1e-12)
    # a plane containing c: cosine 1
    assert X.max_cosine(np.column_stack([a, b]), c[:, None]) == pytest.approx(1.0, abs=1e-12)


def test_a_kind_only_one_column_acts_in_separates_them():
    # a sensor offset in sliding is u+ - u- (a shift of k0+ against k0-); the zero-check rows (kind 1)
    # carry the offset and no eq. (3) term
    n, nz = 400, 50
    u = np.sign(np.sin(np.linspace(0.01, 20, n)))
    k0 = np.column_stack([np.r_[np.maximum(u, 0), np.zeros(nz)], np.r_[np.minimum(u, 0), np.zeros(nz)]])
    off = np.r_[np.ones(n), np.ones(nz)][:, None]
    kinds = np.r_[np.zeros(n, int), np.ones(nz, int)]
    assert X._kind_cosine(off[:n], k0[:n], kinds[:n]) == pytest.approx(1.0)   # sliding alone: collinear
    # pooled, the few zero-check rows only dilute it: cos = sqrt(n / (n + nz))
    assert X._kind_cosine(off, k0, np.zeros(n + nz, int)) == pytest.approx(math.sqrt(n / (n + nz)))
    assert X._kind_cosine(off, k0, kinds) == 0.0                      # by kind: told apart
    g = X.collinear_groups({"torque_offset": off[:n], "k0": k0[:n]}, kinds[:n])
    assert g and g[0]["effects"] == ["k0", "torque_offset"]
    assert not X.collinear_groups({"torque_offset": off, "k0": k0}, kinds)


def test_collinear_pairs_join_into_one_group():
    rng = np.random.default_rng(1)
    a = rng.standard_normal(300)
    cols = {"a": a[:, None], "b": (a + 0.05 * rng.standard_normal(300))[:, None],
            "c": (a + 0.1 * rng.standard_normal(300))[:, None], "d": rng.standard_normal((300, 1))}
    g = X.collinear_groups(cols, np.zeros(300, int))
    assert [x["effects"] for x in g] == [["a", "b", "c"]]


def _row(name, red, sse):
    return {"name": name, "error_reduction": red,
            "by_kind": {"sliding": {"error_reduction": red, "fold_sse": list(sse)}}}


def test_fold_scores_group_only_candidates_the_folds_do_not_rank():
    rng = np.random.default_rng(2)
    base = np.exp(rng.normal(0, 0.3, 10))
    same = base * np.exp(rng.normal(0, 0.05, 10))
    better = base * 0.5
    g = X.score_groups([_row("a", 0.3, base), _row("b", 0.29, same), _row("c", 0.01, base * 0.99)])
    assert len(g) == 1 and g[0]["effects"] == ["a", "b"]      # c removes too little to be grouped
    assert X.score_groups([_row("a", 0.3, better), _row("b", 0.2, base)]) == []


def _gap_log(lash: float, seed: int) -> LogData:
    """A centre-reversal-like log: slow force reversals +-300 N with the rack at rest,
    gap = g0 + C F + lash/2 sign(F) + noise."""
    rng = np.random.default_rng(seed)
    dt, n = 1e-3, 12000
    t = np.arange(n) * dt
    F = 300.0 * np.sin(2 * np.pi * t / 4.0)
    i_APA, C = 2400.0, 2.2e-7
    x = 1e-5 * rng.standard_normal(n)
    gap = 1e-4 + C * F + 0.5 * lash * np.sign(F) + 1e-6 * rng.standard_normal(n)
    sig = {"t": t, "dt": dt, "F_r": F, "x_r": x, "phi_rot": (gap + x) * i_APA, "omega_rot": np.zeros(n),
           "i_APA": i_APA}
    return LogData("gap", "centre-reversal", sig, np.zeros(n), np.ones(n, bool), np.zeros(n, bool),
                   np.zeros((0, BLOCK), int), np.zeros(0), np.zeros(0))


def _contact_log(lash: float, seed: int) -> LogData:
    """The gap of a rack whose physics is not the test's line: the contact closes over ~15 N (a
    tanh, not a sign), the tie-rod compliance stiffens with force, g0 drifts 5 um over the run
    (warming), and the position noise is coloured (AR(1), 0.2 s, 2 um): rows 0.2 s apart are not
    independent, so a test that counts them as such is too bold."""
    lg = _gap_log(0.0, seed)
    s = lg.sig
    rng = np.random.default_rng(1000 + seed)
    a = math.exp(-s["dt"] / 0.2)
    w = 2e-6 * math.sqrt(1 - a * a) * rng.standard_normal(len(s["t"]))
    ar = np.zeros_like(w)
    for i in range(1, len(w)):
        ar[i] = a * ar[i - 1] + w[i]
    F = s["F_r"]
    gap = (1e-4 + 5e-6 * s["t"] / s["t"][-1] + 2.2e-7 * F / (1 + np.abs(F) / 3000)
           + 0.5 * lash * np.tanh(F / 15.0) + ar)
    s["phi_rot"] = (gap + s["x_r"]) * s["i_APA"]
    return lg


def test_lash_test_recovers_the_jump_and_names_nothing_without_lash():
    # the stiffening compliance is odd in F like the jump: over |F| = 50-300 N it lends the jump
    # column ~3 um, well under the 20 um a lash must have to be named
    for seed in range(3):
        res = X.lash_test([_contact_log(3e-4, seed)])
        assert res["significant"] and abs(res["lash"] - 3e-4) < 8e-6, res
        none = X.lash_test([_contact_log(0.0, seed)])
        assert not none["significant"] and abs(none["lash"]) < 8e-6, none
    res = X.lash_test([_gap_log(3e-4, 0)])
    assert res["compliance"] == pytest.approx(2.2e-7, rel=0.02)
    # one force sign only: no test (the jump needs both contact lines)
    lg = _gap_log(3e-4, 2)
    lg.sig["F_r"] = np.abs(lg.sig["F_r"])
    assert X.lash_test([lg]) is None
