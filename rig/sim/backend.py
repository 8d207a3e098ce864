"""The simulated rig as a backend of `rig.rig.Rig`: its config (the rig config plus the [sim] plant
physics) and the world behind the rig's buses and load-cell port.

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
from typing import Literal

import can
from pydantic import Field

from rig.backend import used_buses
from rig.config import RigConfig
from rig.sim.bus import LockstepBus
from rig.sim.config import SimConfig
from rig.sim.world import World

_uid = itertools.count(1)


class SimRigConfig(RigConfig):
    """The simulated rig (``kind = "sim"``): the rig config and the plant physics ([sim],
    :class:`rig.sim.config.SimConfig`)."""

    kind: Literal["sim"] = "sim"
    transport: Literal["protocol", "direct"] = "protocol"  # "protocol": the drivers over CAN, CANopen
    #                                                        and serial; "direct": decoded signals, no frames
    sim: SimConfig = Field(default_factory=SimConfig)


class SimBackend:
    """The simulated world on its own bus endpoints, stepped in lockstep with the rig's ticks."""

    simulated = True

    def __init__(self, cfg: SimRigConfig, clock, seed: int = 0, faults=None, sim_bus: str = "lockstep",
                 loadcell_link: str = "pty"):
        used = used_buses(cfg)
        uid = f"{os.getpid()}.{next(_uid)}"  # channels of this rig only (several rigs in one process)
        channels = {n: f"{cfg.buses[n].channel}#{uid}" for n in used}
        self.lockstep = sim_bus == "lockstep"
        self.realtime = bool(getattr(clock, "realtime", False))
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
