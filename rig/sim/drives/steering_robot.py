"""The steering robot: a CiA 402 velocity actuator on the steering wheel (``robot_mode`` 1 and
``omega_sw_cmd`` to the plant; released, mode 0, whenever its power stage is off).

It follows the velocity set-point (profile / cyclic synchronous velocity) and, in profile
position, the profile plus a P correction on the position error (0x2000), limited to twice the
profile velocity.  It has no torque loop into the plant: in torque mode it releases the wheel.
Its fault reaction ramps the speed down on the quick-stop deceleration (0x605E != 0).
"""

from __future__ import annotations

from rig.cia402_states import CSV, PP, PV
from rig.sim.drives.cia402_device import ACTUATOR_OFF, Cia402Emulator


class SteeringRobotEmulator(Cia402Emulator):
    RAMPS_ON_FAULT_REACTION = True

    def __init__(self, bus, name, cfg, eds_path, dt: float):
        super().__init__(bus, name, cfg, eds_path, dt)
        self.v_standstill = 20 * self.unit_v * 100  # the wheel's velocity unit is fine: a wider window
        self._power_up()

    def _actuate(self) -> tuple[float, int, float]:
        return 0.0, 1, self.sign * self.v_set

    def _control(self, mode: int) -> tuple[float, int, float]:
        if mode in (PV, CSV):
            return self._actuate()
        if mode == PP:
            w = self.v_set + self.p_kp * (self.x_set - self.x)
            vmax = 2.0 * self.p_vprof
            return 0.0, 1, self.sign * max(-vmax, min(vmax, w))
        return ACTUATOR_OFF  # torque mode or no mode: released
