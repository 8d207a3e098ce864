"""CiA 402 drive client over canopen, built on ``canopen.profiles.p402.BaseNode402``.

Start-up (``configure``; blocking, SDO):

1. NMT *reset communication*, wait for the boot-up message (``state_timeout``);
2. check the device type (0x1000 = CiA 402 drive) and the supported modes (0x6502);
3. write heartbeat producer time (0x1017), SYNC watchdog (0x2010, manufacturer object, if the
   EDS has it), rated/max torque, profile velocity/acceleration, quick-stop deceleration and option;
4. PDO mapping via canopen's ``PdoMap`` (SDO writes of 0x1400../0x1600../0x1800../0x1A00..):
   RPDO1 = controlword + mode + cyclic target (force: 0x6071, robot: 0x60FF), RPDO2 = target
   position + profile velocity; TPDO1/2 = statusword, position, velocity, torque, mode display,
   digital inputs; all synchronous (taken over / sampled at every SYNC);
5. mode of operation and the CiA 402 state machine to OPERATION ENABLED with ``BaseNode402``'s
   ``op_mode`` / ``state`` setters (their SDO fallback, because the PDOs are not running yet);
6. NMT *start* -> OPERATIONAL; from then on everything is cyclic.

Cyclic (``transmit`` every tick, ``on_tpdo*`` as frames arrive): RPDOs are packed with ``struct``
from the configured map and sent directly (no SDO, no canopen per-variable encoding in the loop);
TPDOs are decoded with ``struct`` and also update ``BaseNode402.tpdo_values`` so canopen's
``state`` / ``statusword`` properties stay valid.  The controlword is derived every tick from the
wanted state (enabled / disabled / quick stop / fault reset) and the last statusword, so a drive
that drops out of OPERATION ENABLED is not silently re-enabled: after a FAULT only an explicit
``fault_reset()`` clears it.

Supervision: heartbeat consumer (``t_heartbeat``, NMT state of every heartbeat; a drive that
leaves OPERATIONAL is a fault), EMCY consumer (canopen's ``EmcyConsumer`` callback: every EMCY
with a non-zero code is a fault message with code and description), state FAULT, and failing
sends (bus-off).  SYNC is produced by the rig (one per tick, ``Rig.advance``).
"""

from __future__ import annotations

import logging
import math
import struct
from typing import NamedTuple

import can
from canopen.profiles.p402 import BaseNode402

from epsrig.errors import EpsrigError
from rig.can_frame import data_frame
from rig.cia402_states import (
    CST,
    CSV,
    CW_DISABLE_VOLTAGE,
    CW_FAULT_RESET,
    CW_IMMEDIATE,
    CW_NEW_SETPOINT,
    CW_QUICK_STOP,
    FAULT,
    FRA,
    MODE_NAMES,
    NMT_BOOT_UP,
    NMT_OPERATIONAL,
    NOT_READY,
    OE,
    PP,
    PV,
    QSA,
    SO,
    UNKNOWN,
    controlword_towards,
    state_of,
    supported_bit,
)
from rig.ecu import RigFault

__all__ = ["CSV", "CST", "PP", "PV", "Cia402Drive", "pdo_layout", "state_of"]

log = logging.getLogger("rig.cia402")


class SiFactors(NamedTuple):
    """SI per drive increment in the rig frame: position (m or rad per increment, then the offset),
    velocity (0x606C; 0x2100 counts ten of its increments), torque (per mille of rated force)."""

    position: float
    position_offset: float
    velocity: float
    velocity16: float
    torque: float


# the PDO layout this driver configures: (pdo number, [(index, subindex, struct code)], sync type)
def pdo_layout(kind: str) -> tuple[list, list]:
    if kind == "linear_motor":
        rpdo = [(1, [(0x6040, 0, "H"), (0x6060, 0, "b"), (0x6071, 0, "h")], 1),
                (2, [(0x607A, 0, "i"), (0x6081, 0, "I")], 1)]
        tpdo = [(1, [(0x6041, 0, "H"), (0x6064, 0, "i"), (0x6077, 0, "h")], 1),
                (2, [(0x606C, 0, "i"), (0x60FD, 0, "I")], 10)]  # velocity + inputs every 10th SYNC
    else:
        rpdo = [(1, [(0x6040, 0, "H"), (0x6060, 0, "b"), (0x60FF, 0, "i")], 1),
                (2, [(0x607A, 0, "i"), (0x6081, 0, "I")], 1)]
        # one frame per SYNC: statusword, position and the 16-bit velocity (0x2100, 10 increments)
        tpdo = [(1, [(0x6041, 0, "H"), (0x6064, 0, "i"), (0x2100, 0, "h")], 1),
                (2, [(0x606C, 0, "i"), (0x60FD, 0, "I")], 10)]
    return rpdo, tpdo


class Cia402Drive:
    """Client of one CiA 402 drive. `kind`: 'linear_motor' (force) or 'steering_robot' (speed)."""

    def __init__(self, name: str, kind: str, network, cfg, eds_path, clock, faults: list,
                 tx=None):
        self.name, self.kind, self.cfg, self.clock = name, kind, cfg, clock
        self.is_lm = kind == "linear_motor"
        # the device as a fault line names it: "linear motor drive (node 2)"
        self.who = f"{name.replace('_', ' ')} drive (node {cfg.node_id})"
        self.network = network
        self.node = BaseNode402(cfg.node_id, str(eds_path))
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = float(cfg.sdo_timeout)
        self.faults = faults
        self._tx = tx
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        self.booted = False
        self.t_heartbeat = -math.inf
        self.nmt_state = None
        self.emcy_log: list = []
        self.external_error = False
        self.configured = False
        self.rpdo_layout, self.tpdo_layout = pdo_layout(kind)
        nid = cfg.node_id
        self.rpdo_cob = {n: (0x100 + 0x100 * n) + nid for n, _, _ in self.rpdo_layout}
        self.tpdo_cob = {n: (0x080 + 0x100 * n) + nid for n, _, _ in self.tpdo_layout}
        self._rfmt = {n: struct.Struct("<" + "".join(c for _, _, c in e)) for n, e, _ in self.rpdo_layout}
        self._tfmt = {n: struct.Struct("<" + "".join(c for _, _, c in e)) for n, e, _ in self.tpdo_layout}
        # cyclic values (drive units decoded to SI in the rig frame)
        self.statusword: int | None = None
        self.mode_display = 0
        self.position = math.nan
        self.velocity = math.nan
        self.torque = math.nan
        self.digital_inputs = 0
        self.t_tpdo = {n: -math.inf for n in self.tpdo_cob}
        self._cyclic = tuple(n for n, _, trans in self.tpdo_layout if trans == 1)
        self.stats = {"tpdo": 0, "tpdo_errors": 0, "tx": 0, "tx_errors": 0, "emcy": 0}
        # wanted
        self.want_enabled = True
        self.want_quick_stop = False
        self._fault_reset = 0
        self.mode = CST if self.is_lm else PV
        self.target = 0.0  # SI: force (N) or speed (rad/s)
        self.target_position = 0.0
        self._pp_toggle = False
        self._last_r: dict[int, bytes] = {}
        self._r2_key = None
        self._r2 = b""
        self._t_refresh = -math.inf
        self._reported: set[str] = set()
        self._sw_prev_state = None
        self._state = UNKNOWN

    # ---- unit conversion ------------------------------------------------------------------------
    def _to_pos(self, inc: int) -> float:
        return self.cfg.direction * inc * self.cfg.position_unit + self.cfg.position_offset

    def _from_pos(self, x: float) -> int:
        return int(round(self.cfg.direction * (x - self.cfg.position_offset) / self.cfg.position_unit))

    # ---- callbacks ------------------------------------------------------------------------------
    def _fault(self, kind: str, detail: str, once_key: str | None = None) -> None:
        if once_key is not None:
            if once_key in self._reported:
                return
            self._reported.add(once_key)
        t = self.clock.now()
        if kind != "emcy":  # an EMCY line names its device after the code (`_on_emcy`)
            detail = f"{self.who}: {detail}"
        log.warning("%s", detail)
        self.faults.append(RigFault(t, self.name, kind, detail))

    def _on_heartbeat(self, state: int) -> None:
        self.t_heartbeat = self.clock.now()
        if state == NMT_BOOT_UP:
            self.booted = True
        if self.configured and state != NMT_OPERATIONAL and self.nmt_state == NMT_OPERATIONAL:
            self._fault("nmt", f"drive left OPERATIONAL (NMT state {state:#x})")
        self.nmt_state = state

    def _on_emcy(self, entry) -> None:
        self.emcy_log.append(entry)
        self.stats["emcy"] += 1
        if entry.code & 0xFF00 == 0:
            self.external_error = False  # error reset
        elif entry.code & 0xFF00 == 0x9000:
            self.external_error = True  # external error: the STO / e-stop input of the drive
        if entry.code & 0xFF00:
            self._fault("emcy", f"EMCY 0x{entry.code:04X} ({entry.get_desc() or 'device specific'}) from the "
                        f"{self.who}, error register 0x{entry.register:02X}")

    def handlers(self) -> dict[int, object]:
        return {self.tpdo_cob[n]: self._tpdo_handler(n) for n in self.tpdo_cob}

    def si_factors(self) -> SiFactors:
        """Drive units -> SI in the rig frame (the same products for every client of this drive)."""
        cfg = self.cfg
        d = cfg.direction
        return SiFactors(position=d * cfg.position_unit, position_offset=cfg.position_offset,
                         velocity=d * cfg.velocity_unit, velocity16=10.0 * d * cfg.velocity_unit,
                         torque=d * cfg.rated_torque * 1e-3)

    def _tpdo_handler(self, n: int):
        """The decoder of TPDO n for its configured mapping: one struct unpack, then each mapped
        object's value where the driver keeps it (no canopen, no per-variable objects in the loop).
        Objects the driver does not read go to ``tpdo_values`` only."""
        f = self._tfmt[n]
        size, unpack = f.size, f.unpack_from
        entries = [e[0] for e in self.tpdo_layout[n - 1][1]]
        has_v16 = any(e[0] == 0x2100 for e in self.tpdo_layout[0][1])
        at = {idx: i for i, idx in enumerate(entries)}
        k = self.si_factors()
        i_sw, i_pos, i_torque, i_mode, i_inputs = (at.get(idx, -1) for idx in (0x6041, 0x6064, 0x6077, 0x6061,
                                                                               0x60FD))
        i_vel, k_vel = (at[0x2100], k.velocity16) if 0x2100 in at else (
            (at.get(0x606C, -1), k.velocity) if not has_v16 else (-1, 0.0))
        read = {i_sw, i_pos, i_torque, i_mode, i_inputs, i_vel}
        others = tuple((i, idx) for i, idx in enumerate(entries) if i not in read)
        has_sw, has_pos, has_vel, has_torque, has_mode, has_inputs = (
            i >= 0 for i in (i_sw, i_pos, i_vel, i_torque, i_mode, i_inputs))
        k_pos, x0, k_torque = k.position, k.position_offset, k.torque
        stats, t_tpdo, tpdo_values = self.stats, self.t_tpdo, self.node.tpdo_values
        set_sw, set_inputs = self._set_statusword, self._set_inputs

        def on_tpdo(msg, t: float) -> None:
            data = msg.data
            if len(data) < size:
                stats["tpdo_errors"] += 1
                log.debug("%s: TPDO%d too short (%d bytes)", self.name, n, len(data))
                return
            stats["tpdo"] += 1
            v = unpack(data)
            if has_sw:
                sw = v[i_sw]
                if sw != self.statusword:
                    set_sw(sw)
                tpdo_values[0x6041] = sw
            if has_pos:
                self.position = v[i_pos] * k_pos + x0
            if has_vel:
                self.velocity = v[i_vel] * k_vel
            if has_torque:
                self.torque = v[i_torque] * k_torque
            if has_mode:
                self.mode_display = tpdo_values[0x6061] = v[i_mode]
            if has_inputs and v[i_inputs] != self.digital_inputs:
                set_inputs(v[i_inputs])
            if others:
                for i, idx in others:
                    tpdo_values[idx] = v[i]
            t_tpdo[n] = t
        return on_tpdo

    def _set_statusword(self, v: int) -> None:
        self.node.tpdo_values[0x6041] = v
        if v != self.statusword:
            self.statusword = v
            st = state_of(v)
            if st != self._sw_prev_state:
                if st in (FAULT, FRA) and self.configured:
                    self._fault("drive_fault", f"CiA 402 state {st}", once_key=f"state:{st}")
                self._sw_prev_state = st
                self._state = st

    def _set_inputs(self, v: int) -> None:
        if v & 0x3 and not self.digital_inputs & 0x3:
            side = "positive" if v & 0x2 else "negative"
            self._fault("limit_switch", f"{side} limit switch active", once_key="limit")
        self.digital_inputs = v

    @property
    def state(self) -> str:
        return self._state

    @property
    def t_update(self) -> float:
        """Rig time of the last update of the every-SYNC TPDOs (the stream age of this drive)."""
        t = self.t_tpdo
        c = self._cyclic
        if len(c) == 1:  # the usual layout: one every-SYNC TPDO (no generator per read)
            return t[c[0]]
        return min([t[n] for n in c])

    @property
    def interlock(self) -> bool:
        """E-stop chain open: digital input 0x60FD bit 3, or an active EMCY 0x9xxx (external)."""
        return bool(self.digital_inputs & 0x8) or self.external_error

    # ---- start-up (blocking) --------------------------------------------------------------------
    def configure(self, wait_until) -> None:
        """NMT, parameters, PDO mapping, mode, state machine to OPERATION ENABLED, NMT start.

        `wait_until(predicate, timeout, what)` waits (pumping the bus) or raises EpsrigError."""
        node, cfg = self.node, self.cfg
        who = f"{self.name} (node {cfg.node_id})"
        p402_log = logging.getLogger("canopen.profiles.p402")
        level = p402_log.level
        p402_log.setLevel(logging.ERROR)  # its "fallback to SDO" warnings are expected here
        try:
            self.booted = False
            node.nmt.state = "RESET COMMUNICATION"
            wait_until(lambda: self.booted, cfg.state_timeout, f"{who}: no boot-up message after NMT reset")
            dev = node.sdo[0x1000].raw
            if dev & 0xFFFF != 402:
                raise EpsrigError(f"{who}: device type 0x{dev:08X} is not a CiA 402 drive")
            supported = node.sdo[0x6502].raw
            need = supported_bit(self.mode)
            if supported & need != need:
                raise EpsrigError(f"{who}: drive does not support mode {MODE_NAMES[self.mode]}")
            sdo = node.sdo
            sdo[0x1017].raw = int(round(cfg.heartbeat_period * 1000))
            if 0x2010 in node.object_dictionary:
                sdo[0x2010].raw = int(round(cfg.sync_watchdog * 1000))
            rated_milli = int(round(cfg.rated_torque * 1000))
            sdo[0x6076].raw = rated_milli
            sdo[0x6072].raw = min(0xFFFF, int(round(cfg.max_torque / cfg.rated_torque * 1000)))
            uv = cfg.velocity_unit
            sdo[0x6081].raw = int(round(cfg.profile_velocity / uv))
            sdo[0x6083].raw = int(round(cfg.profile_acceleration / uv))
            sdo[0x6084].raw = int(round(cfg.profile_acceleration / uv))
            sdo[0x6085].raw = int(round(cfg.quick_stop_deceleration / uv))
            sdo[0x605A].raw = int(cfg.quick_stop_option)
            if self.is_lm:
                sdo[0x6087].raw = int(round(cfg.force_slope / cfg.rated_torque * 1000))
            self._configure_pdos()
            node.op_mode = MODE_NAMES[self.mode]  # SDO (no PDO pointers yet)
            if node.sdo[0x6061].raw != self.mode:
                raise EpsrigError(f"{who}: mode of operation {MODE_NAMES[self.mode]} not confirmed")
            if state_of(node.sdo[0x6041].raw) == FAULT:
                node.sdo[0x6040].raw = CW_FAULT_RESET
            node.state = OE
            self._set_statusword(node.sdo[0x6041].raw)
            node.nmt.state = "OPERATIONAL"
            self._init_pointers()
            self.configured = True
            self.nmt_state = NMT_OPERATIONAL
        except EpsrigError:
            raise
        except Exception as e:  # canopen raises SdoCommunicationError, SdoAbortedError, RuntimeError
            raise EpsrigError(f"{who}: start-up failed: {type(e).__name__}: {e}") from None
        finally:
            p402_log.setLevel(level)

    def _configure_pdos(self) -> None:
        node = self.node
        node.tpdo.read()
        node.rpdo.read()
        for maps, layout, cobs in ((node.rpdo, self.rpdo_layout, self.rpdo_cob),
                                   (node.tpdo, self.tpdo_layout, self.tpdo_cob)):
            used = {n for n, _, _ in layout}
            for n, entries, trans in layout:
                m = maps[n]
                m.clear()
                for idx, sub, _ in entries:
                    m.add_variable(idx, sub)
                m.cob_id = cobs[n]
                m.trans_type = trans
                m.enabled = True
                m.save()
            for n in range(1, 5):
                if n not in used and maps[n].enabled:
                    maps[n].enabled = False
                    maps[n].save()

    def _init_pointers(self) -> None:
        """Let BaseNode402 know the mapping (its state/op_mode properties then use PDO values)."""
        node = self.node
        node.tpdo_values.clear()
        node.tpdo_pointers.clear()
        node.rpdo_pointers.clear()
        for n, _e, _ in self.tpdo_layout:
            for var in node.tpdo[n]:
                node.tpdo_pointers.setdefault(var.index, var)
        for n, _e, _ in self.rpdo_layout:
            for var in node.rpdo[n]:
                node.rpdo_pointers.setdefault(var.index, var)
        node.tpdo_values[0x6041] = self.statusword or 0
        node.tpdo_values[0x6061] = self.mode

    # ---- cyclic ---------------------------------------------------------------------------------
    def command(self, enabled: bool, mode: int, target: float, position: float | None = None) -> None:
        """Wanted state for the next SYNC: enabled (OPERATION ENABLED) or not (SWITCHED ON,
        power stage off), mode (PP/PV/CSV/CST) and its set-point in SI (N, rad/s or m/s)."""
        self.want_enabled = bool(enabled)
        if mode != self.mode:
            self.mode = mode
        self.target = target if math.isfinite(target) else 0.0
        if position is not None and math.isfinite(position) and position != self.target_position:
            self.target_position = position
            self._pp_toggle = True

    def quick_stop(self, on: bool = True) -> None:
        self.want_quick_stop = on

    def fault_reset(self) -> None:
        self._fault_reset = 2
        self._reported.discard(f"state:{FAULT}")
        self._reported.discard(f"state:{FRA}")

    def _controlword(self) -> int:
        """One transition per SYNC towards the wanted state (canopen's path), from the last
        statusword; a fault is reset by a rising edge of bit 7 only on request."""
        st = self.state
        if st == FAULT:
            if self._fault_reset == 2:
                self._fault_reset = 1
                return CW_DISABLE_VOLTAGE
            if self._fault_reset == 1:
                self._fault_reset = 0
                return CW_FAULT_RESET
            return CW_DISABLE_VOLTAGE
        if self.want_quick_stop:
            return CW_QUICK_STOP if st in (OE, QSA) else CW_DISABLE_VOLTAGE
        if not self.configured or st in (FRA, UNKNOWN, NOT_READY):
            return CW_DISABLE_VOLTAGE
        if st == QSA:  # leave a quick stop through SWITCH ON DISABLED, never straight back to OE
            return CW_DISABLE_VOLTAGE
        return controlword_towards(st, OE if self.want_enabled else SO)

    def transmit(self, t: float) -> None:
        """Send the RPDOs (on change, and every 50 ms as a refresh); the SYNC follows."""
        if not self.configured:
            return
        cfg = self.cfg
        cw = self._controlword()
        if self.mode == PP:
            if self._pp_toggle:
                cw |= CW_NEW_SETPOINT | CW_IMMEDIATE
                self._pp_toggle = False
        r1 = self._rfmt[1].pack(cw, self.mode, self.cyclic_target())
        key = self.target_position
        if key != self._r2_key:
            self._r2_key = key
            self._r2 = self._rfmt[2].pack(self._from_pos(key), int(round(cfg.profile_velocity / cfg.velocity_unit)))
        r2 = self._r2
        refresh = t >= self._t_refresh
        if refresh:
            self._t_refresh = t + 0.05
        for n, data in ((2, r2), (1, r1)):
            if refresh or self._last_r.get(n) != data:
                self._last_r[n] = data
                self._send(self.rpdo_cob[n], data, t)

    def cyclic_target(self) -> int:
        """The cyclic set-point in drive units: per mille of rated force (CST) or velocity increments."""
        cfg = self.cfg
        if self.mode == CST:
            cyc = int(round(cfg.direction * self.target / cfg.rated_torque * 1000.0))
            return -32768 if cyc < -32768 else (32767 if cyc > 32767 else cyc)
        return int(round(cfg.direction * self.target / cfg.velocity_unit))

    def _send(self, cob: int, data: bytes, t: float) -> None:
        try:
            self._tx(data_frame(cob, data))
            self.stats["tx"] += 1
        except can.CanError as e:
            self.stats["tx_errors"] += 1
            self._fault("bus_off", f"cannot send on the drives bus: {e}", once_key="tx")

    def check_heartbeat(self, t: float, timeout: float) -> None:
        if self.configured and t - self.t_heartbeat > timeout:
            self._fault("heartbeat", f"heartbeat lost (none for {(t - self.t_heartbeat) * 1e3:.0f} ms, "
                        f"consumer timeout {timeout * 1e3:.0f} ms)", once_key="heartbeat")
