"""Fault injection for the simulated rig: ``--fault KIND@SECONDS`` (also ``KIND:TARGET@SECONDS``).

Every fault is modelled at the device or bus level, so the drivers see what they would see on the
real rig (and the safety layer reacts to *that*, not to a flag):

================  ===========================================================================
kind              what happens in the simulated world from SECONDS on (rig time of the run)
================  ===========================================================================
ecu_silent        the ECU stops sending and processing frames (dead ECU / cable): the sensor
                  stream stops (watchdog), its motor torque goes to zero
ecu_bad_crc       the ECU's frames carry a wrong E2E CRC: the driver rejects and counts them
drive_fault       the linear motor (``drive_fault:steering_robot`` for the robot) detects an
                  over-current: FAULT REACTION -> FAULT, EMCY 0x2310, power stage off
loadcell_dropout  the load-cell amplifier goes quiet (no frames, no answers)
loadcell_garbage  the serial line carries random bytes for ``emulation.fault_duration``
                  (0.2 s), interleaved with and inside the frames
estop             the e-stop chain opens: both drives' STO trips (EMCY 0x9000, FAULT), digital
                  input 0x60FD bit 3 (interlock) set
bus_off           the rig PC's CAN controller on the drives bus (``bus_off:ecu`` for the ECU
                  bus) goes bus-off: sends fail, nothing is received, an error frame is seen;
                  the devices lose SYNC / override frames and react with their own watchdogs
end_stop          the linear motor's controller runs away (+3000 N towards the nearer rack end,
                  sign of x_r) while its power stage is enabled: the rack is driven into its
                  end stop (x_r beyond the soft limit, limit switch, EMCY 0x8612) unless the
                  drive is disabled first (the safe state does that)
can_bus_error     the rig PC's CAN interface on the drives bus (``can_bus_error:ecu`` for the
                  ECU bus) goes away (link down, USB adapter unplugged): every send and receive
                  raises ``can.CanOperationError`` as python-can's socketcan does (ENETDOWN);
                  the devices on it lose SYNC / override frames and fall back on their watchdogs
serial_closed     the load cell's serial line goes away (USB adapter unplugged): the pty hangs
                  up, the in-memory line fails every read and write with pyserial's
                  ``SerialException``; the amplifier sends nothing more
================  ===========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from epsrig.errors import EpsrigError

KINDS = ("ecu_silent", "ecu_bad_crc", "drive_fault", "loadcell_dropout", "loadcell_garbage", "estop",
         "bus_off", "end_stop", "can_bus_error", "serial_closed")
RUNAWAY_FORCE = 3000.0  # N


@dataclass
class FaultSpec:
    kind: str
    t: float
    target: str = ""
    done: bool = False

    @property
    def name(self) -> str:
        """KIND or KIND:TARGET, as given on the command line."""
        return f"{self.kind}:{self.target}" if self.target else self.kind


def parse_fault(item) -> FaultSpec:
    """("kind", t), "kind@t" / "kind:target@t" (``--fault``) or a FaultSpec -> a new FaultSpec
    (EpsrigError naming the item)."""
    if isinstance(item, FaultSpec):
        return replace(item)
    if isinstance(item, str):
        kind, sep, when = item.partition("@")
        try:
            t = float(when)
        except ValueError:
            t = math.nan
        if not sep or not kind.strip() or not math.isfinite(t) or t < 0:
            raise EpsrigError(f"--fault {item!r}: expected KIND@SECONDS, e.g. ecu_silent@3.0")
    else:
        try:
            kind, t = item
            t = float(t)
        except (TypeError, ValueError):
            raise EpsrigError(f"fault {item!r}: expected (kind, seconds)") from None
    kind = str(kind).strip()
    kind, _, target = kind.partition(":")
    if kind not in KINDS:
        raise EpsrigError(f"fault kind {kind!r} unknown (known: {', '.join(KINDS)})")
    if not t >= 0:
        raise EpsrigError(f"fault {kind}: time must be >= 0 s (got {t})")
    allowed = {"drive_fault": ("", "linear_motor", "steering_robot"), "bus_off": ("", "drives", "ecu"),
               "can_bus_error": ("", "drives", "ecu")}
    if target and target not in allowed.get(kind, ("",)):
        raise EpsrigError(f"fault {kind}:{target}: unknown target")
    return FaultSpec(kind, t, target)


class FaultSchedule:
    """Applies the scheduled faults to the world when their time comes (checked every tick)."""

    def __init__(self, faults):
        self.specs = sorted((parse_fault(f) for f in faults or []), key=lambda f: f.t)
        self.active: list[FaultSpec] = []

    def apply(self, t: float, world) -> None:
        for f in self.specs:
            if not f.done and t >= f.t - 1e-9:
                f.done = True
                self.active.append(f)
                self._start(f, t + world.t_run0, world)

    @staticmethod
    def _start(f: FaultSpec, t: float, world) -> None:
        """Start fault f at world (absolute rig) time t."""
        k = f.kind
        if k == "ecu_silent":
            world.ecu.silent = True
        elif k == "ecu_bad_crc":
            world.ecu.bad_crc = True
        elif k == "drive_fault":
            (world.robot if f.target == "steering_robot" else world.lm).inject_fault = True
        elif k == "loadcell_dropout":
            world.lc.dropout = True
        elif k == "loadcell_garbage":
            world.lc.garbage_until = t + world.cfg.emulation.fault_duration
        elif k == "estop":
            world.lm.estop = True
            world.robot.estop = True
        elif k == "bus_off":
            world.set_bus_off(f.target or "drives")
        elif k == "can_bus_error":
            world.set_bus_down(f.target or "drives")
        elif k == "serial_closed":
            world.lc.hang_up()
        elif k == "end_stop":
            x = world.meas.get("x_r", 0.0)
            world.lm.runaway = RUNAWAY_FORCE if x >= 0 else -RUNAWAY_FORCE
