"""An emulated CiA 402 drive: the state machine, the modes of operation and the drive faults, on
top of the CANopen device (``rig.sim.drives.node``).  The actuator itself (what a set-point does
to the plant) is the device class's (``linear_motor``, ``steering_robot``).

* **State machine** (controlword 0x6040 -> statusword 0x6041), the tables of
  ``rig.cia402_states``, including quick stop (option code 0x605A: 1/2 ramp then SWITCH ON
  DISABLED, 5/6 ramp and stay) and fault reaction (0x605E) -> FAULT, fault reset on a rising
  edge of controlword bit 7.
* **Modes** (0x6060/0x6061; supported 0x6502): profile position (1: trapezoidal profile from
  0x6081/0x6083/0x6084, new set-point on bit 4, immediate on bit 5, relative on bit 6, target
  reached bit 10), profile velocity (3: ramp to 0x60FF), cyclic synchronous velocity (9) and
  cyclic synchronous torque/force (10: 0x6071 per mille of 0x6076, slope 0x6087, limit 0x6072).
  Halt (bit 8) decelerates on the profile deceleration.
* **Faults** -> EMCY (+ 0x1001 error register, 0x1003 history, 0x603F): injected drive fault
  (0x2310 over-current), e-stop / STO (0x9000 external, digital input 0x60FD bit 3), SYNC loss
  for longer than 0x2010 ms while OPERATIONAL (0x8100).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import can

from rig.cia402_states import (
    CST,
    CSV,
    CW_HALT,
    CW_IMMEDIATE,
    CW_NEW_SETPOINT,
    CW_RELATIVE,
    FAULT,
    FRA,
    OE,
    POWERED,
    PP,
    PV,
    QSA,
    SOD,
    STATE_BITS,
    SW_INTERNAL_LIMIT,
    SW_REMOTE,
    SW_SETPOINT_ACK,
    SW_TARGET_REACHED,
    SW_VOLTAGE_ENABLED,
    next_state,
    supported_bit,
)
from rig.sim.drives.node import CanopenNodeEmulator

EMCY_OVERCURRENT = 0x2310
EMCY_EXTERNAL = 0x9000
EMCY_COMM = 0x8100

DI_LIMITS, DI_ESTOP = 0x3, 0x8  # digital inputs 0x60FD: limit switches (bits 0/1), STO (bit 3)
CW_FAULT_RESET_BIT = 0x80
IMPLEMENTED_MODES = (PP, PV, CSV, CST)
ACTUATOR_OFF = (0.0, 0, 0.0)


class Cia402Emulator(CanopenNodeEmulator, ABC):
    """One CiA 402 drive. A device class sets how a set-point reaches the plant: ``_actuate``,
    ``_control``, and optionally ``_quick_stop_ramp``, ``_enable_velocity``, ``_torque_actual``,
    ``_update_inputs``, ``_limit_fault_active``."""

    RAMPS_ON_FAULT_REACTION = False  # fault reaction ramps the velocity down (0x605E != 0)

    def __init__(self, bus: can.BusABC, name: str, cfg, eds_path, dt: float):
        super().__init__(bus, name, cfg.node_id, eds_path)
        self.cfg, self.dt = cfg, dt
        self._has_wd = 0x2010 in self.od
        self._has_ki = 0x2003 in self.od
        self.unit_x = cfg.position_unit
        self.unit_v = cfg.velocity_unit
        self.sign = cfg.direction
        self.offset = cfg.position_offset
        self.v_standstill = 20 * self.unit_v  # velocity window of "stopped" (quick stop done)
        # fault injection
        self.estop = False
        self.inject_fault = False
        self._sdo_live.update({0x6041: self.statusword, 0x6061: lambda: self.mode_display,
                               0x6064: self._pos_inc, 0x606C: self._vel_inc, 0x6077: self._torque_pm,
                               0x60FD: lambda: self.digital_inputs, 0x603F: lambda: self.error_code})
        self._pdo_live.update({0x6041: self.statusword, 0x6064: self._pos_inc, 0x606C: self._vel_inc,
                               0x2100: self._vel16, 0x6077: self._torque_pm,
                               0x6061: lambda: self.mode_display, 0x60FD: lambda: self.digital_inputs,
                               0x603F: lambda: self.error_code})
        self._writers.update({0x6040: self._apply_controlword, 0x6060: self._set_mode,
                              0x6071: self._set_target_torque, 0x60FF: self._set_target_velocity,
                              0x607A: self._set_target_position})

    def _refresh_params(self) -> None:
        """Drive parameters used every tick, in SI, re-read after any SDO write (hot-path cache)."""
        super()._refresh_params()
        od = self.od_int
        rated = od(0x6076) * 1e-3
        self.p_rated = rated  # 0x6076: mN -> N or mNm -> Nm
        self.p_slope = od(0x6087) * rated * 1e-3  # 0x6087: per mille/s -> SI/s
        self.p_fmax = od(0x6072) * rated * 1e-3
        self.p_acc = od(0x6083) * self.unit_v
        self.p_dec = od(0x6084) * self.unit_v
        self.p_qsdec = od(0x6085) * self.unit_v
        self.p_vprof = od(0x6081) * self.unit_v
        self.p_kp, self.p_kd, self.p_kv = od(0x2000), od(0x2001), od(0x2002)
        self.p_ki = od(0x2003) if self._has_ki else 0.0
        self.p_qs_opt, self.p_fr_opt = od(0x605A), od(0x605E)
        self.p_wd = od(0x2010) * 1e-3 if self._has_wd else 0.0
        self.p_lim_lo, self.p_lim_hi = od(0x607D, 1) * self.unit_x, od(0x607D, 2) * self.unit_x

    def _reset_application(self) -> None:
        self.state = SOD
        self.cw = 0
        self.mode = 0
        self.mode_display = 0
        self.target_torque = 0
        self.target_velocity = 0
        self.target_position = 0
        self.F_cmd = 0.0  # SI, drive direction
        self.F_out = 0.0  # SI, drive direction: force actually applied (torque actual 0x6077)
        self.v_set = 0.0  # SI, profile velocity set-point
        self.x_set = math.nan  # SI, profile position set-point
        self.i_pos = 0.0  # integral of the position loop (N)
        self.x_goal = math.nan
        self.setpoint_ack = False
        self.target_reached = False
        self.x = 0.0
        self.v = 0.0
        self.x_prev = math.nan
        self.digital_inputs = 0

    # ---- set-points -----------------------------------------------------------------------------
    def _set_target_torque(self, v) -> None:
        self.target_torque = v

    def _set_target_velocity(self, v) -> None:
        self.target_velocity = v

    def _set_target_position(self, v) -> None:
        self.target_position = v

    def _set_mode(self, m: int) -> None:
        if m == self.mode == self.mode_display:  # the RPDO repeats the mode every cycle: nothing changes
            return
        bit = supported_bit(m) if m in IMPLEMENTED_MODES else 0
        if m == 0 or self.od_int(0x6502) & bit:
            if m != self.mode:
                self.mode = m
                self.i_pos = 0.0
                self.x_goal = math.nan
                self.x_set = self.x
                self.v_set = self.v if m in (PV, PP, CSV) else 0.0
            self.mode_display = m

    # ---- state machine --------------------------------------------------------------------------
    def statusword(self) -> int:
        sw = STATE_BITS[self.state] | SW_REMOTE
        if self.state in POWERED:
            sw |= SW_VOLTAGE_ENABLED
        if self.target_reached:
            sw |= SW_TARGET_REACHED
        if self.setpoint_ack:
            sw |= SW_SETPOINT_ACK
        if self.digital_inputs & DI_LIMITS:
            sw |= SW_INTERNAL_LIMIT
        return sw

    def _apply_controlword(self, cw: int) -> None:
        prev = self.cw
        self.cw = cw
        s = self.state
        if s == FAULT:
            if cw & CW_FAULT_RESET_BIT and not prev & CW_FAULT_RESET_BIT and not self._fault_active():
                self.state = SOD
                self.error_code = 0
                self.error_register = 0
                self.node.emcy.reset()
            return
        if s == FRA:
            return
        to = next_state(s, cw)
        if to == OE:
            if s != QSA or self.od_int(0x605A) >= 5:  # quick stop option 5..8: may resume
                self._enter_oe()
        elif to is not None:
            self.state = to
        if self.state != OE and s == OE:
            self.x_goal = math.nan
        if self.mode == PP and self.state == OE:
            self._profile_setpoint(cw, prev)

    def _profile_setpoint(self, cw: int, prev: int) -> None:
        """Set-point handshake of profile position: a new set-point on the rising edge of bit 4."""
        new = cw & CW_NEW_SETPOINT
        if new and not prev & CW_NEW_SETPOINT:
            goal = self.target_position * self.unit_x
            if cw & CW_RELATIVE:
                base = self.x_goal if self.x_goal == self.x_goal else self.x
                goal = base + self.target_position * self.unit_x
            if math.isnan(self.x_goal) or cw & CW_IMMEDIATE or self.target_reached:
                self.x_goal = goal
            self.setpoint_ack = True
            self.target_reached = False
        elif not new:
            self.setpoint_ack = False

    def _enter_oe(self) -> None:
        self.state = OE
        self.i_pos = 0.0
        self.x_set = self.x
        self.v_set = self._enable_velocity()
        self.F_cmd = 0.0

    def _enable_velocity(self) -> float:
        """Velocity set-point on enabling operation: the drive takes over the moving axis."""
        return self.v

    # ---- faults ---------------------------------------------------------------------------------
    def _fault_active(self) -> bool:
        return self.estop or self.inject_fault or self._limit_fault_active()

    def _limit_fault_active(self) -> bool:
        return False

    def _drive_fault(self, code: int) -> None:
        """EMCY, then the fault reaction (unless already in it or in FAULT)."""
        self._emcy(code)
        if self.state not in (FRA, FAULT):
            self.state = FRA

    def _supervise(self, t: float) -> None:
        """SYNC watchdog (0x2010 ms), armed by the first SYNC in OPERATIONAL."""
        wd = self.p_wd
        if (self.operational and self.t_sync is not None and wd > 0 and t - self.t_sync > wd + 1e-9
                and self.state not in (FRA, FAULT)):
            self._drive_fault(EMCY_COMM)
            self.t_sync = None

    # ---- per tick -------------------------------------------------------------------------------
    def output(self, t: float, meas) -> tuple[float, int, float]:
        """The actuator command for this tick: (F_lm N, robot_mode, omega_sw_cmd rad/s). `meas`, the
        world's measured values (a dict or the plant's value list), is not read: a drive acts on
        its own encoder."""
        out = self._output()
        self.F_out = self.sign * out[0]  # what the power stage really applies (drive frame)
        return out

    def _output(self) -> tuple[float, int, float]:
        if self.estop and self.state not in (FRA, FAULT):
            self.digital_inputs |= DI_ESTOP
            self._drive_fault(EMCY_EXTERNAL)
        if self.inject_fault and self.state not in (FRA, FAULT):
            self._drive_fault(EMCY_OVERCURRENT)
        dt = self.dt
        s = self.state
        if s == FRA:
            if not self.RAMPS_ON_FAULT_REACTION or self.p_fr_opt == 0 or abs(self.v_set) < 1e-9:
                self.state = FAULT
                self.F_cmd = 0.0
                self.v_set = 0.0
                s = FAULT
            else:
                self.v_set = ramp(self.v_set, 0.0, self.p_qsdec * dt)
                return self._actuate()
        if s == QSA:
            opt = self.p_qs_opt
            if self._quick_stop_ramp(opt, dt) and opt in (1, 2):
                self.state = SOD
            return self._actuate()
        if s != OE:  # power stage off: also a runaway controller stops
            self.F_cmd = 0.0
            self.v_set = 0.0
            return ACTUATOR_OFF
        halt = bool(self.cw & CW_HALT)
        m = self.mode
        if m == CST:
            lim = self.p_fmax
            goal = 0.0 if halt else self.target_torque * self.p_rated * 1e-3
            goal = -lim if goal < -lim else (lim if goal > lim else goal)
            self.F_cmd = ramp(self.F_cmd, goal, self.p_slope * dt)
            self.target_reached = self.F_cmd == goal
        elif m in (PV, CSV):
            goal = 0.0 if halt else self.target_velocity * self.unit_v
            if m == CSV and not halt:
                self.v_set = goal
            else:
                rate = self.p_acc if abs(goal) > abs(self.v_set) else self.p_dec
                self.v_set = ramp(self.v_set, goal, rate * dt)
            self.target_reached = self.v_set == goal
        elif m == PP:
            self._profile_step(halt)
        return self._control(m)

    @abstractmethod
    def _actuate(self) -> tuple[float, int, float]:
        """The actuator command from the current set-points (F_cmd / v_set)."""

    @abstractmethod
    def _control(self, mode: int) -> tuple[float, int, float]:
        """The actuator command in OPERATION ENABLED, after the set-points of `mode` moved."""

    def _quick_stop_ramp(self, opt: int, dt: float) -> bool:
        """One tick of the quick-stop ramp (option 2/6: quick-stop deceleration, else profile
        deceleration); True when stopped: set-point at zero *and* the axis at standstill."""
        dec = self.p_qsdec if opt in (2, 6) else self.p_dec
        self.v_set = ramp(self.v_set, 0.0, dec * dt)
        return self.v_set == 0.0 and abs(self.v) < self.v_standstill

    def after_step(self, t: float, x_meas: float, v_meas: float | None) -> None:
        """Update the actual values from the plant's measurement and send the TPDOs due."""
        x = self.sign * (x_meas - self.offset)
        if v_meas is None:
            v = 0.0 if math.isnan(self.x_prev) else (x - self.x_prev) / self.dt
            self.v += 0.3 * (v - self.v)  # drive's speed estimate: differentiated encoder, filtered
        else:
            self.v = self.sign * v_meas
        self.x_prev = x
        self.x = x
        self._update_inputs(x)
        self._transmit(t)

    def _update_inputs(self, x: float) -> None:
        """Digital inputs from the measured position (limit switches)."""

    # ---- profile generator ----------------------------------------------------------------------
    def _profile_step(self, halt: bool) -> None:
        """Trapezoidal profile of x_set towards x_goal (profile position mode)."""
        dt = self.dt
        if math.isnan(self.x_set):
            self.x_set = self.x
        goal = self.x_goal
        if halt or math.isnan(goal):
            self.v_set = ramp(self.v_set, 0.0, self.p_dec * dt)
            self.x_set += self.v_set * dt
            return
        vmax = self.p_vprof
        acc, dec = self.p_acc, self.p_dec
        d = goal - self.x_set
        v = self.v_set
        stop = v * v / (2.0 * dec) if dec > 0 else 0.0
        if abs(d) <= max(abs(v) * dt, 1e-9) and abs(v) <= dec * dt:
            self.x_set, self.v_set = goal, 0.0
        else:
            want = math.copysign(vmax, d) if abs(d) > stop else 0.0
            rate = acc if abs(want) > abs(v) else dec
            v = ramp(v, want, rate * dt)
            self.v_set = v
            self.x_set += v * dt
            if (goal - self.x_set) * d < 0:
                self.x_set, self.v_set = goal, 0.0
        self.target_reached = self.x_set == goal and abs(self.x - goal) < 20 * self.unit_x

    # ---- actual values in drive units -----------------------------------------------------------
    def _pos_inc(self) -> int:
        v = round(self.x / self.unit_x)  # _sat32 written out: read every tick
        return -0x80000000 if v < -0x80000000 else (0x7FFFFFFF if v > 0x7FFFFFFF else v)

    def _vel_inc(self) -> int:
        return _sat32(round(self.v / self.unit_v))

    def _vel16(self) -> int:
        v = round(self.v / (10.0 * self.unit_v))
        return -32768 if v < -32768 else (32767 if v > 32767 else v)

    def _torque_actual(self) -> float:
        """Torque/force actual (0x6077) in SI, drive direction."""
        return self.F_cmd

    def _torque_pm(self) -> int:
        r = self.p_rated
        v = round(self._torque_actual() / r * 1000.0) if r else 0
        return -32768 if v < -32768 else (32767 if v > 32767 else v)


def ramp(v: float, goal: float, step: float) -> float:
    if v < goal:
        return goal if goal - v <= step else v + step
    return goal if v - goal <= step else v - step


def _sat32(v: int) -> int:
    return -0x80000000 if v < -0x80000000 else (0x7FFFFFFF if v > 0x7FFFFFFF else v)
