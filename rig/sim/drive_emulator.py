"""The emulated drives of the simulated rig by kind: the linear motor (force actuator on the rack)
and the steering robot (velocity actuator on the steering wheel), each a ``canopen.LocalNode``
built from its EDS on its own ``canopen.Network`` attached to the simulated bus
(``rig.sim.drives``)."""

from __future__ import annotations

import can

from rig.sim.drives.cia402_device import Cia402Emulator
from rig.sim.drives.linear_motor import LinearMotorEmulator
from rig.sim.drives.steering_robot import SteeringRobotEmulator

DRIVES: dict[str, type[Cia402Emulator]] = {"linear_motor": LinearMotorEmulator,
                                           "steering_robot": SteeringRobotEmulator}


def DriveEmulator(bus: can.BusABC, name: str, kind: str, cfg, eds_path, dt: float) -> Cia402Emulator:  # noqa: N802 - the world builds drives by this name
    """The emulator of a drive of `kind` ('linear_motor' or 'steering_robot')."""
    return DRIVES[kind](bus, name, cfg, eds_path, dt)
