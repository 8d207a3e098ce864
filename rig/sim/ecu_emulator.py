"""Emulated series EPS ECU on a python-can bus (frames as in ``config/eps_ecu.dbc``).

Per 1 ms tick (driven by ``rig.sim.world.World``):

* ``process_rx(t)``: every ``EPS_OverrideCmd`` frame is checked: DLC 8, E2E CRC (``rig.e2e``,
  DataID from the DBC) and alive counter (a repeated counter is rejected).  Rejected frames are
  counted (``RejectedFrames``) and flag ``Flt_CrcError`` / ``Flt_CounterError`` for 100 ms.
  Frames with other ids are counted as unknown and ignored.
* ``demand(t, meas)``: the motor torque the ECU asks its motor for (Nm, motor side):

  - **assist** (``OverrideState`` 0): the simple boost law
    ``T_em = assist_gain * (i_pi / i_APA) * dz(T_sen)`` with ``dz`` a dead zone of
    ``assist_deadband`` (``[emulation]`` in the rig config), saturated at ``T_em_max``;
  - **override** (1): the last valid ``T_override`` (clipped to ``T_em_max``, ``Flt_TorqueClipped``);
  - **ramp-out** (2): after the PC releases the override, or when no valid override frame came
    for ``ecu.override_timeout`` (10 ms; ``Flt_OverrideTimeout``), the override torque ramps to
    zero at ``override_ramp`` (Nm/s) while the assist law fades in; then back to assist.

* ``transmit(t, meas)``: ``EPS_Sensors1`` / ``EPS_Sensors2`` every tick from the plant's
  *measured* values (``Plant.measure()``), ``EPS_Status`` every 10 ms; alive counters + CRC.

Fault injection (``rig.sim.faults``): ``silent`` (no frames out, none processed: a dead ECU or a
broken CAN cable) and ``bad_crc`` (the ECU's frames carry a wrong CRC: a corrupting gateway).
"""

from __future__ import annotations

import math

import can

from rig.can_frame import data_frame
from rig.e2e import CounterCheck, FrameCodec, codecs_from_dbc, e2e_check, e2e_protect

ASSIST, OVERRIDE, RAMP_OUT, FAULT = 0, 1, 2, 3
_TWO_PI = 2.0 * math.pi


def wrap_phi(phi: float) -> tuple[float, int]:
    """Rotor angle (rad) -> (angle within the turn, turns), as the sensor frame carries it."""
    turns = math.floor(phi / _TWO_PI)
    wrapped = phi - turns * _TWO_PI
    if wrapped >= _TWO_PI - 4.8e-5:  # rounds up to 2*pi: carry into the turn count
        wrapped, turns = 0.0, turns + 1
    return wrapped, turns


class EcuEmulator:
    def __init__(self, bus: can.BusABC, dbc_path, ecu_cfg, emu_cfg, i_pi: float, i_APA: float,
                 T_em_max: float):
        self.bus = bus
        codecs = codecs_from_dbc(dbc_path)
        self.c_s1: FrameCodec = codecs[ecu_cfg.msg_sensors[0]]
        self.c_s2: FrameCodec = codecs[ecu_cfg.msg_sensors[1]]
        self.c_ov: FrameCodec = codecs[ecu_cfg.msg_override]
        self.c_st: FrameCodec = codecs[ecu_cfg.msg_status]
        self.id_ov = self.c_ov.frame_id
        ov = self.c_ov.index
        self._i_counter, self._i_enable, self._i_T = ov["AliveCounter"], ov["OverrideEnable"], ov["T_override"]
        self.timeout = float(ecu_cfg.override_timeout)
        self.status_period = (self.c_st.message.cycle_time or 10) * 1e-3
        self.ratio = i_pi / i_APA
        self.gain = float(emu_cfg.assist_gain)
        self.deadband = float(emu_cfg.assist_deadband)
        self.ramp = float(emu_cfg.override_ramp)
        self.T_em_max = float(min(T_em_max, ecu_cfg.T_em_max))
        # state
        self.state = ASSIST
        self.T_req = 0.0  # last valid override torque
        self.T_hold = 0.0  # override torque being ramped out
        self.T_ramp = 0.0
        self.t_valid = -math.inf
        self.counter_rx = CounterCheck()
        self.rejected = 0
        self.unknown = 0
        self.t_crc_err = -math.inf
        self.t_cnt_err = -math.inf
        self.t_timeout = -math.inf
        self.t_clipped = -math.inf
        self.tx_counter = [0, 0, 0]
        self.t_next_status = 0.0
        self.T_em_demand = 0.0
        # fault injection flags
        self.silent = False
        self.bad_crc = False

    # --------------------------------------------------------------------------------------------
    def process_rx(self, t: float) -> None:
        recv = self.bus.recv
        codec = self.c_ov
        while True:
            msg = recv(0)
            if msg is None:
                return
            if self.silent:
                continue
            if msg.arbitration_id != self.id_ov or msg.is_error_frame or msg.is_remote_frame:
                self.unknown += 1
                continue
            data = msg.data
            if len(data) != 8 or not e2e_check(data, codec.data_id):
                self.rejected += 1
                self.t_crc_err = t
                continue
            v = codec.decode(data)
            if not self.counter_rx.accept(v[self._i_counter]):
                self.rejected += 1
                self.t_cnt_err = t
                continue
            self.accept(t, bool(v[self._i_enable]), float(v[self._i_T]))

    def accept(self, t: float, enable: bool, T: float) -> None:
        """A valid override command (enable, T_override in Nm) received at t."""
        self.t_valid = t
        if abs(T) > self.T_em_max:
            T = math.copysign(self.T_em_max, T)
            self.t_clipped = t
        if enable:
            self.state = OVERRIDE
            self.T_req = T
        elif self.state == OVERRIDE:
            self._ramp_out()

    def _ramp_out(self) -> None:
        self.state = RAMP_OUT
        self.T_hold = self.T_req
        self.T_ramp = self.T_req

    def assist(self, T_sen: float) -> float:
        """The simple assist law (module docstring)."""
        if not T_sen == T_sen:  # NaN
            return 0.0
        a = abs(T_sen) - self.deadband
        if a <= 0.0:
            return 0.0
        T = self.gain * self.ratio * math.copysign(a, T_sen)
        m = self.T_em_max
        return m if T > m else (-m if T < -m else T)

    def demand(self, t: float, T_sen: float, dt: float) -> float:
        if self.silent:  # a dead ECU drives no torque
            self.T_em_demand = 0.0
            return 0.0
        if self.state == OVERRIDE and t - self.t_valid > self.timeout + 1e-9:
            self.t_timeout = t
            self._ramp_out()
        if self.state == OVERRIDE:
            T = self.T_req
        elif self.state == RAMP_OUT:
            step = self.ramp * dt
            r = self.T_ramp
            r = 0.0 if abs(r) <= step else r - math.copysign(step, r)
            self.T_ramp = r
            w = abs(r) / abs(self.T_hold) if self.T_hold else 0.0
            T = r + (1.0 - w) * self.assist(T_sen)
            if r == 0.0:
                self.state = ASSIST
        else:
            T = self.assist(T_sen)
        self.T_em_demand = T
        return T

    # --------------------------------------------------------------------------------------------
    def fault_bits(self, t: float) -> int:
        bits = 0
        if t - self.t_timeout < 0.1:
            bits |= 1
        if t - self.t_crc_err < 0.1:
            bits |= 2
        if t - self.t_cnt_err < 0.1:
            bits |= 4
        if t - self.t_clipped < 0.1:
            bits |= 8
        return bits

    def _send(self, codec: FrameCodec, k: int, data: bytearray) -> None:
        c = self.tx_counter[k]
        self.tx_counter[k] = (c + 1) & 0x0F
        e2e_protect(data, c, codec.data_id)
        if self.bad_crc:
            data[0] ^= 0x5A
        try:
            self.bus.send(data_frame(codec.frame_id, data))
        except can.CanError:
            pass

    def transmit(self, t: float, meas: dict) -> None:
        if self.silent:
            return
        wrapped, turns = wrap_phi(meas["phi_rot"])
        self._send(self.c_s1, 0, self.c_s1.encode(0, 0, meas["T_sen"], meas["T_em"], meas["omega_rot"]))
        self._send(self.c_s2, 1, self.c_s2.encode(0, 0, wrapped, turns, meas["temp"]))
        if t >= self.t_next_status - 1e-9:
            self.t_next_status = t + self.status_period
            bits = self.fault_bits(t)
            f = [(bits >> i) & 1 for i in range(7)]
            self._send(self.c_st, 2, self.c_st.encode(0, 0, self.state, *f, self.rejected & 0xFFFF,
                                                      self.T_em_max))
