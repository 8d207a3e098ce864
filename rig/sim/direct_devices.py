"""The devices of the signal-level simulated rig (``rig.sim.direct``): the rig's device clients and
the emulated devices exchange decoded values, no frames and no bytes.

Each client has the attributes and methods of its protocol driver that the rig reads and commands
(`rig.ecu.EcuClient`, `rig.cia402.Cia402Drive`, `rig.loadcell.LoadcellClient`), so `rig.rig.Rig`'s
tick, safe-state and reading code runs unchanged on top. What the protocol would round is rounded
here the same way: CAN signals to their DBC scale and raw range, drive values to their increments
(position, velocity, per mille of rated force), the load cell to its 1 mN. The device behaviour is the
emulators' own (`EcuEmulator`'s override/assist state machine, the CiA 402 emulators' state machine,
modes, loops and faults); what a value does in a tick is taken over at the same point of the tick
as the protocol's (after the scheduled faults, before the physics), and sensor values reach the
client when their frames would: after the tick (ECU, drives) or one tick later (the serial link).
"""

from __future__ import annotations

import math

import canopen
import numpy as np
from canopen.emcy import EmcyError
from numba import njit

from epsrig.errors import EpsrigError
from rig import loadcell_protocol as P
from rig.cia402 import Cia402Drive
from rig.cia402_states import (
    CW_FAULT_RESET,
    CW_IMMEDIATE,
    CW_NEW_SETPOINT,
    FAULT,
    MODE_NAMES,
    NMT_OPERATIONAL,
    OE,
    PP,
    controlword_towards,
    state_of,
)
from rig.ecu import EcuClient, RigFault
from rig.sim.drives.linear_motor import LinearMotorEmulator
from rig.sim.drives.steering_robot import SteeringRobotEmulator
from rig.sim.loadcell_emulator import LoadcellAmplifier
from rig.sim.sensors import MEAS_NAMES

_TWO_PI = 2.0 * math.pi
ST_OVERLOAD = P.ST_OVERLOAD
#: positions in the plant's measured-value list (`rig.sim.plant.Plant.measured`)
K_T_SEN, K_T_EM, K_OMEGA_ROT, K_PHI_ROT, K_TEMP, K_F_R, K_X_R, K_DELTA_SW, K_OMEGA_SW = (
    MEAS_NAMES.index(n) for n in ("T_sen", "T_em", "omega_rot", "phi_rot", "temp", "F_r", "x_r", "delta_sw",
                                  "omega_sw"))


def _limits(signal) -> tuple[float, float, int, int]:
    """A DBC signal's offset, scale and raw range (lo, hi)."""
    n = signal.length
    lo = -(1 << (n - 1)) if signal.is_signed else 0
    hi = (1 << (n - 1)) - 1 if signal.is_signed else (1 << n) - 1
    return float(signal.offset), float(signal.scale), lo, hi


def quantiser(signal):
    """The physical value a DBC signal carries for a value v: rounded to the scale, saturated to
    the raw range, as `rig.e2e.FrameCodec` encodes and decodes it."""
    offset, scale, lo, hi = _limits(signal)

    def q(v: float) -> float:
        r = round((v - offset) / scale)
        r = lo if r < lo else (hi if r > hi else r)
        return r * scale + offset
    return q


@njit(cache=True)
def _quantise_sensors(meas, q, out):
    """The ECU's sensor values of one tick as its frames carry them (`quantiser` of each signal, the
    rotor angle split into angle and turns as `rig.sim.ecu_emulator.wrap_phi` does): meas in
    ``MEAS_NAMES`` order, q the (offset, scale, lo, hi) rows of T_sen, T_em, omega_rot,
    phi_rot_wrapped, phi_rot_turns, temp; out (6) = T_sen, T_em, omega_rot, phi_rot, temp, and the
    turns as the frame carries them."""
    phi = meas[K_PHI_ROT]
    turns = math.floor(phi / _TWO_PI)
    wrapped = phi - turns * _TWO_PI
    if wrapped >= _TWO_PI - 4.8e-5:  # rounds up to 2*pi: carry into the turn count
        wrapped, turns = 0.0, turns + 1
    v = (meas[K_T_SEN], meas[K_T_EM], meas[K_OMEGA_ROT], wrapped, turns - 0.0, meas[K_TEMP])
    for k in range(6):
        offset, scale = q[k, 0], q[k, 1]
        i = round((v[k] - offset) / scale)
        i = int(q[k, 2]) if i < q[k, 2] else (int(q[k, 3]) if i > q[k, 3] else i)
        out[k] = i * scale + offset
    out[3] = _TWO_PI * out[4] + out[3]
    out[4], out[5] = out[5], out[4]


def _no_frames(msg) -> None:
    raise AssertionError("the signal-level rig sends no frames")


def _signals(codec) -> dict:
    return {s.name: s for s in codec.message.signals}


class DirectEcu(EcuClient):
    """The ECU client (`EcuClient`'s values and override clamp) on the emulated ECU (`EcuEmulator`
    with no bus): the override command goes to its state machine every ``override_period``, the
    sensor values come back DBC-rounded."""

    def __init__(self, emu, cfg, dbc_path, clock, faults: list):
        super().__init__(None, cfg, dbc_path, clock, tx=_no_frames, faults=faults)
        self.emu = emu
        s1, s2 = _signals(emu.c_s1), _signals(emu.c_s2)
        self._q_T = quantiser(_signals(emu.c_ov)["T_override"])
        sensors = (s1["T_sen"], s1["T_em"], s1["omega_rot"], s2["phi_rot_wrapped"], s2["phi_rot_turns"], s2["temp"])
        self._q = np.array([_limits(s) for s in sensors], dtype=np.float64)
        self._q_out = np.zeros(6)
        self._period = float(cfg.override_period)
        # the override command sent this tick (enable, T_override as the frame carries it), if any
        self._cmd_due, self._cmd_enable, self._cmd_T = False, False, 0.0

    def transmit(self, t: float) -> None:
        if t < self._t_next_tx - 1e-9:
            return
        self._t_next_tx = t + self._period
        self._cmd_due, self._cmd_enable, self._cmd_T = True, self.enable, self._q_T(self.T_override)
        self.stats["tx"] += 1

    def take_over(self, t: float) -> None:
        """The ECU acts on the command of this tick (what its receive path does with a valid frame)."""
        if self._cmd_due:
            self._cmd_due = False
            if not self.emu.silent:
                self.emu.accept(t, self._cmd_enable, self._cmd_T)

    def receive(self, t: float, meas: np.ndarray) -> None:
        """The values of the sensor frames (and the 10 ms status) the ECU sends at the end of a tick;
        `meas` is the plant's measured-value array (``MEAS_NAMES`` order)."""
        emu = self.emu
        if emu.silent:
            return
        out = self._q_out
        _quantise_sensors(meas, self._q, out)
        self.T_sen, self.T_em, self.omega_rot, self.phi_rot, self.temp, _ = out.tolist()
        self.t_s1 = self.t_s2 = t
        if t >= emu.t_next_status - 1e-9:
            emu.t_next_status = t + emu.status_period
            self.override_state = emu.state
            self.fault_bits = emu.fault_bits(t)
            self.t_status = t


class _NoFrames:
    """A drive emulator that sends nothing: its actual values are read by the client after each tick
    and its emergency messages go to `on_emcy` (code, error register)."""

    on_emcy = None

    def _transmit(self, t: float) -> None:
        """No TPDOs, no heartbeat: the client reads the values."""

    def _emcy(self, code: int) -> None:
        self.error_code = code
        reg = 0x01 | {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0x80)
        self.error_register = reg
        if self.on_emcy is not None:
            self.on_emcy(code, reg)


class DirectLinearMotor(_NoFrames, LinearMotorEmulator):
    pass


class DirectSteeringRobot(_NoFrames, SteeringRobotEmulator):
    pass


class DirectDrive(Cia402Drive):
    """The CiA 402 client on an emulated drive: the driver's command and supervision logic (wanted
    state -> controlword per tick, fault messages from the state, EMCY and limit switches), the
    set-points and actual values in drive increments written to / read from the drive's objects."""

    def __init__(self, name: str, kind: str, emu, cfg, eds_path, clock, faults: list):
        super().__init__(name, kind, canopen.Network(), cfg, eds_path, clock, faults)
        self.emu = emu
        emu.on_emcy = self._emcy
        self._set = [emu.rpdo_setter(i, 0) for i in (0x607A, 0x6040, 0x6060, 0x6071 if self.is_lm else 0x60FF)]
        g = emu.tpdo_getter
        self._get = (g(0x6041, 0), g(0x6064, 0), g(0x6077 if self.is_lm else 0x2100, 0), g(0x606C, 0),
                     g(0x60FD, 0))
        self._pending: tuple | None = None
        self._last: tuple | None = None
        self._x_key: float | None = None
        self._x_inc = 0
        self._n_sync = 0
        self._hb_due = float(cfg.heartbeat_period) - 1e-9  # a heartbeat is due this much after the last
        # increments -> SI: the protocol driver's factors
        k = self.si_factors()
        self._k = (k.position, k.position_offset, k.torque if self.is_lm else k.velocity16, k.velocity)

    def _emcy(self, code: int, register: int) -> None:
        self._on_emcy(EmcyError(code, register, b"", self.clock.now()))

    def configure(self, wait_until) -> None:
        """The drive parameters, mode and state machine to OPERATION ENABLED (what the protocol
        driver writes over SDO, written to the drive's object dictionary)."""
        cfg, emu = self.cfg, self.emu
        who = f"{self.name} (node {cfg.node_id})"
        od = emu.node.sdo
        uv = cfg.velocity_unit
        writes = {0x1017: int(round(cfg.heartbeat_period * 1000)), 0x6076: int(round(cfg.rated_torque * 1000)),
                  0x6072: min(0xFFFF, int(round(cfg.max_torque / cfg.rated_torque * 1000))),
                  0x6081: int(round(cfg.profile_velocity / uv)), 0x6083: int(round(cfg.profile_acceleration / uv)),
                  0x6084: int(round(cfg.profile_acceleration / uv)),
                  0x6085: int(round(cfg.quick_stop_deceleration / uv)), 0x605A: int(cfg.quick_stop_option)}
        if 0x2010 in emu.od:
            writes[0x2010] = int(round(cfg.sync_watchdog * 1000))
        if self.is_lm:
            writes[0x6087] = int(round(cfg.force_slope / cfg.rated_torque * 1000))
        for idx, v in writes.items():
            od[idx].raw = v
        emu.process_rx(self.clock.now())  # the drive re-reads its parameters
        self._set[2](self.mode)
        if emu.mode_display != self.mode:
            raise EpsrigError(f"{who}: mode of operation {MODE_NAMES[self.mode]} not confirmed")
        for _ in range(8):
            st = state_of(emu.statusword())
            if st == OE:
                break
            self._set[1](self._towards_oe(st))
        self._set_statusword(emu.statusword())
        if self.state != OE:
            raise EpsrigError(f"{who}: start-up failed: state {self.state}")
        self.configured = True
        self.nmt_state = NMT_OPERATIONAL
        self.t_heartbeat = self.clock.now()

    def _towards_oe(self, st: str) -> int:
        return CW_FAULT_RESET if st == FAULT else controlword_towards(st, OE)

    def transmit(self, t: float) -> None:
        """The set-points of this tick, taken over by the drive at the tick (on change, and every
        50 ms as the protocol driver refreshes its RPDOs)."""
        if not self.configured:
            return
        cw = self._controlword()
        if self.mode == PP and self._pp_toggle:
            cw |= CW_NEW_SETPOINT | CW_IMMEDIATE
            self._pp_toggle = False
        x = self.target_position
        if x != self._x_key:  # the position set-point changes rarely: its increments are kept
            self._x_key, self._x_inc = x, self._from_pos(x)
        vals = (self._x_inc, cw, self.mode, self.cyclic_target())
        refresh = t >= self._t_refresh
        if refresh:
            self._t_refresh = t + 0.05
        if refresh or vals != self._last:
            self._last = vals
            self._pending = vals

    def take_over(self) -> None:
        """The drive takes over the set-points sent this tick, in the RPDO's order."""
        p = self._pending
        if p is not None:
            self._pending = None
            position, controlword, mode, cyclic = self._set
            position(p[0])
            controlword(p[1])
            mode(p[2])
            cyclic(p[3])

    def receive(self, t: float) -> None:
        """The actual values the drive's TPDOs carry after the tick (TPDO1 every tick, TPDO2 every
        10th), and its heartbeat."""
        k_x, x0, k_2, k_v = self._k
        g_sw, g_x, g_2, g_v, g_di = self._get
        sw = g_sw()
        if sw != self.statusword:
            self._set_statusword(sw)
        self.position = g_x() * k_x + x0
        if self.is_lm:
            self.torque = g_2() * k_2
        else:
            self.velocity = g_2() * k_2
        self.t_tpdo[1] = t
        n = self._n_sync + 1
        self._n_sync = n
        if n >= 10:
            self._n_sync = 0
            if self.is_lm:
                self.velocity = g_v() * k_v
            di = g_di()
            if di != self.digital_inputs:
                self._set_inputs(di)
            self.t_tpdo[2] = t
        if t - self.t_heartbeat >= self._hb_due:
            self.t_heartbeat = t


class DirectLoadcell(LoadcellAmplifier):
    """The load-cell client and its amplifier in one: the amplifier's tare, rate, overload bit and
    dropout (`LoadcellAmplifier`); a sample, rounded to the DATA frame's 1 mN, reaches the client one
    tick after it was taken, as over the serial link."""

    port_path = "(signal-level)"

    def __init__(self, cfg, overload: float, clock, faults: list):
        super().__init__(overload)
        self.cfg, self.clock, self.faults = cfg, clock, faults
        self.raw = None
        self.F_r = math.nan
        self.status = 0
        self.t_update = -math.inf
        self.stats = {"frames": 0, "lost_samples": 0, "garbage_bytes": 0, "crc_errors": 0, "overload": 0}
        self._sent: list[tuple[int, float, int]] = []  # the samples of the last tick

    def open(self) -> None:
        """Nothing to open."""

    def close(self) -> None:
        """Nothing held."""

    def start(self, wait_until) -> None:
        cfg = self.cfg
        r = int(round(cfg.rate))
        if not (1 <= r <= 2000 and r * P.DATA_FRAME_BYTES * 10 <= cfg.baudrate):
            raise EpsrigError("loadcell: SET_RATE refused (code 2); check loadcell.rate / baudrate")
        self.rate = float(r)
        self.streaming, self.n_due = True, 0.0
        if cfg.tare_on_start:
            n = cfg.tare_samples
            self.tare_n, self.tare_acc = n, []
            wait_until(lambda: bool(self.status & P.ST_TARED) and not self.status & P.ST_TARING,
                       max(cfg.command_timeout, 4 * n / cfg.rate), "loadcell: tare did not complete")

    def transmit(self, t: float, F_meas: float, dt: float) -> None:
        if not self.dropout:
            self._sent += self.samples(F_meas, dt)

    def poll(self, t: float) -> int:
        """The samples sent during the previous tick arrive now."""
        due = self._sent
        n = len(due)
        if not n:
            return 0
        scale = self.cfg.scale
        for _seq, F, status in due:
            mN = round(F * 1000.0)
            mN = -0x80000000 if mN < -0x80000000 else (0x7FFFFFFF if mN > 0x7FFFFFFF else mN)
            self.F_r = mN * 1e-3 * scale
            if status & ST_OVERLOAD and not self.status & ST_OVERLOAD:
                self.stats["overload"] += 1
                self.faults.append(RigFault(self.clock.now(), "loadcell", "overload", "amplifier reports overload"))
            self.status = status
        self.t_update = t
        self.stats["frames"] += n
        due.clear()
        return n
