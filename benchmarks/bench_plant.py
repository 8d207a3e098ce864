"""plant: the compiled simulated plant alone (rig/sim/plant.py), simulated seconds per wall second.

Workload: the paper's friction-validation manoeuvre — a linear-motor sine sweep (750 N, 0.1..4 Hz) on
the tie rod, the EPS motor as a spring-damper around the centre (open loop here: a torque sweep of the
same shape), the steering robot's velocity loop engaged, friction (LuGre + eq. 3 map) and sensors on,
1 ms ticks with 10 kHz sub-steps. Best of several repeats (the machine is shared and noisy); the
compile is done before timing (numba cache).

Entries:
* ``plant_realtime_factor``: `simulate()` over the whole input (one compiled loop, sensors, seeded
  noise and the output arrays included). peer: the issue-3 target of 1000x realtime; ratio =
  value / 1000 (>= 1 meets the target). Extra keys: ``cpu_realtime_factor`` (simulated s per CPU s of
  this process, less sensitive to other load on the shared machine) and ``loadavg`` (1 min load
  average when measured: the figure is wall-clock and drops when the 2 cores are shared).
* ``plant_physics_realtime_factor``: the physics kernel alone (sub-steps of all ticks, no sensors, no
  noise, no output arrays); same peer.
* ``plant_vs_interpreted``: the same kernel run by the Python interpreter (numba ``py_func``, the
  plain-Python peer, measured in this run on a shorter stretch); ratio = compiled / interpreted.
* ``plant_mismatch_realtime_factor``: `simulate()` as above with every structural mismatch variant on
  (``[sim.mismatch] preset = "all"``: 2-mass chain, resolver speed, ECU low-pass, ...); peer: the
  matched plant measured in the same run; ratio = mismatch / matched.
* ``plant_step_realtime_factor``: `Plant.step()` + `measure()` called once per tick from a Python
  loop, as the simulated rig's world does; peer: the compiled offline run above; ratio = step / offline (the cost
  of the per-tick Python call).
"""

from __future__ import annotations

import os
import time

import numpy as np
from numba import njit

from rig.sim.plant import _advance

TARGET = 1000.0


def _inputs(T: float):
    from rig.sim.config import SimConfig

    cfg = SimConfig()
    n = int(round(T / 1e-3))
    t = np.arange(n) * 1e-3
    f = 0.1 + (4.0 - 0.1) * t / T
    phase = 2 * np.pi * np.cumsum(f) * 1e-3
    F_lm = 750.0 * np.sin(phase)
    T_em = -F_lm / cfg.plant.i_APA + 0.05 * np.sin(2 * np.pi * 0.3 * t)
    w_sw = 0.2 * np.sin(2 * np.pi * 0.2 * t)
    return cfg, T_em, F_lm, np.ones(n), w_sw


def _best(fn, repeats: int, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


@njit(cache=True)
def _physics_only(s, dbuf, p, n_sub, h, T_em, F_lm, w_sw):
    for i in range(T_em.shape[0]):
        _advance(s, dbuf, p, n_sub, h, T_em[i], F_lm[i], 1, w_sw[i])


def run(quick: bool = False) -> dict:
    from rig.sim import plant as P

    T = 5.0 if quick else 30.0
    cfg, T_em, F_lm, mode, w_sw = _inputs(T)
    P.simulate(cfg, T_em[:100], F_lm[:100], mode[:100], w_sw[:100])  # compile / load the cache
    reps = 2 if quick else 4
    wall = _best(lambda: P.simulate(cfg, T_em, F_lm, mode, w_sw, seed=1), reps)
    rtf = T / wall
    cpu = _best(lambda: P.simulate(cfg, T_em, F_lm, mode, w_sw, seed=1), reps, time.process_time)
    load = os.getloadavg()[0]

    def physics():
        pl = P.Plant(cfg, seed=1)
        _physics_only(pl._s, pl._dbuf, pl._p, pl.n_sub, pl.h, T_em, F_lm, w_sw)

    physics()
    rtf_phys = T / _best(physics, reps)

    cfg_mm = cfg.model_copy(update={"mismatch": type(cfg.mismatch)(preset="all")})
    P.simulate(cfg_mm, T_em[:100], F_lm[:100], mode[:100], w_sw[:100])
    rtf_mm = T / _best(lambda: P.simulate(cfg_mm, T_em, F_lm, mode, w_sw, seed=1), reps)

    # interpreted peer: the same sub-step kernel run by CPython (its helper kernels stay compiled)
    p = P.Plant(cfg, seed=1)
    n_int = 20 if quick else 50  # ticks
    P._advance.py_func(p._s, p._dbuf, p._p, p.n_sub, p.h, 0.0, 0.0, 1, 0.0)  # helper kernels compiled
    t0 = time.perf_counter()
    for i in range(n_int):
        P._advance.py_func(p._s, p._dbuf, p._p, p.n_sub, p.h, T_em[i], F_lm[i], 1, w_sw[i])
    rtf_int = n_int * 1e-3 / (time.perf_counter() - t0)

    # per-tick Python stepping (the world's way)
    n_step = int(round((2.0 if quick else 10.0) / 1e-3))

    def stepping():
        pl = P.Plant(cfg, seed=1)
        for i in range(n_step):
            pl.step(1e-3, T_em[i], F_lm[i], 1, w_sw[i])
            pl.measure()

    wall_step = _best(stepping, 2 if quick else 3)
    rtf_step = n_step * 1e-3 / wall_step
    return {
        "plant_realtime_factor": {
            "value": rtf, "unit": "x realtime", "peer": f"target {TARGET:g}x realtime",
            "ratio": rtf / TARGET, "simulated_s": T, "substep_hz": cfg.plant.substep_hz,
            "cpu_realtime_factor": T / cpu, "loadavg": load},
        "plant_physics_realtime_factor": {
            "value": rtf_phys, "unit": "x realtime", "peer": f"target {TARGET:g}x realtime",
            "ratio": rtf_phys / TARGET},
        "plant_mismatch_realtime_factor": {
            "value": rtf_mm, "unit": "x realtime", "peer": f"matched plant: {rtf:.4g}x", "ratio": rtf_mm / rtf},
        "plant_vs_interpreted": {
            "value": rtf, "unit": "x realtime", "peer": f"same kernel interpreted (py_func): {rtf_int:.3g}x",
            "ratio": rtf / rtf_int},
        "plant_step_realtime_factor": {
            "value": rtf_step, "unit": "x realtime", "peer": f"compiled offline simulate: {rtf:.4g}x",
            "ratio": rtf_step / rtf, "us_per_tick": 1e3 / rtf_step},
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
