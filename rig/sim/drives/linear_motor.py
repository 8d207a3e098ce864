"""The linear motor: a CiA 402 force actuator on the rack (``F_lm`` to the plant).

Its power stage applies the force set-point (cyclic synchronous torque/force, or the output of
its own loops in the velocity and position modes: P velocity loop 0x2002, PID position loop
0x2000/0x2001/0x2003 on its encoder); the fault reaction switches the power off at once.  Two
limit switches (digital inputs 0x60FD bits 0/1 at the software position limits 0x607D) raise
EMCY 0x8612 while the drive is powered.
"""

from __future__ import annotations

from rig.cia402_states import CST, CSV, OE, PP, PV, QSA
from rig.sim.drives.cia402_device import DI_LIMITS, Cia402Emulator, ramp

EMCY_REF_LIMIT = 0x8612
DI_NEGATIVE_LIMIT, DI_POSITIVE_LIMIT = 0x1, 0x2


class LinearMotorEmulator(Cia402Emulator):
    """The linear motor. ``runaway`` (N) is an extra force of a faulty controller on the rack."""

    def __init__(self, bus, name, cfg, eds_path, dt: float):
        self.runaway = 0.0
        super().__init__(bus, name, cfg, eds_path, dt)
        self._power_up()

    def _actuate(self) -> tuple[float, int, float]:
        return self.sign * self.F_cmd + self.runaway, 0, 0.0

    def _control(self, mode: int) -> tuple[float, int, float]:
        if mode in (PV, CSV):
            self.F_cmd = self._limit(self.p_kv * (self.v_set - self.v))
        elif mode == PP:
            self.F_cmd = self._pos_loop()
        elif mode != CST:
            return self.runaway, 0, 0.0
        return self._actuate()

    def _quick_stop_ramp(self, opt: int, dt: float) -> bool:
        """In force mode the force ramps to zero on the torque slope; otherwise the velocity
        set-point ramps and the position loop follows it."""
        if self.mode == CST:
            self.F_cmd = ramp(self.F_cmd, 0.0, self.p_slope * dt)
            return self.F_cmd == 0.0
        done = super()._quick_stop_ramp(opt, dt)
        self.x_set += self.v_set * dt
        self.F_cmd = self._pos_loop()
        return done

    def _enable_velocity(self) -> float:
        return 0.0  # a force actuator starts from rest: the position loop holds the axis

    def _torque_actual(self) -> float:
        return self.F_out

    def _limit_fault_active(self) -> bool:
        return bool(self.digital_inputs & DI_LIMITS and self.runaway)

    def _update_inputs(self, x: float) -> None:
        di = self.digital_inputs & ~DI_LIMITS
        if x >= self.p_lim_hi:
            di |= DI_POSITIVE_LIMIT
        elif x <= self.p_lim_lo:
            di |= DI_NEGATIVE_LIMIT
        if di & DI_LIMITS and not self.digital_inputs & DI_LIMITS and self.state in (OE, QSA):
            self.digital_inputs = di
            self._drive_fault(EMCY_REF_LIMIT)
        self.digital_inputs = di

    def _limit(self, F: float) -> float:
        lim = self.p_fmax
        return -lim if F < -lim else (lim if F > lim else F)

    def _pos_loop(self) -> float:
        """PID position loop (0x2000 Kp, 0x2001 Kd, 0x2003 Ki, anti-windup on the force limit)."""
        err = self.x_set - self.x
        if self.p_ki:
            lim = self.p_fmax
            i = self.i_pos + self.p_ki * err * self.dt
            self.i_pos = -lim if i < -lim else (lim if i > lim else i)
        return self._limit(self.p_kp * err + self.p_kd * (self.v_set - self.v) + self.i_pos)
