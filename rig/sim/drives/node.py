"""An emulated CANopen device (CiA 301 part) on the lockstep bus, built on ``canopen.LocalNode``.

canopen provides the SDO server, the NMT slave state and the EMCY producer; this base adds what
a device's firmware does around them, stepped by the world on rig time:

* **NMT**: reset node / reset communication restore the EDS defaults and send the boot-up
  message; the heartbeat producer (0x1017, ``hb_period``) runs on rig time, not on a wall-clock
  thread (``RigTimeNetwork``).
* **SDO**: live values are answered by the device (``_sdo_live``); writes to objects the device
  acts on go to its writers (``_writers``), shared with the RPDOs.
* **PDOs**: compiled on the transition to OPERATIONAL (``rig.sim.drives.pdo``).  Synchronous
  RPDOs (type 0..240) are taken over at the next SYNC, asynchronous ones (254/255) at once;
  synchronous TPDOs are sent every n-th SYNC with the values at the end of the cycle, event
  TPDOs (254/255) when their content changes.
* **EMCY** with the error register (0x1001) and the error history (0x1003).
"""

from __future__ import annotations

import can
import canopen
from canopen.nmt import NMT_COMMANDS

from rig.can_frame import data_frame
from rig.cia402_states import NMT_BOOT_UP, NMT_CODE
from rig.sim.bus import LockstepBus
from rig.sim.drives.pdo import Pdo, compile_pdos

NMT_RESET_NODE, NMT_RESET_COMMUNICATION = NMT_COMMANDS["RESET"], NMT_COMMANDS["RESET COMMUNICATION"]
SYNC_COB = 0x80
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error


class _NotScheduled:
    """A periodic message canopen asked for that this network does not send (see below)."""

    def update(self, data) -> None:
        pass

    def stop(self) -> None:
        pass


class RigTimeNetwork(canopen.Network):
    """canopen's network, without wall-clock periodic sends: canopen's NMT slave asks for a
    periodic heartbeat when 0x1017 is written; the emulator produces it on rig time instead."""

    def send_periodic(self, can_id, data, period, remote=False):
        return _NotScheduled()


class CanopenNodeEmulator:
    """One CANopen device: NMT, SDO hooks, PDO runtime, EMCY. Subclasses add the application
    (``_reset_application``, ``_refresh_params``, ``_supervise``) and fill ``_sdo_live``,
    ``_pdo_live`` and ``_writers``."""

    def __init__(self, bus: can.BusABC, name: str, node_id: int, eds_path):
        self.name, self.bus, self.node_id = name, bus, node_id
        self.network = RigTimeNetwork(bus)
        node = canopen.LocalNode(node_id, str(eds_path))
        node.add_read_callback(self._on_sdo_read)
        node.add_write_callback(self._on_sdo_write)
        self.node = node
        self.network.add_node(node)
        self.network.subscribe(0, self._on_nmt_command)  # after the NMT slave's own subscription
        self.od = node.object_dictionary
        self.sync_cob = SYNC_COB
        self._sdo_live: dict = {0x1001: lambda: self.error_register}
        self._pdo_live: dict = {}
        self._writers: dict = {}

    def _power_up(self) -> None:
        """Boot: EDS defaults, then PRE-OPERATIONAL with the boot-up done."""
        self._reset_device()
        self._set_filter()
        self.node.nmt.state = "PRE-OPERATIONAL"
        self.hb_period = self.od_int(0x1017) * 1e-3

    # ---- object dictionary ----------------------------------------------------------------------
    def od_obj(self, index, sub=0):
        o = self.od[index]
        return o if isinstance(o, canopen.objectdictionary.ODVariable) else o[sub]

    def od_int(self, index, sub=0):
        key = (index, sub)
        v = self._cache.get(key)
        if v is None:
            v = self._cache[key] = self._od_read(index, sub)
        return v

    def _od_read(self, index, sub=0):
        obj = self.od_obj(index, sub)
        try:
            raw = self.node.data_store[index][sub]
        except KeyError:
            v = obj.value if obj.value is not None else obj.default
            return v if v is not None else 0
        return obj.decode_raw(raw)

    def _refresh_params(self) -> None:
        """Re-read what the device uses every tick (after any SDO write; hot-path cache)."""
        self._cache.clear()

    def _reset_device(self, full: bool = True) -> None:
        self._cache: dict = {}
        self._cache_dirty = False
        if full:
            self.node.data_store.clear()
        else:
            for k in [k for k in self.node.data_store if 0x1000 <= k < 0x2000]:
                del self.node.data_store[k]
        self.error_code = 0
        self.error_register = 0
        self.errors: list[int] = []
        self._set_pdos({}, [])
        self.pending: dict[int, bytes] = {}
        self.t_sync = None
        self.sync_seen = False
        self.t_hb = 0.0
        self.operational = False
        self._reset_application()
        self._refresh_params()

    def _reset_application(self) -> None:
        """Application state back to power-on (on reset node and reset communication)."""

    # ---- NMT ------------------------------------------------------------------------------------
    def _on_nmt_command(self, can_id, data, timestamp) -> None:
        cmd, node_id = data[0], data[1]
        if node_id not in (self.node_id, 0):
            return
        if cmd in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
            self._nmt_reset(full=cmd == NMT_RESET_NODE)
        else:
            self._nmt_changed()

    def _nmt_reset(self, full: bool) -> None:
        self._reset_device(full)
        self.hb_period = self.od_int(0x1017) * 1e-3
        self.network.send_message(0x700 + self.node_id, bytes([NMT_BOOT_UP]))
        self.node.nmt.state = "PRE-OPERATIONAL"

    def _nmt_changed(self) -> None:
        op = self.node.nmt.state == "OPERATIONAL"
        if op and not self.operational:
            self._set_pdos(*compile_pdos(self))
            self._set_filter()
            self.t_sync = None
        self.operational = op

    def _set_pdos(self, rpdos: dict[int, Pdo], tpdos: list[Pdo]) -> None:
        """The PDOs in use; the TPDOs also by how they are triggered (the end of every cycle looks)."""
        self.rpdos, self.tpdos = rpdos, tpdos
        self._sync_tpdos = tuple(p for p in tpdos if 0 < p.trans <= 240)
        self._event_tpdos = tuple(p for p in tpdos if p.trans >= 254)

    def _heartbeat(self) -> bytes:
        return bytes([NMT_CODE[self.node.nmt.state]])

    # ---- SDO ------------------------------------------------------------------------------------
    def _on_sdo_read(self, index, subindex, od, **kw):
        v = self._sdo_live.get(index)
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
        fn = self._writers.get(index)
        if fn is not None:
            fn(od.decode_raw(data))
        elif index == 0x1003 and subindex == 0:
            self.errors.clear()
        elif index == 0x1017:
            self.hb_period = od.decode_raw(data) * 1e-3

    # ---- PDOs -----------------------------------------------------------------------------------
    def rpdo_setter(self, idx: int, sub: int):
        fn = self._writers.get(idx)
        if fn is not None:
            return fn
        obj = self.od_obj(idx, sub)
        return lambda v: self.node.data_store.setdefault(idx, {}).__setitem__(sub, obj.encode_raw(v))

    def tpdo_getter(self, idx: int, sub: int):
        g = self._pdo_live.get(idx)
        return g if g is not None else (lambda: self.od_int(idx, sub))

    def _set_filter(self) -> None:
        """Acceptance filter of the device's CAN controller: NMT, SYNC, its SDO and RPDOs."""
        if isinstance(self.bus, LockstepBus):
            self.bus.set_accept({0x000, self.sync_cob, 0x600 + self.node_id, *self.rpdos})

    def _apply_rpdo(self, p: Pdo, data: bytes) -> None:
        if len(data) < p.fmt.size:
            self._emcy(EMCY_PDO_LENGTH)
            return
        vals = p.fmt.unpack_from(data)
        for k, fn in p.getters:
            fn(vals[k])

    def _send(self, cob: int, data: bytes) -> None:
        try:
            self.bus.send(data_frame(cob, data))
        except can.CanError:
            pass

    # ---- EMCY -----------------------------------------------------------------------------------
    def _emcy(self, code: int) -> None:
        self.error_code = code
        reg = 0x01 | {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0x80)
        self.error_register = reg
        self.errors.insert(0, code)
        del self.errors[4:]
        self.node.emcy.send(code, reg)

    # ---- per tick -------------------------------------------------------------------------------
    def process_rx(self, t: float) -> None:
        """Drain the device's bus: SYNC (takes over the pending RPDOs), RPDOs, SDO and NMT."""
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
        self._supervise(t)

    def _supervise(self, t: float) -> None:
        """Checks after the bus is drained (e.g. a SYNC watchdog)."""

    def _transmit(self, t: float) -> None:
        """End of the cycle: the TPDOs due (OPERATIONAL) and the heartbeat."""
        if not self.operational:
            if self.hb_period > 0 and t - self.t_hb >= self.hb_period - 1e-9:
                self.t_hb = t
                self.network.send_message(0x700 + self.node_id, self._heartbeat())
            return
        send = self._send
        if self.sync_seen:
            self.sync_seen = False
            bus_send = self.bus.send
            for p in self._sync_tpdos:  # the frames of every cycle: _send written out
                n = p.n + 1
                if n < p.trans:
                    p.n = n
                    continue
                p.n = 0
                try:
                    bus_send(data_frame(p.cob_id, p.encode()))
                except can.CanError:
                    pass
        for p in self._event_tpdos:
            data = p.encode()
            if data != p.last:
                p.last = data
                send(p.cob_id, data)
        if self.hb_period > 0 and t - self.t_hb >= self.hb_period - 1e-9:
            self.t_hb = t
            send(0x700 + self.node_id, self._heartbeat())
