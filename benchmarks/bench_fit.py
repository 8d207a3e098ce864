"""`fit_friction_s`: wall time of the pooled friction fit (`epsrig fit friction`'s work: read the log,
find the measuring windows, eq. (3) weighted fit with CIs, 2Q map) on a default preload-id log
(5 preloads x 5 speeds x 2 reps, 163 s of 1 kHz signals).

Peer: reading the same signals from the log alone (`LogReader.signals`), measured in the same run:
the ratio says how much identification costs on top of the unavoidable I/O.

The log is a `preload-id` run of the full simulated rig (procedures.session.run_procedure) when the
stack is available; otherwise the simulated plant is driven with the same plan and written through
epsrig.log (same signals, events and length), noted in the result.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def _make_log(path: Path, quick: bool) -> str:
    sets = ['preloads=[0.0, 1500.0, 3000.0]', 'omega_rot=[5.0, 20.0]', "reps=1"] if quick else []
    try:
        from procedures.session import run_procedure

        res = run_procedure("preload-id", sets=sets, path=path, live=False, progress=False)
        if res.completed:
            return "full simulated rig"
    except Exception:  # noqa: BLE001 - fall back to the plant when the rig stack is not there
        pass
    import sys

    import numpy as np

    from epsrig.log import LogWriter
    from rig.sim.config import load_sim_config
    from rig.sim.plant import simulate

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim"))
    from test_ident_plant import DEFAULT_GRID, preload_profile

    grid = dict(preloads=(0.0, 1500.0, 3000.0), speeds=(5.0, 20.0), reps=1) if quick else DEFAULT_GRID
    T_dem, F_lm, w_sw, ev = preload_profile(**grid)
    _, me = simulate(load_sim_config(), T_dem, F_lm, 1, w_sw, seed=0)
    names = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw"]
    with LogWriter(path, metadata={"procedure": "preload-id", "seed": 0}) as w:
        w.add_signals("/signals", names)
        w.write_block("/signals", me["t"], np.column_stack([me[n] for n in names]))
        for e in ev:
            w.write_event(e["t"], e["kind"], e.get("detail", ""), **e["params"])
    return "plant-driven preload-id plan"


def run(quick: bool = False) -> dict:
    from epsrig.app import fit_friction_logs, load_params_file
    from epsrig.log import LogReader
    from identification.segments import OPTIONAL, REQUIRED

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "preload-id.mcap"
        source = _make_log(path, quick)
        params = load_params_file(None)
        fit_friction_logs([str(path)], params, quiet=True)  # warm-up (imports, numba caches)
        reps = 3 if quick else 5
        t_fit, t_read = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            ctx = fit_friction_logs([str(path)], params, quiet=True)
            t_fit.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            r = LogReader(path)
            r.signals(list(REQUIRED) + [s for s in OPTIONAL if s in r.signal_names()])
            t_read.append(time.perf_counter() - t0)
        fit_s, read_s = min(t_fit), min(t_read)
        return {"fit_friction_s": {"value": fit_s, "unit": "s", "peer": "log read only",
                                   "ratio": fit_s / read_s, "peer_value": read_s,
                                   "n_windows": ctx.doc["n_windows"], "log": source}}
