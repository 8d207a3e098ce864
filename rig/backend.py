"""What is behind the rig's buses: the `Backend` protocol and the lab hardware backend.

`rig.rig.Rig` runs the same drivers against either backend; which one is chosen once, by the
backend table of `rig.backends.open_rig`: the lab hardware here (python-can interfaces, a serial
port), or the simulated world (`rig.sim.backend.SimBackend`), which the drivers never import.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Protocol

import can

from epsrig.errors import EpsrigError
from rig.config import CanBusConfig, RigConfig


class Backend(Protocol):
    """The devices behind the rig's buses and load-cell port."""

    #: the rig's own endpoint per bus name of the config
    buses: dict[str, can.BusABC]
    #: the load-cell amplifier's serial device
    loadcell_port: str
    #: the devices are stepped with the ticks (`step`): what they sent in a tick is there after it
    simulated: bool
    #: frames the rig sends are answered at once (`set_send_hook`): start-up runs synchronously
    lockstep: bool

    def set_send_hook(self, hook: Callable[[], None] | None) -> None:
        """Call `hook` after every frame the rig sends (lockstep start-up), or stop (None)."""

    def service(self) -> None:
        """Let the devices answer pending requests without time passing (lockstep start-up)."""

    def step(self, t: float) -> None:
        """One tick of the devices starting at rig time t (after the rig's frames of the tick)."""

    def serial_written(self) -> int | None:
        """Bytes the load-cell device has written to its port so far, when known (simulation)."""

    def run_started(self, t0: float) -> None:
        """The run's t = 0 is rig time t0 (the time base of injected faults)."""

    def close(self) -> None: ...


def quiet_python_can() -> None:
    """python-can's PCAN interface warns at import when the optional ``uptime`` package is missing
    (time stamps then count from boot; the rig stamps frames with its own clock anyway)."""
    lg = logging.getLogger("can.pcan")
    if not any(isinstance(f, _UptimeFilter) for f in lg.filters):
        lg.addFilter(_UptimeFilter())


class _UptimeFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "uptime library not available" not in record.getMessage()


def open_bus(name: str, b: CanBusConfig, channel: str | None = None) -> can.BusABC:
    """python-can bus for config table [buses.<name>] (any interface python-can knows)."""
    quiet_python_can()
    kw = dict(b.options)
    if b.fd:
        kw["fd"] = True
        if b.data_bitrate:
            kw["data_bitrate"] = int(b.data_bitrate)
    try:
        return can.Bus(interface=b.interface, channel=channel or b.channel, bitrate=int(b.bitrate), **kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        raise EpsrigError(f"rig config [buses.{name}]: cannot open python-can interface "
                          f"{b.interface!r} channel {b.channel!r}: {e}") from None


def used_buses(cfg: RigConfig) -> set[str]:
    """The [buses] a device of the config is on."""
    return {cfg.ecu.bus, cfg.linear_motor.bus, cfg.steering_robot.bus}


class HardwareBackend:
    """The lab rig: python-can interfaces of [buses], the amplifier's serial device; the devices
    run on their own clocks, so start-up pumps the buses from a thread (see `Rig.start`)."""

    simulated = False
    lockstep = False

    def __init__(self, cfg: RigConfig):
        if cfg.loadcell.port == "auto":
            raise EpsrigError("rig config loadcell.port: give the serial device (e.g. /dev/ttyUSB0)")
        self.loadcell_port = cfg.loadcell.port
        self.buses: dict[str, can.BusABC] = {}
        try:
            for n in sorted(used_buses(cfg)):
                self.buses[n] = open_bus(n, cfg.buses[n])
        except EpsrigError:
            for b in self.buses.values():
                b.shutdown()
            raise

    def set_send_hook(self, hook: Callable[[], None] | None) -> None:
        if hook is not None:
            raise EpsrigError("rig: the lab hardware does not answer in lockstep")

    def service(self) -> None:
        """The devices answer on their own."""

    def step(self, t: float) -> None:
        """The devices run on their own."""

    def serial_written(self) -> int | None:
        return None

    def run_started(self, t0: float) -> None:
        """Nothing is injected on hardware."""

    def close(self) -> None:
        """The rig shuts its buses down; nothing else is held."""
