"""Probe of one CiA 402 drive for ``epsrig check``: it answers, identifies itself, and can be driven.

Read-only towards the drive's outputs: no NMT command, no controlword, no RPDO, no SYNC.  The only
write is the heartbeat producer time (0x1017) when the drive has none running (the EDS default is
0, a run writes ``heartbeat_period`` there too); the value read is written back at the end.

Everything is expedited SDO (the objects read are at most 32 bit), sent one at a time and answered
while the check's loop lets rig time pass, so the same code runs on the lockstep simulation and
on a real bus without a thread.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import can
import canopen
from canopen.emcy import EmcyError
from canopen.nmt import NMT_STATES
from canopen.sdo.exceptions import SdoAbortedError

from rig.cia402 import CST, MODE_NAMES, PP, PV, pdo_layout, state_of

#: modes the driver uses (start mode first): OperationMode bits of 0x6502
_MODE_BITS = {PP: 0x1, PV: 0x4, CST: 0x200}
_MODES_USED = {"linear_motor": (CST, PP), "steering_robot": (PV, PP)}
#: a measured heartbeat period may differ from the producer time by this fraction (plus one tick)
HEARTBEAT_TOL = 0.2

WaitUntil = Callable[[Callable[[], bool], float, str], None]


class SdoError(Exception):
    """An SDO that failed: aborted by the drive (``code``) or not answered (``code`` None)."""

    def __init__(self, text: str, code: int | None = None):
        super().__init__(text)
        self.code = code


class DriveProbe:
    """Listens to one node (heartbeat, EMCY, SDO answers) and runs the read-only SDO sequence."""

    def __init__(self, name: str, kind: str, dcfg, eds_path, send: Callable[[can.Message], bool]):
        self.name, self.kind, self.cfg = name, kind, dcfg
        self.nid = int(dcfg.node_id)
        self.od = canopen.import_od(str(eds_path), self.nid)
        self.eds_path = str(eds_path)
        self._send = send
        self.heartbeats: list[tuple[float, int]] = []
        self.emcy: list[tuple[float, int, int]] = []
        self.other_frames = 0
        self._answer: bytes | None = None
        self._restore_hb: int | None = None
        self.t_hb_from = -math.inf
        self.doc: dict = {"bus": dcfg.bus, "node_id": self.nid, "eds": self.eds_path, "answers": False}
        self.problems: list[str] = []
        self.notes: list[str] = []

    # ---- frames ---------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message, t: float) -> bool:
        aid, data = msg.arbitration_id, msg.data
        if aid == 0x700 + self.nid and len(data) >= 1:
            self.heartbeats.append((t, data[0] & 0x7F))
        elif aid == 0x080 + self.nid and len(data) >= 3:
            code, reg = struct.unpack_from("<HB", data)
            self.emcy.append((t, code, reg))
        elif aid == 0x580 + self.nid:
            self._answer = bytes(data)
        elif aid & 0x7F == self.nid and 0x180 <= aid < 0x580:
            self.other_frames += 1  # TPDOs: the drive is OPERATIONAL and producing
        else:
            return False
        return True

    # ---- SDO ------------------------------------------------------------------------------------
    def _sdo(self, wait: WaitUntil, request: bytes, what: str) -> bytes:
        self._answer = None
        if not self._send(can.Message(arbitration_id=0x600 + self.nid, data=request, is_extended_id=False)):
            raise SdoError(f"{what}: cannot send the SDO request")
        try:
            wait(lambda: self._answer is not None, float(self.cfg.sdo_timeout), what)
        except Exception:  # the loop's timeout (EpsrigError): said as an SdoError
            raise SdoError(f"no answer to SDO {what} within {self.cfg.sdo_timeout * 1e3:.0f} ms") from None
        a = self._answer
        if len(a) == 8 and a[0] == 0x80:
            code = struct.unpack_from("<I", a, 4)[0]
            raise SdoError(f"SDO {what} aborted: {SdoAbortedError(code)}", code)
        return a

    def read(self, wait: WaitUntil, index: int, sub: int = 0) -> int:
        """Expedited SDO upload of an object of at most 32 bit, decoded with the EDS data type."""
        what = f"read 0x{index:04X}:{sub}"
        a = self._sdo(wait, struct.pack("<BHB4x", 0x40, index, sub), what)
        if len(a) != 8 or a[0] & 0xE0 != 0x40 or not a[0] & 0x02:
            raise SdoError(f"SDO {what}: not an expedited answer (0x{a[0]:02X})")
        size = 4 - ((a[0] >> 2) & 0x3) if a[0] & 0x01 else 4
        raw = a[4:4 + size]
        try:
            var = self.od.get_variable(index, sub)
        except (KeyError, AttributeError):
            var = None
        if var is not None and len(var) % 8 == 0 and 0 < len(var) // 8 <= len(raw):
            raw = raw[:len(var) // 8]  # size not indicated (CiA 301 allows it): the EDS gives it
            try:
                return int(var.decode_raw(raw))
            except (canopen.ObjectDictionaryError, struct.error, ValueError, TypeError):
                pass
        return int.from_bytes(raw, "little")

    def write_u16(self, wait: WaitUntil, index: int, sub: int, value: int) -> None:
        a = self._sdo(wait, struct.pack("<BHBH2x", 0x2B, index, sub, value & 0xFFFF), f"write 0x{index:04X}:{sub}")
        if a[0] != 0x60:
            raise SdoError(f"SDO write 0x{index:04X}:{sub}: unexpected answer 0x{a[0]:02X}")

    # ---- the sequence ---------------------------------------------------------------------------
    def probe(self, wait: WaitUntil, now: Callable[[], float]) -> None:
        """Device type, identity, state, modes, PDO objects, heartbeat (set up if off)."""
        doc, who = self.doc, self.name
        try:
            dev = self.read(wait, 0x1000)
        except SdoError as e:
            self.problems.append(f"{who}: node {self.nid} on bus '{self.cfg.bus}' does not answer ({e})")
            return
        doc["answers"] = True
        doc["device_type"] = f"0x{dev:08X}"
        if dev & 0xFFFF != 402:
            self.problems.append(f"{who}: device type 0x{dev:08X} is not a CiA 402 drive")
        try:
            self._identity(wait)
            self._state(wait)
            self._modes(wait)
            self._pdos(wait)
            self._heartbeat_setup(wait, now)
        except SdoError as e:
            self.problems.append(f"{who}: {e}")

    def _identity(self, wait: WaitUntil) -> None:
        info = self.od.device_information
        ident = {}
        for sub, key, want in ((1, "vendor_id", info.vendor_number), (2, "product_code", info.product_number),
                               (3, "revision", info.revision_number), (4, "serial", None)):
            got = self.read(wait, 0x1018, sub)
            if want is None and key != "serial" and 0x1018 in self.od:
                want = self.od[0x1018][sub].default
            ident[key] = {"device": got, "eds": want}
            if want is not None and got != want:
                text = (f"{self.name}: identity 0x1018:{sub} ({key}) is 0x{got:X}, the EDS {self.eds_path} "
                        f"describes 0x{int(want):X}")
                (self.notes if key == "revision" else self.problems).append(text)
        self.doc["identity"] = ident

    def _state(self, wait: WaitUntil) -> None:
        sw = self.read(wait, 0x6041)
        st = state_of(sw)
        di = self.read(wait, 0x60FD)
        err = self.read(wait, 0x603F)
        self.doc.update(statusword=f"0x{sw:04X}", cia402_state=st, digital_inputs=f"0x{di:08X}",
                        error_code=f"0x{err:04X}")
        if st in ("FAULT", "FAULT REACTION ACTIVE"):
            desc = f" (error code 0x{err:04X}: {EmcyError(err, 0, b'', 0).get_desc() or 'device specific'})" \
                if err else ""
            self.problems.append(f"{self.name}: CiA 402 state {st}{desc}")
        elif st == "OPERATION ENABLED":
            self.notes.append(f"{self.name}: power stage already enabled (OPERATION ENABLED) before any run")
        if di & 0x8:
            self.problems.append(f"{self.name}: e-stop chain open (digital input 0x60FD bit 3)")
        if di & 0x3:
            side = "positive" if di & 0x2 else "negative"
            self.problems.append(f"{self.name}: {side} limit switch active (0x60FD)")

    def _modes(self, wait: WaitUntil) -> None:
        supported = self.read(wait, 0x6502)
        self.doc["supported_modes"] = f"0x{supported:08X}"
        for m in _MODES_USED[self.kind]:
            if not supported & _MODE_BITS[m]:
                self.problems.append(f"{self.name}: mode {MODE_NAMES[m]} not supported (0x6502 = "
                                     f"0x{supported:08X}); the driver uses it")

    def _pdos(self, wait: WaitUntil) -> None:
        """The mapping the driver will configure: each object in the EDS, mappable, of the size the
        driver packs, and present on the device (read once over SDO)."""
        rpdo, tpdo = pdo_layout(self.kind)
        out, checked = {}, set()
        for label, layout in (("RPDO", rpdo), ("TPDO", tpdo)):
            for n, entries, trans in layout:
                rows = []
                for idx, sub, code in entries:
                    rows.append(self._pdo_entry(wait, label, n, idx, sub, code, checked))
                out[f"{label}{n}"] = {"cob_id": f"0x{(0x100 * n + (0x80 if label == 'TPDO' else 0x100)) + self.nid:03X}",
                                      "every_n_sync": trans, "entries": rows}
        self.doc["pdo"] = out

    def _pdo_entry(self, wait, label, n, idx, sub, code, checked) -> dict:
        bits = 8 * struct.calcsize(code)
        row = {"index": f"0x{idx:04X}", "sub": sub, "bits": bits, "name": None}
        where = f"{self.name}: {label}{n} object 0x{idx:04X}:{sub}"
        try:
            var = self.od.get_variable(idx, sub)
        except (KeyError, AttributeError):
            var = None
        if var is None:
            self.problems.append(f"{where} is not in the EDS {self.eds_path}")
            return row
        row["name"] = var.name
        if not var.pdo_mappable:
            self.problems.append(f"{where} ({var.name}) is not PDO-mappable in the EDS")
        if len(var) != bits:
            self.problems.append(f"{where} ({var.name}) has {len(var)} bit in the EDS, the driver maps {bits}")
        if (idx, sub) not in checked:
            checked.add((idx, sub))
            try:
                self.read(wait, idx, sub)
            except SdoError as e:
                if e.code is None:
                    raise
                self.problems.append(f"{where} ({var.name}): {e}")
        return row

    def _heartbeat_setup(self, wait: WaitUntil, now: Callable[[], float]) -> None:
        hb = self.read(wait, 0x1017)
        self.doc["heartbeat_producer_ms"] = hb
        if hb == 0:
            self.write_u16(wait, 0x1017, 0, int(round(self.cfg.heartbeat_period * 1000)))
            self._restore_hb = 0
            self.heartbeats.clear()
        self.t_hb_from = now()

    def restore(self, wait: WaitUntil) -> None:
        if self._restore_hb is not None:
            try:
                self.write_u16(wait, 0x1017, 0, self._restore_hb)
            except SdoError as e:
                self.problems.append(f"{self.name}: heartbeat producer time not restored: {e}")
            self._restore_hb = None

    # ---- verdict --------------------------------------------------------------------------------
    def finish(self, t_end: float, dt: float) -> None:
        """Heartbeat rate and NMT state over the window, EMCY seen; appends problems."""
        doc, who = self.doc, self.name
        for code in sorted({c for _, c, _ in self.emcy if c & 0xFF00}):
            reg = next(r for _, c, r in self.emcy if c == code)
            self.problems.append(f"{who}: EMCY 0x{code:04X} ({EmcyError(code, reg, b'', 0).get_desc() or 'device specific'}), "
                                 f"error register 0x{reg:02X}")
        doc["emcy"] = [{"t": t, "code": f"0x{c:04X}", "register": f"0x{r:02X}"} for t, c, r in self.emcy]
        doc["tpdo_frames"] = self.other_frames
        if not doc["answers"]:
            if self.heartbeats:
                doc["nmt_state"] = NMT_STATES.get(self.heartbeats[-1][1], hex(self.heartbeats[-1][1]))
            return
        beats = [(t, s) for t, s in self.heartbeats if self.t_hb_from <= t <= t_end]
        want = (self.cfg.heartbeat_period if doc.get("heartbeat_producer_ms", 0) == 0
                else doc["heartbeat_producer_ms"] * 1e-3)
        period = (beats[-1][0] - beats[0][0]) / (len(beats) - 1) if len(beats) >= 2 else None
        state = NMT_STATES.get(beats[-1][1], hex(beats[-1][1])) if beats else None
        doc["heartbeat"] = {"count": len(beats), "period": period, "expected_period": want}
        doc["nmt_state"] = state
        span = t_end - self.t_hb_from
        if not beats:
            self.problems.append(f"{who}: no heartbeat in {span * 1e3:.0f} ms (producer time {want * 1e3:.0f} ms)")
        elif period is None and span > 2.5 * want:
            self.problems.append(f"{who}: one heartbeat in {span * 1e3:.0f} ms (producer time {want * 1e3:.0f} ms)")
        elif period is not None and abs(period - want) > HEARTBEAT_TOL * want + dt:
            self.problems.append(f"{who}: heartbeat every {period * 1e3:.1f} ms, producer time {want * 1e3:.0f} ms")
        if t_end - (beats[-1][0] if beats else t_end) > 3 * want + dt and beats:
            self.problems.append(f"{who}: heartbeat stopped {(t_end - beats[-1][0]) * 1e3:.0f} ms before the end")
