"""The simulated rig as a backend of `rig.rig.Rig`: the world behind the rig's buses and load-cell
port (its config, the rig config plus the [sim] plant physics, is `rig.sim.config.SimRigConfig`).

The rig's drivers are the same as on the lab rig; they see the emulated devices through in-process
CAN buses (`LockstepBus`, or python-can's VirtualBus with ``sim_bus="python-can"``) and the load-cell
emulator's serial line: a pseudo-terminal (``loadcell_link="pty"``, what a realtime run uses) or the
in-memory line of pyserial URL ``epsrigsim://loadcell/...`` (``"url"``, lockstep: the same bytes
without the kernel's tty work). With lockstep buses every frame the rig sends is answered at once
(`set_send_hook`), so start-up is synchronous and deterministic.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable

import can

from rig.backend import used_buses
from rig.rig import Rig
from rig.sim.bus import LockstepBus
from rig.sim.config import SimRigConfig
from rig.sim.faults import FaultSpec
from rig.sim.world import World

_uid = itertools.count(1)


class SimBackend:
    """The simulated world on its own bus endpoints, stepped in lockstep with the rig's ticks."""

    simulated = True

    def __init__(self, cfg: SimRigConfig, clock, seed: int = 0, faults=None, sim_bus: str = "lockstep",
                 loadcell_link: str = "pty"):
        used = used_buses(cfg)
        uid = f"{os.getpid()}.{next(_uid)}"  # channels of this rig only (several rigs in one process)
        channels = {n: f"{cfg.buses[n].channel}#{uid}" for n in used}
        self.lockstep = sim_bus == "lockstep"
        self.realtime = bool(clock.realtime)
        if self.lockstep:
            def mk(ch):
                return LockstepBus(ch, clock=clock)
        else:
            def mk(ch):
                return can.Bus(interface="virtual", channel=ch, preserve_timestamps=False)
        self.buses: dict[str, can.BusABC] = {n: mk(channels[n]) for n in used}
        self.world = World(cfg, seed, faults or [], channels, clock, bus_factory=mk, loadcell_link=loadcell_link)
        self.world.driver_buses = self.buses
        self.loadcell_port = self.world.loadcell_port if cfg.loadcell.port == "auto" else cfg.loadcell.port

    def set_send_hook(self, hook: Callable[[], None] | None) -> None:
        for b in self.buses.values():
            b.after_send = hook

    def service(self) -> None:
        self.world.service()

    def step(self, t: float) -> None:
        self.world.step(t)

    def serial_written(self) -> int | None:
        """What the emulator wrote, for the lockstep barrier of `Rig._poll_serial`. A realtime rig
        gets None, like hardware: the driver takes what the pty has delivered by the tick and the
        rest next tick; waiting for the kernel's tty worker (a normal-priority thread) on a busy
        machine would stall the tick by milliseconds. The load-cell watchdog still bounds the age."""
        return None if self.realtime else self.world.lc.bytes_written

    def run_started(self, t0: float) -> None:
        self.world.t_run0 = t0

    def close(self) -> None:
        self.world.close()


def open_sim_rig(cfg: SimRigConfig, clock, *, seed: int, faults: list[FaultSpec], sim_bus: str,
                 loadcell_link: str) -> Rig:
    """The protocol-level simulated rig (`rig.backends.BACKENDS` entry "sim"): the rig's drivers on
    the simulated world's buses and load-cell line."""
    return Rig(cfg, SimBackend(cfg, clock, seed, faults, sim_bus, loadcell_link), clock)
