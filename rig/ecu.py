"""EPS ECU client: DBC via cantools, E2E-protected override sender, decoded sensor stream.

Frames (``config/eps_ecu.dbc``; names configurable in ``[ecu]``):

* ``EPS_Sensors1`` (T_sen, T_em, omega_rot) and ``EPS_Sensors2`` (phi_rot as wrapped angle +
  turn count, temp) every 1 ms: E2E checked (CRC + alive counter, ``rig.e2e``), decoded with the
  DBC-compiled ``FrameCodec``; the time stamp of each signal group is the rig time it was received.
* ``EPS_Status`` every 10 ms: override state and fault bits (``ecu_fault_bits`` = bits 16..22 of
  the frame, i.e. bit 0 override timeout, 1 CRC error, 2 counter error, 3 torque clipped,
  4 sensor fault, 5 over-temperature, 6 internal).
* ``EPS_OverrideCmd`` sent by ``transmit()`` every tick (period ``ecu.override_period``) with
  enable flag, torque, alive counter and CRC.

Bad frames (wrong DLC, bad CRC, repeated counter, unknown id on the ECU bus, error frames) never
raise: they are counted in ``stats`` and logged; ``ecu.bad_frames_fault`` consecutive bad sensor
frames, a failing send (bus-off) or a CAN error frame add a fault message to ``faults``.
"""

from __future__ import annotations

import logging
import math

import can

from rig.can_frame import data_frame
from rig.e2e import CounterCheck, FrameCodec, codecs_from_dbc, e2e_check, e2e_protect

log = logging.getLogger("rig.ecu")
_TWO_PI = 2.0 * math.pi
NAN = math.nan

OVERRIDE_STATES = {0: "assist", 1: "override", 2: "ramp_out", 3: "fault"}
FAULT_BIT_NAMES = ("override_timeout", "crc_error", "counter_error", "torque_clipped", "sensor_fault",
                   "over_temperature", "internal")


class RigFault:
    """One fault message of a driver: `source` (device), `kind` (machine name), `detail` (one line)."""

    __slots__ = ("t", "source", "kind", "detail")

    def __init__(self, t: float, source: str, kind: str, detail: str):
        self.t, self.source, self.kind, self.detail = t, source, kind, detail

    def __str__(self) -> str:
        return f"{self.source}: {self.detail}"

    def __repr__(self) -> str:
        return f"RigFault({self.t:.3f}, {self.source!r}, {self.kind!r}, {self.detail!r})"


class EcuClient:
    def __init__(self, bus: can.BusABC, cfg, dbc_path, clock, tx=None, faults: list | None = None):
        self.bus = bus
        self.cfg = cfg
        self.clock = clock
        self._tx = tx or bus.send
        self.faults = faults if faults is not None else []
        c = codecs_from_dbc(dbc_path)
        try:
            self.c_s1: FrameCodec = c[cfg.msg_sensors[0]]
            self.c_s2: FrameCodec = c[cfg.msg_sensors[1]]
            self.c_ov: FrameCodec = c[cfg.msg_override]
            self.c_st: FrameCodec = c[cfg.msg_status]
        except (KeyError, IndexError) as e:
            from epsrig.errors import EpsrigError

            raise EpsrigError(f"{dbc_path}: message {e} named in [ecu] is not in the DBC") from None
        for codec, need in ((self.c_s1, ("T_sen", "T_em", "omega_rot")),
                            (self.c_s2, ("phi_rot_wrapped", "phi_rot_turns", "temp")),
                            (self.c_ov, ("OverrideEnable", "T_override")),
                            (self.c_st, ("OverrideState",))):
            missing = [n for n in ("CRC", "AliveCounter", *need) if n not in codec.index]
            if missing:
                from epsrig.errors import EpsrigError

                raise EpsrigError(f"{dbc_path}: message {codec.name} lacks signal {missing[0]}")
        self._i1 = [self.c_s1.index[n] for n in ("AliveCounter", "T_sen", "T_em", "omega_rot")]
        self._i2 = [self.c_s2.index[n] for n in ("AliveCounter", "phi_rot_wrapped", "phi_rot_turns", "temp")]
        self._ist = [self.c_st.index[n] for n in ("AliveCounter", "OverrideState")]
        self._flt = [self.c_st.index[n] for n in self.c_st.names if n.startswith("Flt_")]
        self._ov_args = [0] * len(self.c_ov.names)  # CRC / counter / reserved signals: 0 before E2E
        self._i_en = self.c_ov.index["OverrideEnable"]
        self._i_T = self.c_ov.index["T_override"]
        # decoded values
        self.T_sen = self.T_em = self.omega_rot = self.phi_rot = self.temp = NAN
        self.t_s1 = self.t_s2 = self.t_status = -math.inf
        self.override_state = 0
        self.fault_bits = 0
        self.rejected_by_ecu = 0
        self.cc = {self.c_s1.frame_id: CounterCheck(), self.c_s2.frame_id: CounterCheck(),
                   self.c_st.frame_id: CounterCheck()}
        self.stats = {"rx": 0, "crc_errors": 0, "counter_errors": 0, "dlc_errors": 0, "unknown_ids": 0,
                      "error_frames": 0, "tx": 0, "tx_errors": 0}
        self._bad_run = 0
        self._reported: set[str] = set()
        # override command
        self.enable = False
        self.T_override = 0.0
        self.T_limit = math.inf
        self.tx_counter = 0
        self._t_next_tx = -math.inf

    # ---- receive --------------------------------------------------------------------------------
    def handlers(self) -> dict[int, object]:
        return {self.c_s1.frame_id: self._on_s1, self.c_s2.frame_id: self._on_s2,
                self.c_st.frame_id: self._on_status, self.c_ov.frame_id: self._ignore}

    def _ignore(self, msg, t) -> None:  # our own override frames (receive_own_messages)
        pass

    def _fault(self, t: float, kind: str, detail: str, once_key: str | None = None) -> None:
        if once_key is not None:
            if once_key in self._reported:
                return
            self._reported.add(once_key)
        log.warning("ECU: %s", detail)
        self.faults.append(RigFault(t, "ecu", kind, detail))

    def _check(self, codec: FrameCodec, msg, t: float):
        data = msg.data
        st = self.stats
        st["rx"] += 1
        if len(data) != 8:
            st["dlc_errors"] += 1
            return self._bad(t, f"{codec.name} with DLC {len(data)}")
        if not e2e_check(data, codec.data_id):
            st["crc_errors"] += 1
            return self._bad(t, f"{codec.name} with a bad CRC")
        v = codec.decode(data)
        if not self.cc[codec.frame_id].accept(v[1]):
            st["counter_errors"] += 1
            return self._bad(t, f"{codec.name} with a repeated alive counter")
        self._bad_run = 0
        return v

    def _bad(self, t: float, what: str):
        self._bad_run += 1
        log.debug("ECU: rejected %s", what)
        if self._bad_run == self.cfg.bad_frames_fault:
            self._fault(t, "ecu_e2e", f"{self._bad_run} consecutive ECU frames rejected (last: {what})")
        return None

    def _on_s1(self, msg, t: float) -> None:
        v = self._check(self.c_s1, msg, t)
        if v is not None:
            i = self._i1
            self.T_sen, self.T_em, self.omega_rot = v[i[1]], v[i[2]], v[i[3]]
            self.t_s1 = t

    def _on_s2(self, msg, t: float) -> None:
        v = self._check(self.c_s2, msg, t)
        if v is not None:
            i = self._i2
            self.phi_rot = _TWO_PI * v[i[2]] + v[i[1]]
            self.temp = v[i[3]]
            self.t_s2 = t

    def _on_status(self, msg, t: float) -> None:
        v = self._check(self.c_st, msg, t)
        if v is not None:
            self.override_state = int(v[self._ist[1]])
            bits = 0
            for k, i in enumerate(self._flt):
                if v[i]:
                    bits |= 1 << k
            if bits and bits != self.fault_bits:
                names = ", ".join(n for k, n in enumerate(FAULT_BIT_NAMES) if bits >> k & 1)
                log.warning("ECU status fault bits 0x%X (%s)", bits, names)
            self.fault_bits = bits
            if "RejectedFrames" in self.c_st.index:
                self.rejected_by_ecu = int(v[self.c_st.index["RejectedFrames"]])
            self.t_status = t

    def on_unknown(self, msg, t: float) -> None:
        self.stats["unknown_ids"] += 1
        log.debug("ECU bus: unknown frame id 0x%X", msg.arbitration_id)

    def on_error_frame(self, msg, t: float) -> None:
        self.stats["error_frames"] += 1
        self._fault(t, "bus_error", f"CAN error frame on the ECU bus (id 0x{msg.arbitration_id:X})",
                    once_key="error_frame")

    @property
    def t_sensors(self) -> float:
        """Rig time of the last complete sensor update (both sensor frames)."""
        return min(self.t_s1, self.t_s2)

    # ---- transmit -------------------------------------------------------------------------------
    def set_override(self, enable: bool, T_override: float) -> None:
        T = float(T_override)
        if not math.isfinite(T):
            T, enable = 0.0, False
        lim = self.T_limit
        self.enable = bool(enable)
        self.T_override = lim if T > lim else (-lim if T < -lim else T)

    def transmit(self, t: float) -> None:
        if t < self._t_next_tx - 1e-9:
            return
        self._t_next_tx = t + self.cfg.override_period
        c = self.tx_counter
        self.tx_counter = (c + 1) & 0x0F
        args = self._ov_args
        args[self._i_en] = 1 if self.enable else 0
        args[self._i_T] = self.T_override
        data = self.c_ov.encode(*args)
        e2e_protect(data, c, self.c_ov.data_id)
        msg = data_frame(self.c_ov.frame_id, data)
        try:
            self._tx(msg)
            self.stats["tx"] += 1
        except can.CanError as e:
            self.stats["tx_errors"] += 1
            self._fault(t, "bus_off", f"cannot send on the ECU bus: {e}", once_key="tx")
