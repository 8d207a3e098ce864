"""Emulated CiA 402 servo drives (linear motor, steering robot) as canopen ``LocalNode`` s.

Each drive is a ``canopen.LocalNode`` built from its EDS (``config/linear_motor.eds``,
``config/steering_robot.eds``) on its own ``canopen.Network`` attached to the simulated bus.  The
node's SDO server, NMT slave and EMCY producer are canopen's; on top of them this module adds what
a drive's firmware does, stepped by the lockstep world:

* **NMT**: reset node / reset communication restore the EDS defaults and send the boot-up message;
  the heartbeat producer (0x1017) runs on rig time (not on a wall-clock thread).
* **PDOs**: the mapping (0x1600.., 0x1A00..) and communication parameters (0x1400.., 0x1800..)
  written by the master over SDO are compiled to ``struct`` codecs on the transition to
  OPERATIONAL.  Synchronous RPDOs (type 0..240) are taken over at the next SYNC, asynchronous ones
  (254/255) at once; synchronous TPDOs are sent every n-th SYNC with the values at the end of the
  cycle, event TPDOs (254/255) when their content changes.
* **CiA 402 state machine** (controlword 0x6040 -> statusword 0x6041) with all transitions
  including quick stop (option code 0x605A: 1/2 ramp then SWITCH ON DISABLED, 5/6 ramp and stay)
  and fault reaction (0x605E) -> FAULT, fault reset on a rising edge of controlword bit 7.
* **Modes** (0x6060/0x6061; supported 0x6502): profile position (1: trapezoidal profile from
  0x6081/0x6083/0x6084, new set-point on bit 4, immediate on bit 5, relative on bit 6,
  target reached bit 10), profile velocity (3: ramp to 0x60FF), cyclic synchronous velocity
  (9, robot) and cyclic synchronous torque/force (10, linear motor: 0x6071 per mille of 0x6076,
  slope 0x6087, limit 0x6072).  Halt (bit 8) decelerates on the profile deceleration.
* **Faults** -> EMCY (+ 0x1001 error register, 0x1003 history, 0x603F): injected drive fault
  (0x2310 over-current), e-stop / STO (0x9000 external, digital input 0x60FD bit 3), limit switch
  (0x8612, inputs bit 0/1), SYNC loss for longer than 0x2010 ms while OPERATIONAL (0x8100).

The linear motor is a force actuator on the rack (``F_lm`` to the plant); the steering robot a
velocity actuator on the steering wheel (``robot_mode`` 1 + ``omega_sw_cmd``; released, mode 0,
whenever its power stage is off).
"""

from __future__ import annotations

import math
import struct

import can
import canopen
from canopen.nmt import NmtBase, NmtSlave

# statusword values per state (bits 0-3, 5, 6; bit 4 voltage enabled added when powered)
NOT_READY, SOD, RTSO, SO, OE, QSA, FRA, FAULT = ("NOT READY TO SWITCH ON", "SWITCH ON DISABLED",
                                                 "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
                                                 "QUICK STOP ACTIVE", "FAULT REACTION ACTIVE", "FAULT")
_SW = {NOT_READY: 0x0000, SOD: 0x0040, RTSO: 0x0021, SO: 0x0023, OE: 0x0027, QSA: 0x0007,
       FRA: 0x000F, FAULT: 0x0008}
_POWERED = {SO, OE, QSA, FRA}

PP, PV, CSV, CST = 1, 3, 9, 10

EMCY_OVERCURRENT = 0x2310
EMCY_EXTERNAL = 0x9000
EMCY_REF_LIMIT = 0x8612
EMCY_COMM = 0x8100

_FMT = {canopen.objectdictionary.INTEGER8: "b", canopen.objectdictionary.UNSIGNED8: "B",
        canopen.objectdictionary.INTEGER16: "h", canopen.objectdictionary.UNSIGNED16: "H",
        canopen.objectdictionary.INTEGER32: "i", canopen.objectdictionary.UNSIGNED32: "I",
        canopen.objectdictionary.REAL32: "f", canopen.objectdictionary.BOOLEAN: "?"}


class _LockstepNmt(NmtSlave):
    """canopen's NMT slave, but heartbeats are produced by the emulator on rig time."""

    def __init__(self, node_id, local_node, owner):
        super().__init__(node_id, local_node)
        self.owner = owner

    def on_command(self, can_id, data, timestamp):
        cmd, node_id = struct.unpack_from("BB", data)
        if node_id not in (self.id, 0):
            return
        NmtBase.on_command(self, can_id, data, timestamp)
        if cmd in (0x81, 0x82):
            self.owner._nmt_reset(full=cmd == 0x81)
        else:
            self.owner._nmt_changed()

    def start_heartbeat(self, heartbeat_time_ms: int):
        self._heartbeat_time_ms = heartbeat_time_ms

    def stop_heartbeat(self):
        self._heartbeat_time_ms = 0

    def update_heartbeat(self):
        pass


class _Pdo:
    __slots__ = ("cob_id", "trans", "entries", "fmt", "n", "last", "getters", "encode")

    def __init__(self, cob_id, trans, entries, fmt):
        self.cob_id, self.trans, self.entries, self.fmt = cob_id, trans, entries, fmt
        self.n = 0
        self.last = None
        self.getters = ()
        self.encode = None


def _tpdo_encoder(pack, getters):
    """``pack(*[g() for g in getters])`` as one closure (a TPDO is encoded every tick)."""
    if len(getters) == 1:
        (g0,) = getters
        return lambda: pack(g0())
    if len(getters) == 2:
        g0, g1 = getters
        return lambda: pack(g0(), g1())
    if len(getters) == 3:
        g0, g1, g2 = getters
        return lambda: pack(g0(), g1(), g2())
    if len(getters) == 4:
        g0, g1, g2, g3 = getters
        return lambda: pack(g0(), g1(), g2(), g3())
    return lambda: pack(*[g() for g in getters])


class DriveEmulator:
    """One CiA 402 drive. `kind` is 'linear_motor' (force actuator) or 'steering_robot'."""

    def __init__(self, bus: can.BusABC, name: str, kind: str, cfg, eds_path, dt: float):
        self.name, self.kind, self.cfg, self.dt = name, kind, cfg, dt
        self.is_lm = kind == "linear_motor"
        self.bus = bus
        self.network = canopen.Network(bus)
        node = canopen.LocalNode(cfg.node_id, str(eds_path))
        node.nmt = _LockstepNmt(cfg.node_id, node, self)
        node._write_callbacks = [node.nmt.on_write, self._on_sdo_write]
        node._read_callbacks = [self._on_sdo_read]
        self.node = node
        self.network.add_node(node)
        self.node_id = cfg.node_id
        self.od = node.object_dictionary
        self._has_wd = 0x2010 in self.od
        self._has_ki = 0x2003 in self.od
        self.sync_cob = 0x80
        self.unit_x = cfg.position_unit
        self.unit_v = cfg.velocity_unit
        self.sign = cfg.direction
        self.offset = cfg.position_offset
        # fault injection
        self.estop = False
        self.inject_fault = False
        self.runaway = 0.0  # end_stop injection: extra force (N) on the rack
        self._reset_device()
        self._set_filter()
        node.nmt._state = 127  # powered up, boot-up done: PRE-OPERATIONAL
        self.hb_period = self._od_int(0x1017) * 1e-3

    # ---- object dictionary helpers --------------------------------------------------------------
    def _od_obj(self, index, sub=0):
        o = self.od[index]
        return o if isinstance(o, canopen.objectdictionary.ODVariable) else o[sub]

    def _od_int(self, index, sub=0):
        key = (index, sub)
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = self._od_read(index, sub)
        return v

    def _refresh_params(self) -> None:
        """Drive parameters used every tick, in SI, re-read after any SDO write (hot-path cache)."""
        self._cache.clear()
        od = self._od_int
        rated = od(0x6076) * 1e-3
        self.p_rated = rated
        self.p_slope = od(0x6087) * rated * 1e-3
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

    def _od_read(self, index, sub=0):
        obj = self._od_obj(index, sub)
        try:
            raw = self.node.data_store[index][sub]
        except KeyError:
            v = obj.value if obj.value is not None else obj.default
            return v if v is not None else 0
        return obj.decode_raw(raw)

    def _reset_device(self, full: bool = True) -> None:
        self._cache: dict = {}
        self._cache_dirty = False
        if full:
            self.node.data_store.clear()
        else:
            for k in [k for k in self.node.data_store if 0x1000 <= k < 0x2000]:
                del self.node.data_store[k]
        self.state = SOD
        self.cw = 0
        self.mode = 0
        self.mode_display = 0
        self.target_torque = 0
        self.target_velocity = 0
        self.target_position = 0
        self.error_code = 0
        self.error_register = 0
        self.errors: list[int] = []
        self.fault_pending = 0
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
        self.rpdos: dict[int, _Pdo] = {}
        self.tpdos: list[_Pdo] = []
        self.pending: dict[int, bytes] = {}
        self.t_sync = None
        self.sync_seen = False
        self.t_hb = 0.0
        self.operational = False
        self._refresh_params()

    def _nmt_reset(self, full: bool) -> None:
        self._reset_device(full)
        self.hb_period = self._od_int(0x1017) * 1e-3
        self.network.send_message(0x700 + self.node_id, bytes([0]))  # boot-up
        self.node.nmt._state = 127

    def _nmt_changed(self) -> None:
        op = self.node.nmt._state == 5
        if op and not self.operational:
            self._compile_pdos()
            self.t_sync = None
        self.operational = op

    # ---- SDO access to live values --------------------------------------------------------------
    def _on_sdo_read(self, index, subindex, od, **kw):
        v = {0x6041: self.statusword, 0x6061: lambda: self.mode_display, 0x6064: self._pos_inc,
             0x606C: self._vel_inc, 0x6077: self._torque_pm, 0x60FD: lambda: self.digital_inputs,
             0x603F: lambda: self.error_code, 0x1001: lambda: self.error_register}.get(index)
        if v is not None:
            return v()
        if index == 0x1003 and subindex > 0:
            return self.errors[subindex - 1] if subindex <= len(self.errors) else 0
        if index == 0x1003:
            return len(self.errors)
        return None

    def _on_sdo_write(self, index, subindex, od, data, **kw):
        self._cache.clear()  # write callbacks run before the value is stored: re-read afterwards
        self._cache_dirty = True
        if index == 0x6040:
            self._apply_controlword(od.decode_raw(data))
        elif index == 0x6060:
            self._set_mode(od.decode_raw(data))
        elif index == 0x6071:
            self.target_torque = od.decode_raw(data)
        elif index == 0x60FF:
            self.target_velocity = od.decode_raw(data)
        elif index == 0x607A:
            self.target_position = od.decode_raw(data)
        elif index == 0x1003 and subindex == 0:
            self.errors.clear()
        elif index == 0x1017:
            self.hb_period = od.decode_raw(data) * 1e-3

    # ---- PDOs -----------------------------------------------------------------------------------
    def _compile_pdos(self) -> None:
        self.rpdos, self.tpdos = {}, []
        for n in range(4):
            for comm, mapping, is_rx in ((0x1400 + n, 0x1600 + n, True), (0x1800 + n, 0x1A00 + n, False)):
                cob = self._od_int(comm, 1)
                if cob & 0x80000000:
                    continue
                trans = self._od_int(comm, 2)
                entries, fmt = [], "<"
                for s in range(1, self._od_int(mapping, 0) + 1):
                    e = self._od_int(mapping, s)
                    idx, sub = e >> 16, (e >> 8) & 0xFF
                    entries.append((idx, sub))
                    fmt += _FMT[self._od_obj(idx, sub).data_type]
                p = _Pdo(cob & 0x7FF, trans, tuple(entries), struct.Struct(fmt))
                if is_rx:
                    p.getters = self._rpdo_setters(entries)  # for an RPDO: (position, setter) pairs
                    self.rpdos[p.cob_id] = p
                else:
                    p.getters = tuple(self._getter(i, s) for i, s in entries)
                    p.encode = _tpdo_encoder(p.fmt.pack, p.getters)
                    self.tpdos.append(p)
        self._set_filter()

    def _set_filter(self) -> None:
        """Acceptance filter of the drive's CAN controller: NMT, SYNC, its SDO and RPDOs."""
        if hasattr(self.bus, "set_accept"):
            self.bus.set_accept({0x000, self.sync_cob, 0x600 + self.node_id, *self.rpdos})

    def _rpdo_setters(self, entries) -> tuple:
        """Setters for the mapped objects; mode and targets before the controlword (its edges act
        on them: the PDO is one set-point)."""
        def store(idx, sub):
            obj = self._od_obj(idx, sub)
            return lambda v: self.node.data_store.setdefault(idx, {}).__setitem__(sub, obj.encode_raw(v))

        out = []
        for k, (idx, sub) in enumerate(entries):
            if idx == 0x6040:
                fn = self._apply_controlword
            elif idx == 0x6060:
                fn = self._set_mode
            elif idx == 0x6071:
                fn = self._set_target_torque
            elif idx == 0x60FF:
                fn = self._set_target_velocity
            elif idx == 0x607A:
                fn = self._set_target_position
            else:
                fn = store(idx, sub)
            out.append((idx == 0x6040, k, fn))
        out.sort(key=lambda e: e[0])
        return tuple((k, fn) for _, k, fn in out)

    def _set_target_torque(self, v) -> None:
        self.target_torque = v

    def _set_target_velocity(self, v) -> None:
        self.target_velocity = v

    def _set_target_position(self, v) -> None:
        self.target_position = v

    def _apply_rpdo(self, p: _Pdo, data: bytes) -> None:
        if len(data) < p.fmt.size:
            self._emcy(0x8210, fault=False)  # PDO not processed due to length error
            return
        vals = p.fmt.unpack_from(data)
        for k, fn in p.getters:
            fn(vals[k])

    def _getter(self, idx, sub):
        g = {0x6041: self.statusword, 0x6064: self._pos_inc, 0x606C: self._vel_inc, 0x2100: self._vel16,
             0x6077: self._torque_pm, 0x6061: lambda: self.mode_display,
             0x60FD: lambda: self.digital_inputs, 0x603F: lambda: self.error_code}.get(idx)
        return g if g is not None else (lambda: self._od_int(idx, sub))

    def _send(self, cob: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False, check=False))
        except can.CanError:
            pass

    # ---- CiA 402 --------------------------------------------------------------------------------
    def statusword(self) -> int:
        sw = _SW[self.state] | 0x0200  # remote
        if self.state in _POWERED:
            sw |= 0x0010  # voltage enabled
        if self.target_reached:
            sw |= 0x0400
        if self.setpoint_ack:
            sw |= 0x1000
        if self.digital_inputs & 0x3:
            sw |= 0x0800  # internal limit active
        return sw

    def _set_mode(self, m: int) -> None:
        supported = self._od_int(0x6502)
        bit = {PP: 0x1, PV: 0x4, CSV: 0x100, CST: 0x200}.get(m, 0)
        if m == 0 or supported & bit:
            if m != self.mode:
                self.mode = m
                self.i_pos = 0.0
                self.x_goal = math.nan
                self.x_set = self.x
                self.v_set = self.v if m in (PV, PP, CSV) else 0.0
            self.mode_display = m

    def _apply_controlword(self, cw: int) -> None:
        prev = self.cw
        self.cw = cw
        s = self.state
        if s == FAULT:
            if cw & 0x80 and not prev & 0x80 and not self._fault_active():
                self.state = SOD
                self.error_code = 0
                self.error_register = 0
                self.network.send_message(0x80 + self.node_id, bytes(8))  # EMCY error reset
            return
        if s == FRA:
            return
        disable_voltage = not cw & 0x2
        quick_stop = (cw & 0x6) == 0x2
        shutdown = (cw & 0x87) == 0x06
        switch_on = (cw & 0x8F) == 0x07
        enable = (cw & 0x8F) == 0x0F
        if s == SOD:
            if shutdown:
                self.state = RTSO
        elif s == RTSO:
            if disable_voltage or quick_stop:
                self.state = SOD
            elif switch_on or (cw & 0x8F) == 0x0F:
                self.state = SO
        elif s == SO:
            if disable_voltage or quick_stop:
                self.state = SOD
            elif shutdown:
                self.state = RTSO
            elif enable:
                self._enter_oe()
        elif s == OE:
            if disable_voltage:
                self.state = SOD
            elif quick_stop:
                self.state = QSA
            elif shutdown:
                self.state = RTSO
            elif switch_on:
                self.state = SO
        elif s == QSA:
            if disable_voltage:
                self.state = SOD
            elif enable and self._od_int(0x605A) >= 5:
                self._enter_oe()
        if self.state != OE and s == OE:
            self.x_goal = math.nan
        if self.mode == PP and self.state == OE:
            new = cw & 0x10
            if new and not prev & 0x10:
                goal = self.target_position * self.unit_x
                if cw & 0x40:
                    base = self.x_goal if self.x_goal == self.x_goal else self.x
                    goal = base + self.target_position * self.unit_x
                if math.isnan(self.x_goal) or cw & 0x20 or self.target_reached:
                    self.x_goal = goal
                self.setpoint_ack = True
                self.target_reached = False
            elif not new:
                self.setpoint_ack = False

    def _enter_oe(self) -> None:
        self.state = OE
        self.i_pos = 0.0
        self.x_set = self.x
        self.v_set = 0.0 if self.is_lm else self.v
        self.F_cmd = 0.0

    def _fault_active(self) -> bool:
        return self.estop or self.inject_fault or bool(self.digital_inputs & 0x3 and self.is_lm
                                                         and self.runaway)

    def _emcy(self, code: int, fault: bool = True) -> None:
        self.error_code = code
        reg = 0x01 | {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0x80)
        self.error_register = reg
        self.errors.insert(0, code)
        del self.errors[4:]
        self.node.emcy.send(code, reg)
        if fault and self.state not in (FRA, FAULT):
            self.state = FRA

    # ---- per tick -------------------------------------------------------------------------------
    def process_rx(self, t: float) -> None:
        if self._cache_dirty:
            self._cache_dirty = False
            self._refresh_params()
        recv = self.bus.recv
        notify = self.network.notify
        while True:
            msg = recv(0)
            if msg is None:
                break
            cob = msg.arbitration_id
            if msg.is_error_frame:
                continue
            if cob == self.sync_cob and self.operational:
                self.t_sync = t
                self.sync_seen = True
                if self.pending:
                    for c, data in self.pending.items():
                        self._apply_rpdo(self.rpdos[c], data)
                    self.pending.clear()
                continue
            p = self.rpdos.get(cob) if self.operational else None
            if p is not None:
                if p.trans <= 240:
                    self.pending[cob] = msg.data
                else:
                    self._apply_rpdo(p, msg.data)
                continue
            notify(cob, msg.data, t)
        if self._cache_dirty:  # SDO writes in this batch
            self._cache_dirty = False
            self._refresh_params()
        # SYNC watchdog (0x2010 ms), armed by the first SYNC in OPERATIONAL
        wd = self.p_wd
        if (self.operational and self.t_sync is not None and wd > 0 and t - self.t_sync > wd + 1e-9
                and self.state not in (FRA, FAULT)):
            self._emcy(EMCY_COMM)
            self.t_sync = None

    def output(self, t: float, meas: dict) -> tuple[float, int, float]:
        """The actuator command for this tick: (F_lm N, robot_mode, omega_sw_cmd rad/s)."""
        out = self._output(t, meas)
        self.F_out = self.sign * out[0]  # what the power stage really applies (drive frame)
        return out

    def _output(self, t: float, meas: dict) -> tuple[float, int, float]:
        if self.estop and self.state not in (FRA, FAULT):
            self.digital_inputs |= 0x8
            self._emcy(EMCY_EXTERNAL)
        if self.inject_fault and self.state not in (FRA, FAULT):
            self._emcy(EMCY_OVERCURRENT)
        dt = self.dt
        s = self.state
        if s == FRA:  # fault reaction: LM power off at once, robot ramps on the quick-stop decel
            if self.is_lm or self.p_fr_opt == 0 or abs(self.v_set) < 1e-9:
                self.state = FAULT
                self.F_cmd = 0.0
                self.v_set = 0.0
                s = FAULT
            else:
                self.v_set = _ramp(self.v_set, 0.0, self._qs_dec() * dt)
                return 0.0, 1, self.sign * self.v_set
        if s == QSA:
            opt = self.p_qs_opt
            if self.is_lm and self.mode == CST:
                self.F_cmd = _ramp(self.F_cmd, 0.0, self._slope() * dt)
                done = self.F_cmd == 0.0
            else:
                dec = self._qs_dec() if opt in (2, 6) else self._dec()
                self.v_set = _ramp(self.v_set, 0.0, dec * dt)
                # stopped = set-point at zero *and* the axis at standstill (velocity window)
                done = self.v_set == 0.0 and abs(self.v) < 20 * self.unit_v * (100 if not self.is_lm else 1)
                if self.is_lm:
                    self.x_set += self.v_set * dt
                    self.F_cmd = self._pos_loop()
            if done and opt in (1, 2):
                self.state = SOD
            if self.is_lm:
                return self.sign * self.F_cmd + self.runaway, 0, 0.0
            return 0.0, 1, self.sign * self.v_set
        if s != OE:  # power stage off: also a runaway controller stops
            self.F_cmd = 0.0
            self.v_set = 0.0
            return 0.0, 0, 0.0
        halt = bool(self.cw & 0x100)
        m = self.mode
        if m == CST:
            lim = self.p_fmax
            goal = 0.0 if halt else self.target_torque * self.p_rated * 1e-3
            goal = max(-lim, min(lim, goal))
            self.F_cmd = _ramp(self.F_cmd, goal, self._slope() * dt)
            self.target_reached = self.F_cmd == goal
            if not self.is_lm:  # robot has no torque loop into the plant: CST 0 = released
                return 0.0, 0, 0.0
        elif m in (PV, CSV):
            goal = 0.0 if halt else self.target_velocity * self.unit_v
            if m == CSV and not halt:
                self.v_set = goal
            else:
                rate = self._acc() if abs(goal) > abs(self.v_set) else self._dec()
                self.v_set = _ramp(self.v_set, goal, rate * dt)
            self.target_reached = self.v_set == goal
            if self.is_lm:
                self.F_cmd = self._limit(self.p_kv * (self.v_set - self.v))
        elif m == PP:
            self._profile_step(halt)
            if self.is_lm:
                self.F_cmd = self._pos_loop()
            else:
                w = self.v_set + self.p_kp * (self.x_set - self.x)
                vmax = 2.0 * self.p_vprof
                return 0.0, 1, self.sign * max(-vmax, min(vmax, w))
        else:
            return (self.runaway if self.is_lm else 0.0), 0, 0.0
        if self.is_lm:
            return self.sign * self.F_cmd + self.runaway, 0, 0.0
        return 0.0, 1, self.sign * self.v_set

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
        if self.is_lm:
            di = self.digital_inputs & ~0x3
            if x >= self.p_lim_hi:
                di |= 0x2
            elif x <= self.p_lim_lo:
                di |= 0x1
            if di & 0x3 and not self.digital_inputs & 0x3 and self.state in (OE, QSA):
                self.digital_inputs = di
                self._emcy(EMCY_REF_LIMIT)
            self.digital_inputs = di
        if not self.operational:
            if self.hb_period > 0 and t - self.t_hb >= self.hb_period - 1e-9:
                self.t_hb = t
                self.network.send_message(0x700 + self.node_id, bytes([self.node.nmt._state]))
            return
        send = self._send
        if self.sync_seen:
            self.sync_seen = False
            for p in self.tpdos:
                if p.trans == 0 or p.trans > 240:
                    continue
                p.n += 1
                if p.n >= p.trans:
                    p.n = 0
                    send(p.cob_id, p.encode())
        for p in self.tpdos:
            if p.trans >= 254:
                data = p.encode()
                if data != p.last:
                    p.last = data
                    send(p.cob_id, data)
        if self.hb_period > 0 and t - self.t_hb >= self.hb_period - 1e-9:
            self.t_hb = t
            send(0x700 + self.node_id, bytes([self.node.nmt._state]))

    # ---- helpers --------------------------------------------------------------------------------
    def _rated(self) -> float:
        return self.p_rated  # 0x6076: mN -> N or mNm -> Nm

    def _slope(self) -> float:
        return self.p_slope  # 0x6087: per mille/s -> SI/s

    def _acc(self) -> float:
        return self.p_acc

    def _dec(self) -> float:
        return self.p_dec

    def _qs_dec(self) -> float:
        return self.p_qsdec

    def _limit(self, F: float) -> float:
        lim = self.p_fmax
        return -lim if F < -lim else (lim if F > lim else F)

    def _pos_loop(self) -> float:
        """PID position loop of the linear motor (0x2000 Kp, 0x2001 Kd, 0x2003 Ki, anti-windup)."""
        err = self.x_set - self.x
        if self.p_ki:
            lim = self.p_fmax
            i = self.i_pos + self.p_ki * err * self.dt
            self.i_pos = -lim if i < -lim else (lim if i > lim else i)
        return self._limit(self.p_kp * err + self.p_kd * (self.v_set - self.v) + self.i_pos)

    def _profile_step(self, halt: bool) -> None:
        """Trapezoidal profile of x_set towards x_goal (profile position mode)."""
        dt = self.dt
        if math.isnan(self.x_set):
            self.x_set = self.x
        goal = self.x_goal
        if halt or math.isnan(goal):
            self.v_set = _ramp(self.v_set, 0.0, self._dec() * dt)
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
            v = _ramp(v, want, rate * dt)
            self.v_set = v
            self.x_set += v * dt
            if (goal - self.x_set) * d < 0:
                self.x_set, self.v_set = goal, 0.0
        self.target_reached = self.x_set == goal and abs(self.x - goal) < 20 * self.unit_x

    def _pos_inc(self) -> int:
        return _sat32(round(self.x / self.unit_x))

    def _vel_inc(self) -> int:
        return _sat32(round(self.v / self.unit_v))

    def _vel16(self) -> int:
        v = round(self.v / (10.0 * self.unit_v))
        return -32768 if v < -32768 else (32767 if v > 32767 else v)

    def _torque_pm(self) -> int:
        r = self._rated()
        v = round((self.F_out if self.is_lm else self.F_cmd) / r * 1000.0) if r else 0
        return max(-32768, min(32767, v))


def _ramp(v: float, goal: float, step: float) -> float:
    if v < goal:
        return goal if goal - v <= step else v + step
    return goal if v - goal <= step else v - step


def _sat32(v: int) -> int:
    return -0x80000000 if v < -0x80000000 else (0x7FFFFFFF if v > 0x7FFFFFFF else v)
