"""estimator: the rack-force estimator kernel, offline over a 1-hour 1 kHz log and online per
step() call.

Entries:
* ``estimator_offline``: samples/s of `estimate_log_arrays` over 1 h at 1 kHz (3.6 M samples; quick:
  10 min). Peer: the same algorithm as a plain-Python loop - the very same kernel source
  (`estimator.core._run` / `_step` and the friction kernels) executed by CPython with numba switched
  off (NUMBA_DISABLE_JIT=1, in a subprocess). The plain loop is measured on a 20 000-sample slice and
  its per-sample cost extrapolated to the hour (it would take minutes). ratio = ours / peer.
  Both sides are timed in CPU time of their process (time.process_time; the code is single-threaded)
  because the shared 2-core machine makes wall time swing with other jobs.
* ``estimator_step_us``: median cost (us) of one online `Estimator.step()` call from Python (compiled
  kernel, Python call overhead included); peer: the same call with numba off (plain Python), ratio =
  peer / ours. Target <= 20 us (the engine tick is 1000 us).
* ``estimator_offline_4q``: samples/s of the same offline run with a 4-quadrant friction map (signed
  load axis, 5 x 7 grid, eq. 3 per quadrant outside it); peer: ``estimator_offline`` (eq. 3 only),
  ratio = ours / peer (the cost of the map lookup; 1 = free).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

SLICE = 20_000


def make_signals(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Rig-like signals: a swept rack motion with sensor noise (exercises every FC branch)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    f = 0.2 + 3.8 * (0.5 - 0.5 * np.cos(2 * np.pi * t / 60.0))
    ph = np.cumsum(2 * np.pi * f * 1e-3)
    phi = 20.0 * np.sin(ph)
    omega = np.gradient(phi, 1e-3)
    return {"t": t, "T_sen": 0.3 * np.sin(0.7 * t) + 0.01 * rng.standard_normal(n),
            "T_em": 0.3 * np.sin(ph + 0.3) + 0.003 * rng.standard_normal(n),
            "omega_rot": omega + 0.1 * rng.standard_normal(n),
            "phi_rot": phi + 2.5e-4 * rng.standard_normal(n)}


_PEER = r"""
import json, sys, time
import numpy as np
from benchmarks.bench_estimator import SLICE, make_signals
from estimator import Estimator, estimate_log_arrays
from estimator.params import EpsParams
p = EpsParams()
s = make_signals(SLICE)
t0 = time.process_time()
estimate_log_arrays(p, s)
per_sample = (time.process_time() - t0) / SLICE
est = Estimator(p)
ts = []
for k in range(2000):
    a = time.perf_counter_ns()
    est.step(s["T_sen"][k], s["T_em"][k], s["omega_rot"][k], s["phi_rot"][k])
    ts.append(time.perf_counter_ns() - a)
print(json.dumps({"per_sample": per_sample, "step_us": float(np.median(ts)) / 1e3}))
"""


def map_params_4q():
    """EpsParams with a 4Q map: eq. (3) of the defaults with the load term doubled for F_r < 0."""
    from estimator.params import EpsParams

    p = EpsParams()
    fr = p.friction
    om = [2.0, 5.0, 10.0, 20.0, 40.0]
    F = [-3000.0, -1500.0, -750.0, 0.0, 750.0, 1500.0, 3000.0]
    tab = {d: [[getattr(fr, f"k0_{d}") + getattr(fr, f"kw_{d}") * w + getattr(fr, f"kr_{d}") * abs(f) * (2 if f < 0 else 1)
                for f in F] for w in om] for d in ("pos", "neg")}
    quads = {q: {"k0": getattr(fr, f"k0_{d}"), "kw": getattr(fr, f"kw_{d}"), "kr": s * getattr(fr, f"kr_{d}")}
             for q, d, s in (("q1", "pos", 1), ("q2", "neg", 1), ("q3", "neg", 2), ("q4", "pos", 2))}
    return EpsParams.model_validate({"friction_map": {"omega": om, "F": F, "T_pos": tab["pos"],
                                                      "T_neg": tab["neg"], "quadrants": quads}})


def _peer() -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", _PEER], env=env, cwd=root, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(quick: bool = False) -> dict:
    from estimator import Estimator, estimate_log_arrays
    from estimator.params import EpsParams

    p = EpsParams()
    n = 600_000 if quick else 3_600_000
    sig = make_signals(n)
    estimate_log_arrays(p, make_signals(2000))            # compile / load the numba cache
    best = float("inf")
    for _ in range(1 if quick else 2):
        t0 = time.process_time()
        estimate_log_arrays(p, sig)
        best = min(best, time.process_time() - t0)
    ours = n / best
    p4 = map_params_4q()
    estimate_log_arrays(p4, make_signals(2000))
    best4 = float("inf")
    for _ in range(1 if quick else 2):
        t0 = time.process_time()
        estimate_log_arrays(p4, sig)
        best4 = min(best4, time.process_time() - t0)

    est = Estimator(p)
    m = 20_000
    s = make_signals(m, seed=1)
    Ts, Te, w, ph = (s[k].tolist() for k in ("T_sen", "T_em", "omega_rot", "phi_rot"))
    for k in range(1000):
        est.step(Ts[k], Te[k], w[k], ph[k])
    times = np.empty(m)
    clock = time.perf_counter_ns
    step = est.step
    for k in range(m):
        a = clock()
        step(Ts[k], Te[k], w[k], ph[k])
        times[k] = clock() - a
    step_us = float(np.median(times)) / 1e3

    peer = _peer()
    peer_rate = 1.0 / peer["per_sample"]
    return {
        "estimator_offline": {"value": ours, "unit": "samples/s", "peer": "plain-Python loop (same kernel, "
                              f"numba off; {SLICE} samples, extrapolated)", "ratio": ours / peer_rate,
                              "samples": n, "cpu_seconds": best, "peer_value": peer_rate,
                              "peer_hour_s_extrapolated": 3.6e6 / peer_rate},
        "estimator_offline_4q": {"value": n / best4, "unit": "samples/s", "peer": "estimator_offline (eq. 3, no map)",
                                 "ratio": (n / best4) / ours, "samples": n, "cpu_seconds": best4},
        "estimator_step_us": {"value": step_us, "unit": "us", "peer": "plain-Python step() (numba off)",
                              "ratio": peer["step_us"] / step_us, "peer_value": peer["step_us"],
                              "target": 20.0},
    }


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
