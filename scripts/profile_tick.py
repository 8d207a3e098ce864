"""Where one engine tick goes: a seeded sine sweep with perf_counter timers around the engine's
collaborators (rig read / send / advance and the world's parts, estimator, control law, safety
layer, log writes), printed as microseconds per tick, inclusive.

    python scripts/profile_tick.py                     # 20 s sweep on the signal-level rig
    python scripts/profile_tick.py --rig sim --T 10    # the protocol rig
    python scripts/profile_tick.py --live              # with the live view on (saved to a .rrd)
    python scripts/profile_tick.py --cprofile          # cProfile instead (sorted by own time)

Every timed call pays the timer itself (printed as `timer overhead`); a part's figure includes the
overhead of the timers nested inside it. `tick (engine)` is the engine's own per-tick cost (read to
just before advance); `tick (wall)` is the run's wall time per tick, world step included. The log's
jobs (`log job: ...`: encoding, chunks, the file) run on its writer thread, beside the tick: their
figures are that thread's time per tick.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from rig.rig import Rig
from rig.sim.direct import DirectRig

ACC: dict[str, list] = defaultdict(lambda: [0.0, 0])


def timed(name: str, fn):
    pc = time.perf_counter
    acc = ACC[name]

    def wrapper(*a, **kw):
        t0 = pc()
        try:
            return fn(*a, **kw)
        finally:
            acc[0] += pc() - t0
            acc[1] += 1
    return wrapper


def _wrap(obj, attr: str, name: str) -> None:
    setattr(obj, attr, timed(name, getattr(obj, attr)))


def instrument(eng) -> None:
    """Timers on the engine's collaborators (instance attributes shadow the methods)."""
    rig = eng.rig
    for a in ("read", "send", "advance"):
        _wrap(rig, a, f"rig.{a}")
    if isinstance(rig, DirectRig):
        world = rig.world
        _wrap(world, "step", "rig.advance > world.step")
        for dev in ("ecu", "lm", "robot"):
            d = getattr(rig, dev)
            for a in ("transmit", "receive"):
                _wrap(d, a, f"rig.advance > {dev}.{a}")
        _wrap(rig.loadcell, "poll", "rig.advance > loadcell.poll")
        _instrument_world(world)
    elif isinstance(rig, Rig):
        _wrap(rig.backend, "step", "rig.advance > backend.step")
        _wrap(rig, "_pump", "rig.advance > _pump")
        _wrap(rig, "_poll_serial", "rig.advance > _poll_serial")
    _wrap(rig.control, "apply", "rig.advance > control.apply")
    if eng.est is not None:
        _wrap(eng.est, "step_tick", "estimator.step_tick")
        _wrap(eng.est.est, "step", "estimator.step_tick > Estimator.step")
    _wrap(eng.safety, "filter", "safety.filter")
    _wrap(eng.safety, "check_inputs", "safety.filter > check_inputs")
    if eng.w is not None:
        _instrument_log(eng)
    if eng.live is not None:
        _wrap(eng.live, "add_rows", "rows.add > hand_over > live.add_rows")
    _instrument_rows(eng)
    for s in eng.steps:
        s.law = timed("step.law", s.law)
        if s.until is not None:
            s.until = timed("step.until", s.until)


def _instrument_log(eng) -> None:
    """The log's calls on the tick, and its jobs on the writer thread."""
    w = eng.w
    for a in ("write_can_batch", "write_serial_batch", "write_event"):
        _wrap(w, a, f"log.{a}")
    _wrap(w, "write_rows", "rows.add > hand_over > log.write_rows")
    _wrap(eng, "_drain_raw", "_drain_raw (every RAW_TICKS ticks)")
    for a in ("_put_tick_rows", "_put_can", "_put_serial_batch", "_put_event", "_encode_raw", "_emit_chunk"):
        _wrap(w, a, f"log job: {a.lstrip('_')}")


def _instrument_rows(eng) -> None:
    """Timers on the tick rows, which the engine makes as its run starts."""
    setup = eng._setup_rows

    def setup_and_wrap():
        setup()
        if eng.rows is not None:
            _wrap(eng.rows, "add", "rows.add (log + live view)")
            _wrap(eng.rows, "hand_over", "rows.add > hand_over")
    eng._setup_rows = setup_and_wrap


def _instrument_world(world) -> None:
    """The parts of the signal-level world's step (rig.sim.direct.DirectWorld.step)."""
    pre = "rig.advance > world.step > "
    _wrap(world.plant, "step", pre + "plant.step")
    _wrap(world.plant, "measure", pre + "plant.measure")
    _wrap(world.faults, "apply", pre + "faults.apply")
    for name in ("ecu_client", "lm_client", "robot_client"):
        _wrap(getattr(world, name), "take_over", pre + f"{name}.take_over")
    _wrap(world.ecu, "demand", pre + "ecu.demand")
    for name in ("lm", "robot"):
        _wrap(getattr(world, name), "output", pre + f"{name}.output")
        _wrap(getattr(world, name), "after_step", pre + f"{name}.after_step")
    _wrap(world.lc, "transmit", pre + "loadcell.transmit")


def _nothing() -> None:
    return None


def _overhead_us(n: int = 200000) -> float:
    """us a timer adds to one call (a timed empty function against the bare one)."""
    f = timed("_calib", _nothing)
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    dt = time.perf_counter() - t0
    t1 = time.perf_counter()
    for _ in range(n):
        _nothing()
    ACC.pop("_calib", None)
    return (dt - (time.perf_counter() - t1)) / n * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", default="sim-direct")
    ap.add_argument("--T", type=float, default=20.0, help="s of sweep")
    ap.add_argument("--cprofile", action="store_true")
    ap.add_argument("--live", action="store_true", help="with the live view on (saved to a .rrd)")
    a = ap.parse_args()
    import procedures.session as session

    live = None if a.live else False

    tmp = Path(tempfile.mkdtemp())
    sets = [f"T_sweep={a.T}", "t_pre=0.5", "t_post=0.5", "t_fade=0.25"]
    session.run_procedure("sine-sweep", sets=["T_sweep=2", "t_fade=0.25"], rig=a.rig, path=tmp / "w.mcap",
                          live=False, progress=False)  # warm-up: imports, numba caches
    if a.cprofile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        session.run_procedure("sine-sweep", sets=sets, rig=a.rig, path=tmp / "p.mcap", live=live, spawn=False,
                              progress=False)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(40)
        return 0
    Engine = session.Engine

    class TimedEngine(Engine):
        def run(self):
            instrument(self)
            return super().run()

    session.Engine = TimedEngine
    try:
        res = session.run_procedure("sine-sweep", sets=sets, rig=a.rig, path=tmp / "p.mcap", live=live,
                                    spawn=False, progress=False)
    finally:
        session.Engine = Engine
    n = res.stats["ticks"]
    print(f"{a.rig}: {n} ticks, {res.stats['rig_s'] / res.stats['wall_s']:.2f} x real time (timers on)")
    print(f"{'tick (wall)':48s} {res.stats['wall_s'] / n * 1e6:8.2f} us/tick")
    print(f"{'tick (engine)':48s} {res.stats['tick_cost_us_mean']:8.2f} us/tick")
    for name in sorted(ACC):
        tot, calls = ACC[name]
        print(f"{name:48s} {tot / n * 1e6:8.2f} us/tick  ({calls / n:.2f} calls/tick)")
    print(f"{'timer overhead':48s} {_overhead_us():8.2f} us/call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
