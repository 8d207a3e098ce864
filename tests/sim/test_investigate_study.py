"""The loop without a hidden effect (benchmarks.bench_investigate_study) on one seed: the standard
pair of the mismatch world, the decision of `epsrig diagnose`, every suggested experiment, the
decision on all logs; nothing may be named. The 20-seed figure (>= 19 of 20) is the benchmark's."""

from __future__ import annotations

import pytest

from benchmarks.bench_investigate_study import WORLD, loop_case
from benchmarks.study_worlds import cases
from epsrig.config import config_path
from estimator.params import load_params


@pytest.mark.slow
@pytest.mark.timeout(900)  # five simulated runs and four diagnoses: a guard, not a speed target
def test_no_hidden_effect_stays_none_after_the_suggested_experiments(tmp_path_factory):
    seed = 0
    root = tmp_path_factory.getbasetemp() / "investigate_study"
    root.mkdir(exist_ok=True)
    P = load_params(config_path("eps.toml"))
    r = loop_case(WORLD, cases()[WORLD], seed, root, P)
    # the loop did run experiments (the pair leaves Stribeck and backlash unexcited)
    assert {"low-speed-grid", "centre-reversal"} <= set(r["experiments"]), r["experiments"]
    assert r["named"] == [], (r["named"], r["best"])
