"""effects: what the params' effects cost the estimator, offline and per online tick.

Entries (every library effect active at its default parameters, the worst case a refit can write):
* ``effects_offline``: samples/s of `estimate_with_effects` (the derived signals, the effects' terms
  and two kernel passes, as `epsrig estimate` runs) over 10 min at 1 kHz (quick: 2 min); peer: the
  kernel alone (`estimate_log_arrays`, no effects) on the same signals; ratio = ours / peer (the
  share of the plain speed that is left; 1 = free).
* ``effects_step_us``: median cost (us) of one online `EffectEstimator.step_tick` (the effects'
  causal filters and terms in Python, then the compiled kernel) as `run` calls it each engine tick;
  peer: the same call with no effects; ratio = ours / peer (how many times dearer). The engine tick
  is 1000 us.
CPU time of this process (time.process_time) for the offline rows; the machine is shared.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from benchmarks.bench_estimator import make_signals


def _signals(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """`make_signals` plus what the effects use: rack position and force, steering angle, temperature."""
    from estimator.params import EpsParams

    s = make_signals(n, seed)
    mech = EpsParams().mechanics
    s["x_r"] = s["phi_rot"] / mech.i_APA
    s["F_r"] = 2000.0 * np.sin(0.5 * s["t"]) + 400.0 * s["T_em"]
    s["delta_sw"] = s["x_r"] * mech.i_pi
    s["omega_sw"] = np.gradient(s["delta_sw"], 1e-3)
    s["temp"] = 25.0 + 30.0 * np.exp(-s["t"] / 300.0)
    return s


def all_effects_params():
    from estimator.effects import BUILTIN
    from estimator.params import EpsParams

    return EpsParams.model_validate({"effects": [{"name": e.name} for e in BUILTIN]})


def _offline(params, sig, fn, reps: int) -> float:
    fn(params, {k: v[:2000] for k, v in sig.items()})  # compile / load the numba cache
    best = float("inf")
    for _ in range(reps):
        t0 = time.process_time()
        fn(params, sig)
        best = min(best, time.process_time() - t0)
    return len(sig["t"]) / best


def _step_us(params, m: int = 20_000) -> float:
    from estimator.effects import EffectEstimator
    from rig.command import Reading

    s = _signals(m, seed=1)
    names = ("t", "T_sen", "T_em", "omega_rot", "phi_rot", "temp", "F_r", "x_r", "delta_sw", "omega_sw")
    ticks = [Reading(*(float(s[k][i]) for k in names), age={}, override_active=True, ecu_fault_bits=0,
                     drive_state={}, estop=False, faults=[]) for i in range(m)]
    est = EffectEstimator(params)
    for rd in ticks[:1000]:
        est.step_tick(rd)
    times = np.empty(m - 1000)
    clock = time.perf_counter_ns
    for k, rd in enumerate(ticks[1000:]):
        a = clock()
        est.step_tick(rd)
        times[k] = clock() - a
    return float(np.median(times)) / 1e3


def run(quick: bool = False) -> dict:
    from estimator import estimate_log_arrays
    from estimator.effects import estimate_with_effects
    from estimator.params import EpsParams

    p0, p = EpsParams(), all_effects_params()
    sig = _signals(120_000 if quick else 600_000)
    reps = 1 if quick else 3
    plain = _offline(p0, sig, estimate_log_arrays, reps)
    ours = _offline(p, sig, estimate_with_effects, reps)
    step0, step = _step_us(p0), _step_us(p)
    names = ", ".join(e.name for e in p.effects)
    return {
        "effects_offline": {"value": ours, "unit": "samples/s", "peer": f"kernel alone, no effects: {plain:.3g}",
                            "ratio": ours / plain, "effects": names},
        "effects_step_us": {"value": step, "unit": "us", "peer": f"step_tick with no effects: {step0:.3g} us",
                            "ratio": step / step0, "tick_budget_us": 1000.0},
    }


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
