"""The rig's transports going away mid-run: a CAN interface that raises on send or receive (python-can's
``CanOperationError`` when socketcan's interface goes down or a USB adapter is unplugged, an
``OSError`` from other interfaces), a serial port that closes or hangs up.

Such an error is not a bug of the run: it must not escape the tick (the engine would then meet it
again in every tick of the safe-state sequence). The rig catches it where it touches the bus,
reports it once per interface and direction as a fault message (`RigFault` kind ``transport``)
whose line names the interface, and goes on ticking, so that the devices it can still reach get
the safe state and the others fall back on their own watchdogs (drives: SYNC watchdog; ECU:
override timeout).
"""

from __future__ import annotations

import logging

import can

from rig.ecu import RigFault

log = logging.getLogger("rig")

#: what a python-can interface raises when its transport fails
CAN_ERRORS = (can.CanError, OSError)


def can_bus_label(name: str, bus_cfg) -> str:
    """``CAN bus 'drives' (interface socketcan, channel can1)``: the bus as the rig config names it."""
    return f"CAN bus '{name}' (interface {bus_cfg.interface}, channel {bus_cfg.channel})"


def error_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}".rstrip(": ")


class TransportFaults:
    """Reports each failing interface and direction once into the rig's fault messages."""

    def __init__(self, faults: list, clock):
        self.faults = faults
        self.clock = clock
        self._seen: set[tuple[str, str]] = set()
        self.errors: dict[str, int] = {}  # interface label -> failed calls
        self.details: list[str] = []  # the lines reported, in order

    def failed(self, source: str, label: str, op: str, e: BaseException) -> None:
        """`label`'s `op` ("send", "receive", "read", "write") raised `e`."""
        self.errors[label] = self.errors.get(label, 0) + 1
        if (label, op) in self._seen:
            return
        self._seen.add((label, op))
        detail = f"{label} failed on {op}: {error_text(e)}"
        self.details.append(detail)
        log.warning(detail)
        self.faults.append(RigFault(self.clock.now(), source, "transport", detail))
