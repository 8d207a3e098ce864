"""`engine_tick_us`: the engine's cost per 1 kHz tick with the online estimator, MCAP logging and the
rerun live view (saved to .rrd) on, against the same run with all three off.

Both runs are the same sine sweep on the simulated rig in lockstep. The per-tick cost is measured by
the engine from `rig.read()` to just before `rig.advance()` (read, estimator, control law, safety,
send, logging incl. the raw CAN frames and serial chunks, live view); the simulated world's own step
is in `rig.advance()` and not counted. The live view's rerun work runs in its own process (see
procedures/live.py); what the tick pays is the row it packs and one pipe write per 0.1 s batch. The
log's encoding, chunks and file are its writer thread's (epsrig/log/background.py); on a lockstep
run that thread and the live-view process share the cores with the tick, so a busy machine (the
1 min load average before the rounds, ``loadavg``) shows in the "on" figure first. Targets:
<= 40 us, and at most 1.5 times the tick with all three off (``target``, ``target_ratio``).
"""

from __future__ import annotations

import os
import statistics
import tempfile
from pathlib import Path


def _run(tmp: Path, on: bool, T: float, tag: str) -> dict:
    from procedures.session import run_procedure

    res = run_procedure("sine-sweep", sets=[f"T_sweep={T}", "t_pre=0.5", "t_post=0.5", "t_fade=0.5"],
                        path=tmp / f"{tag}.mcap", live=None if on else False, spawn=False, progress=False,
                        estimator=on, write_log=on)
    if not res.completed:
        raise RuntimeError(f"bench_engine: run failed: {res.reason}")
    return res.stats


def run(quick: bool = False) -> dict:
    T = 3.0 if quick else 8.0
    rounds = 1 if quick else 3
    on_us, off_us = [], []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _run(tmp, False, 1.0, "warmup")  # numba caches, imports
        for i in range(rounds):  # interleaved, so machine load hits both alike; median of each
            off_us.append(_run(tmp, False, T, f"off{i}")["tick_cost_us_mean"])
            on_us.append(_run(tmp, True, T, f"on{i}")["tick_cost_us_mean"])
    v_on, v_off = statistics.median(on_us), statistics.median(off_us)
    return {
        "engine_tick_us": {"value": round(v_on, 2), "unit": "us",
                           "peer": f"estimator+logging+live off: {v_off:.2f} us", "ratio": round(v_on / v_off, 3),
                           "rounds_on": [round(x, 1) for x in on_us], "target": 40.0, "target_ratio": 1.5,
                           "loadavg": round(load, 2)},
        "engine_tick_us_off": {"value": round(v_off, 2), "unit": "us",
                               "peer": "same run with estimator+logging+live on", "ratio": round(v_off / v_on, 3),
                               "rounds_off": [round(x, 1) for x in off_us]},
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
