"""`sim_realtime_factor` and `realtime_lateness_p99_ms`.

* `sim_realtime_factor`: a 60 s sine sweep through the full stack (drivers, simulated devices and
  plant, estimator, safety, MCAP logging; live view off) on the virtual clock in lockstep: seconds of
  rig time per second of wall time, the better of two runs. Target >= 10 (the peer).
* `loadcell_pty_us`: the kernel floor of the lockstep load-cell link - one 12-byte DATA frame
  written to the pty master and read from the slave (opened with pyserial, like the driver) with
  ~100 us of other work in between, as in a tick - against the 100 us a tick may take for a factor
  of 10 (ratio = the share of that budget the pty takes before any Python runs).
* `realtime_lateness_p99_ms`: the same sweep with `--realtime` (monotonic clock, 1 kHz): p99 of the
  tick start lateness against its deadline. Target <= 1 ms (the peer), and no watchdog trip (the run
  must complete).
"""

from __future__ import annotations

import tempfile
from pathlib import Path


def _sweep(tmp: Path, T: float, realtime: bool, tag: str):
    from procedures.session import run_procedure

    return run_procedure("sine-sweep", sets=[f"T_sweep={T - 1.0}", "t_pre=0.5", "t_post=0.5", "t_fade=0.25"],
                         path=tmp / f"{tag}.mcap", live=False, progress=False, realtime=realtime)


def _pty_us(n: int) -> float:
    import os
    import time

    import serial

    from rig.sim.loadcell_emulator import LoadcellEmulator

    emu = LoadcellEmulator(460800, overload=1e9)  # the simulated rig's pty pair (raw, master non-blocking)
    port = serial.Serial(emu.slave_path, 460800, timeout=0)  # opened like rig.loadcell does
    fd = port.fileno()
    os.set_blocking(fd, False)
    frame = bytes(12)
    pc = time.perf_counter
    cost = 0.0
    try:
        for _ in range(n):
            a = pc()
            os.write(emu.master, frame)
            b = pc()
            end = b + 100e-6
            while pc() < end:  # the rest of a tick
                pass
            c = pc()
            got = 0
            while got < len(frame):
                try:
                    got += len(os.read(fd, 4096))
                except BlockingIOError:
                    pass
            cost += (b - a) + (pc() - c)
    finally:
        port.close()
        emu.close()
    return cost / n * 1e6


def run(quick: bool = False) -> dict:
    T = 10.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _sweep(tmp, 2.0, False, "warmup")
        # two lockstep runs, the better one counts: the shared machine's stalls only ever slow a run
        locks = [_sweep(tmp, T, False, f"lockstep{i}") for i in range(2)]
        rt = _sweep(tmp, T, True, "realtime")
    factors = [r.stats["rig_s"] / r.stats["wall_s"] for r in locks]
    factor = max(factors)
    p99 = rt.stats.get("clock_lateness_ms_p99", rt.stats["lateness_ms_p99"])
    pty = _pty_us(500 if quick else 3000)
    return {
        "loadcell_pty_us": {"value": round(pty, 2), "unit": "us/tick", "peer": "100 us tick budget at 10x",
                            "ratio": round(pty / 100.0, 3)},
        "sim_realtime_factor": {"value": round(factor, 2), "unit": "x", "peer": "target 10",
                                "ratio": round(factor / 10.0, 3),
                                "completed": all(r.code == 0 for r in locks),
                                "runs": [round(f, 2) for f in factors]},
        "realtime_lateness_p99_ms": {"value": round(p99, 4), "unit": "ms", "peer": "target 1 ms",
                                     "ratio": round(p99 / 1.0, 3), "completed": rt.code == 0,
                                     "exit_reason": rt.reason,
                                     "max_ms": round(rt.stats.get("lateness_ms_max", float("nan")), 3)},
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=1))
