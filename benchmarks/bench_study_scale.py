"""A study scaled out: the diagnosis study's `variant:all` world over 20 seeds (`--quick`: 4), one
after the other in this process against Dask tasks on a local cluster of 2 workers
(`epsrig.scale`), each in a fresh log folder (so both make their logs: the simulated runs are most
of the work). The peer is the serial run in the same benchmark; the ratio is Dask's wall time over
the serial one (acceptance: <= 0.6 on 2 cores) and `same_figures` says whether both runs decided
the same with the same figures. The load average before each run is kept, since other processes
on the machine take cores from the workers."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.bench_diagnose_study import study, without_times

WORLD = "variant:all"


def _timed(seeds: int, workers: int) -> tuple[dict, float, float]:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="epsrig-scale-") as root, contextlib.redirect_stdout(sys.stderr):
        t0 = time.perf_counter()
        res = study(Path(root), seeds, WORLD, workers=workers)
        wall = time.perf_counter() - t0
    return without_times(res), wall, load


def run(quick: bool = False) -> dict:
    seeds = 4 if quick else 20
    serial, t_serial, load_serial = _timed(seeds, 1)
    dask, t_dask, load_dask = _timed(seeds, 2)
    return {f"study_scale.{WORLD}_{seeds}_seeds": {
        "value": round(t_dask, 1), "unit": "s on 2 Dask workers", "peer": f"serial {t_serial:.1f} s (<= 0.6x)",
        "ratio": t_dask / t_serial, "same_figures": serial == dask,
        "load_before": {"serial": load_serial, "dask": load_dask}}}


if __name__ == "__main__":  # python -m benchmarks.bench_study_scale [--quick]
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
