"""`sim_realtime_factor`, `sim_direct_realtime_factor` and the load-cell link (realtime lateness:
benchmarks/bench_realtime.py).

* `sim_realtime_factor`: a 60 s sine sweep through the full stack (drivers, simulated devices and
  plant, estimator, safety, MCAP logging; live view off) on the virtual clock in lockstep, the load
  cell on its in-memory pyserial URL line (the default): seconds of rig time per second of wall time,
  the better of two runs. The same sweep with the load cell on a pty (``pty_runs``) is measured in the
  same run, alternating with it, so that the two links are compared on one machine state. Target >= 6.
* `sim_direct_realtime_factor`: the same sweep on the signal-level rig (``--rig sim-direct``: same
  plant, engine, estimator and logging, no frames or bytes), better of two runs. Target >= 20.
* `loadcell_link_pty_us`, `loadcell_link_url_us`: the lockstep load-cell link per tick - one 12-byte
  DATA frame written by the emulator's side and read by the driver's side (pty: the master fd written,
  the slave opened with pyserial and read through its fd, like the driver; URL: the in-memory line
  and pyserial's ``Serial.read`` of the handler), with ~100 us of other work in between, as in a tick.
* Peer of all four: the plant alone (`Plant.step` + `measure` once per 1 ms tick from Python, what
  the worlds call), measured in this run: the ratio is the value over the plant's (x: the share of
  the plant's speed the whole rig keeps; us: the link's cost in plant ticks). Targets are kept as
  ``target``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def _sweep(tmp: Path, T: float, realtime: bool, tag: str, rig: str = "sim", link: str | None = None):
    from procedures.session import run_procedure

    return run_procedure("sine-sweep", sets=[f"T_sweep={T - 1.0}", "t_pre=0.5", "t_post=0.5", "t_fade=0.25"],
                         rig=rig, path=tmp / f"{tag}.mcap", live=False, progress=False, realtime=realtime,
                         loadcell_link=link)


def _plant_factor(T: float) -> float:
    """The plant alone, once per tick from Python: simulated s per wall s (best of 3)."""
    import math

    from rig.sim.config import SimConfig
    from rig.sim.plant import Plant

    dt = 1e-3
    best = 0.0
    for _ in range(3):
        plant = Plant(SimConfig(), 0, dt=dt)
        n = int(T / dt)
        t0 = time.perf_counter()
        for k in range(n):
            F = 750.0 * math.sin(0.002 * k)
            plant.step(dt, -F / 7000.0, F, 1, 0.2)
            plant.measure()
        best = max(best, n * dt / (time.perf_counter() - t0))
    return best


def _link_us(n: int, link: str) -> float:
    import os

    import serial

    from rig.sim.loadcell_emulator import LoadcellEmulator

    emu = LoadcellEmulator(460800, overload=1e9, link=link)  # the simulated rig's line of that kind
    port = serial.serial_for_url(emu.port, 460800, timeout=0)  # opened like rig.loadcell does
    if link == "pty":
        fd = port.fileno()
        os.set_blocking(fd, False)

        def write(b):
            os.write(emu.master, b)

        def read():
            try:
                return len(os.read(fd, 4096))
            except BlockingIOError:
                return 0
    else:
        buf = emu.line.to_driver

        def write(b):
            buf.extend(b)

        def read():
            return len(port.read(65536))
    frame = bytes(12)
    pc = time.perf_counter
    cost = 0.0
    try:
        for _ in range(n):
            a = pc()
            write(frame)
            b = pc()
            end = b + 100e-6
            while pc() < end:  # the rest of a tick
                pass
            c = pc()
            got = 0
            while got < len(frame):
                got += read()
            cost += (b - a) + (pc() - c)
    finally:
        port.close()
        emu.close()
    return cost / n * 1e6


def _factor(r) -> float:
    return r.stats["rig_s"] / r.stats["wall_s"]


def run(quick: bool = False) -> dict:
    import os

    T = 10.0 if quick else 60.0
    load = os.getloadavg()[0]  # a busy machine (the shared cores) slows every run alike
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _sweep(tmp, 2.0, False, "warmup")
        _sweep(tmp, 2.0, False, "warmup-direct", rig="sim-direct")
        # two runs of each, alternating; the better one counts: the shared machine's stalls only slow a run
        url, pty, direct = [], [], []
        for i in range(2):
            url.append(_sweep(tmp, T, False, f"url{i}", link="url"))
            pty.append(_sweep(tmp, T, False, f"pty{i}", link="pty"))
            direct.append(_sweep(tmp, T, False, f"direct{i}", rig="sim-direct"))
    plant = _plant_factor(5.0 if quick else 20.0)
    plant_us = 1e3 / plant  # us of wall time per 1 ms tick
    peer = f"plant alone {plant:.0f} x"
    f_url, f_pty, f_dir = ([_factor(r) for r in rs] for rs in (url, pty, direct))
    n = 500 if quick else 3000
    link = {k: _link_us(n, k) for k in ("pty", "url")}
    out = {
        f"loadcell_link_{k}_us": {"value": round(v, 2), "unit": "us/tick", "peer": f"plant alone {plant_us:.1f} us/tick",
                                  "ratio": round(v / plant_us, 3)}
        for k, v in link.items()}
    out["sim_realtime_factor"] = {"value": round(max(f_url), 2), "unit": "x",
                                  "peer": f"{peer}; pty link {max(f_pty):.2f} x; target 6",
                                  "ratio": round(max(f_url) / plant, 4), "target": 6.0,
                                  "completed": all(r.completed for r in url), "runs": [round(f, 2) for f in f_url],
                                  "pty_value": round(max(f_pty), 2), "pty_runs": [round(f, 2) for f in f_pty],
                                  "loadavg": round(load, 2)}
    out["sim_direct_realtime_factor"] = {"value": round(max(f_dir), 2), "unit": "x", "peer": f"{peer}; target 20",
                                         "ratio": round(max(f_dir) / plant, 4), "target": 20.0,
                                         "completed": all(r.completed for r in direct),
                                         "runs": [round(f, 2) for f in f_dir], "loadavg": round(load, 2)}
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=1))
