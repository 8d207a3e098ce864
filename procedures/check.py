"""``epsrig check``: which devices of a rig answer, and how well, without commanding anything.

The check opens the rig's buses and serial port (``rig.backends.open_rig``), but never starts the rig:
no override frame, no SYNC, no RPDO, no NMT command, no controlword, no tare.  It listens for
``duration`` seconds of rig time and asks what can be asked without changing an output:

* **ECU**: every frame of every DBC message, rate against ``GenMsgCycleTime``, E2E CRC and alive
  counter (``rig.e2e``), DLC; the status frame's override state and fault flags;
* **each CiA 402 drive** (``rig.check_canopen``): device type, identity 0x1018 against the EDS,
  CiA 402 state, e-stop / limit inputs, supported modes, the PDO mapping the driver will use,
  heartbeat rate and NMT state, EMCY messages;
* **load cell**: INFO (rate, streaming, tare offset); the stream is switched on for the window if
  it was off (and off again after), its rate, checksum errors, garbage, lost samples, tare state.

On the simulated rig the world is stepped once per tick (the ECU emulator streams, the drives
answer SDO, the amplifier answers on its pty) and the faults of ``--fault KIND@SECONDS`` start at
the first tick; on the lab rig rig time is the monotonic clock.
"""

from __future__ import annotations

import logging
import math
import os
from contextlib import contextmanager
from dataclasses import dataclass, field

import can

from epsrig.errors import EpsrigError
from rig import loadcell_protocol as P
from rig.backends import open_rig, signal_level
from rig.check_canopen import DriveProbe
from rig.config import RigConfig, config_file
from rig.e2e import CounterCheck, FrameCodec, e2e_check, load_dbc
from rig.transport import CAN_ERRORS, error_text

DURATION = 0.5  # s of rig time the check listens (500 sensor frames at 1 kHz: rate to +-0.2 %)
RATE_TOL = 0.10  # a message or stream rate off by more than this fraction of its nominal rate
LOST_TOL = 0.01  # alive-counter gaps beyond this fraction of the frames: frames are being lost
DEVICES = ("ecu", "linear_motor", "steering_robot", "loadcell")


@dataclass
class Report:
    rig: str
    kind: str
    duration: float
    buses: dict = field(default_factory=dict)
    devices: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        return {"rig": self.rig, "kind": self.kind, "ok": self.ok, "duration": self.duration,
                "buses": self.buses, "devices": self.devices, "problems": self.problems, "notes": self.notes}


def _rate(n: int, span: float) -> float | None:
    return n / span if span > 0 else None


# ---- ECU ----------------------------------------------------------------------------------------
class _MsgTally:
    def __init__(self, codec: FrameCodec, expected: bool):
        self.codec = codec
        self.expected = expected
        self.cycle = (codec.message.cycle_time or 0) * 1e-3 or None
        self.frames = self.crc_errors = self.dlc_errors = 0
        self.cc = CounterCheck() if "AliveCounter" in codec.index else None
        self.has_crc = "CRC" in codec.index
        self.last: tuple | None = None

    def restart(self) -> None:
        """Count from here on (the alive counter's last value stays: no false gap)."""
        self.frames = self.crc_errors = self.dlc_errors = 0
        if self.cc is not None:
            self.cc.repeated = self.cc.lost = 0

    def add(self, data: bytes) -> None:
        self.frames += 1
        c = self.codec
        if len(data) != c.length:
            self.dlc_errors += 1
            return
        if self.has_crc and not e2e_check(data, c.data_id):
            self.crc_errors += 1
            return
        v = c.decode(data)
        if self.cc is not None and not self.cc.accept(v[c.index["AliveCounter"]]):
            return
        self.last = v


class EcuProbe:
    """Tallies the ECU bus: every DBC message except the rig PC's own override command."""

    def __init__(self, ecu_cfg):
        self.cfg = ecu_cfg
        db = load_dbc(config_file(ecu_cfg.dbc, "ecu.dbc"))
        self.msgs = {m.frame_id: _MsgTally(FrameCodec(m), m.name != ecu_cfg.msg_override) for m in db.messages}
        self.status = next((t for t in self.msgs.values() if t.codec.name == ecu_cfg.msg_status), None)

    def on_frame(self, msg: can.Message, t: float) -> bool:
        m = self.msgs.get(msg.arbitration_id)
        if m is None:
            return False
        m.add(bytes(msg.data))
        return True

    def finish(self, span: float) -> tuple[dict, list[str]]:
        doc: dict = {"bus": self.cfg.bus, "window": span, "messages": {}}
        problems: list[str] = []
        seen = sum(m.frames for m in self.msgs.values() if m.expected)
        doc["answers"] = seen > 0
        for m in self.msgs.values():
            name = m.codec.name
            rate = _rate(m.frames, span)
            nominal = 1.0 / m.cycle if m.cycle else None
            d = {"frame_id": f"0x{m.codec.frame_id:X}", "from_ecu": m.expected, "frames": m.frames, "rate": rate, "nominal_rate": nominal,
                 "crc_errors": m.crc_errors, "dlc_errors": m.dlc_errors,
                 "counter_repeated": m.cc.repeated if m.cc else None, "counter_lost": m.cc.lost if m.cc else None}
            doc["messages"][name] = d
            if not m.expected or seen == 0:
                continue
            problems += self._message_problems(m, name, rate, nominal)
        if seen == 0:
            problems.append(f"ecu: no frame from the ECU on bus '{self.cfg.bus}' in {span * 1e3:.0f} ms")
        problems += self._status(doc)
        return doc, problems

    @staticmethod
    def _message_problems(m: _MsgTally, name: str, rate, nominal) -> list[str]:
        out = []
        if m.frames == 0:
            out.append(f"ecu: {name} never seen (expected every {m.cycle * 1e3:.0f} ms)" if m.cycle
                       else f"ecu: {name} never seen")
            return out
        if nominal and abs(rate / nominal - 1.0) > RATE_TOL:
            out.append(f"ecu: {name} at {rate:.0f} Hz, the DBC cycle time says {nominal:.0f} Hz")
        if m.crc_errors:
            out.append(f"ecu: {name}: {m.crc_errors} of {m.frames} frames with a bad E2E CRC")
        if m.dlc_errors:
            out.append(f"ecu: {name}: {m.dlc_errors} of {m.frames} frames with a wrong DLC")
        if m.cc is not None and m.cc.repeated:
            out.append(f"ecu: {name}: alive counter repeated {m.cc.repeated} times (stuck sender)")
        if m.cc is not None and m.cc.lost > LOST_TOL * m.frames:
            out.append(f"ecu: {name}: {m.cc.lost} frames lost (alive counter gaps) of {m.frames}")
        return out

    def _status(self, doc: dict) -> list[str]:
        st = self.status
        if st is None or st.last is None:
            return []
        c, v = st.codec, st.last
        sig = {s.name: s for s in c.message.signals}
        out = []
        if "OverrideState" in c.index:
            state = int(v[c.index["OverrideState"]])
            choices = sig["OverrideState"].choices or {}
            doc["override_state"] = str(choices.get(state, state))
            if state not in (0, 2):
                out.append(f"ecu: {c.name} reports override state {doc['override_state']} while the rig PC "
                           "sends no override")
        flags = [n for n in c.names if n.startswith("Flt_") and v[c.index[n]]]
        doc["fault_flags"] = flags
        out += [f"ecu: {c.name} reports {n}" for n in flags]
        return out


# ---- the check ----------------------------------------------------------------------------------
class Check:
    """One check of an opened (not started) rig; ``run()`` returns the Report."""

    def __init__(self, rig, cfg: RigConfig, duration: float = DURATION):
        self.rig, self.cfg, self.duration = rig, cfg, float(duration)
        rig.backend.run_started(rig.clock.now())  # injected faults count from the first tick
        self.dt = 1.0 / float(cfg.fs)
        self.sent: list[tuple[str, can.Message]] = []  # every frame the check sent (tests assert on it)
        self.bus_state = {n: {"error_frames": 0, "bus_off": False, "send_errors": 0, "recv_errors": 0,
                              "unknown_ids": {}} for n in rig.buses}
        self.bus_problems: list[str] = []
        self.ecu = EcuProbe(cfg.ecu)
        self.drives = {n: DriveProbe(n, n, getattr(cfg, n), config_file(getattr(cfg, n).eds, f"{n}.eds"),
                                     self._sender(getattr(cfg, n).bus))
                       for n in ("linear_motor", "steering_robot")}
        self.listeners = {n: [] for n in rig.buses}
        self.listeners[cfg.ecu.bus].append(self.ecu)
        for d in self.drives.values():
            self.listeners[d.cfg.bus].append(d)
        self.lc_samples: list[float] = []
        self._lc_t = -math.inf

    def _sender(self, bus_name: str):
        bus = self.rig.buses[bus_name]

        def send(msg: can.Message) -> bool:
            self.sent.append((bus_name, msg))
            try:
                bus.send(msg)
                return True
            except CAN_ERRORS as e:  # bus-off, or the interface went away
                st = self.bus_state[bus_name]
                st["send_errors"] += 1
                if st["send_errors"] == 1:
                    self.bus_problems.append(f"bus {bus_name}: cannot send: {error_text(e)}")
                return False
        return send

    def _pump(self) -> None:
        t = self.rig.clock.now()
        for name, bus in self.rig.buses.items():
            while (msg := self._recv(name, bus)) is not None:
                if msg.is_error_frame:
                    self._error_frame(name, msg)
                    continue
                if not any(p.on_frame(msg, t) for p in self.listeners[name]):
                    u = self.bus_state[name]["unknown_ids"]
                    u[f"0x{msg.arbitration_id:X}"] = u.get(f"0x{msg.arbitration_id:X}", 0) + 1
        lc = self.rig.loadcell
        lc.poll(t)
        if lc.t_update > self._lc_t:
            self._lc_t = lc.t_update
            self.lc_samples.append(lc.F_r)

    def _recv(self, name: str, bus) -> can.Message | None:
        """The next frame of `bus`; an interface that fails to receive is a problem, said once."""
        try:
            return bus.recv(0)
        except CAN_ERRORS as e:
            st = self.bus_state[name]
            st["recv_errors"] += 1
            if st["recv_errors"] == 1:
                self.bus_problems.append(f"bus {name}: cannot receive: {error_text(e)}")
            return None

    def _error_frame(self, name: str, msg: can.Message) -> None:
        st = self.bus_state[name]
        st["error_frames"] += 1
        if msg.arbitration_id & 0x040 and not st["bus_off"]:
            st["bus_off"] = True
            self.bus_problems.append(f"bus {name}: CAN controller bus-off")
        elif st["error_frames"] == 1 and not st["bus_off"]:
            self.bus_problems.append(f"bus {name}: CAN error frame (class 0x{msg.arbitration_id:X})")

    def step(self) -> None:
        self.rig.idle_tick()
        self._pump()

    def wait_until(self, pred, timeout: float, what: str) -> None:
        """Ticks until pred() or `timeout` s of rig time (EpsrigError(what))."""
        for _ in range(max(1, int(math.ceil(timeout / self.dt))) + 1):
            if pred():
                return
            self.step()
        if not pred():
            raise EpsrigError(f"{what} (within {timeout:.3g} s)")

    def run(self) -> Report:
        cfg = self.cfg
        rep = Report(cfg.name, cfg.kind, self.duration)
        lc_doc, lc_problems, lc_state = self._loadcell_open()
        t0 = self.rig.clock.now()
        self._pump()  # what queued up while the rig was opened: heartbeats and EMCY count, ECU rates not
        for m in self.ecu.msgs.values():
            m.restart()
        if lc_state is not None:
            lc_state = self._loadcell_start(lc_doc, lc_problems)
        for d in self.drives.values():
            d.probe(self.wait_until, self.rig.clock.now)
        t_listen = self.rig.clock.now()  # every stream is on from here: a full window for each
        while self.rig.clock.now() < t_listen + self.duration - 1e-9:
            self.step()
        t_end = self.rig.clock.now()
        ecu_doc, ecu_problems = self.ecu.finish(t_end - t0)
        if lc_state is not None:
            self._loadcell_finish(lc_doc, lc_problems, lc_state, t_end)
        for d in self.drives.values():  # the window is closed: what follows is not measured
            d.restore(self.wait_until)
        if lc_state is not None:
            self._loadcell_restore(lc_problems, lc_state)
        rep.devices["ecu"] = ecu_doc
        rep.problems += ecu_problems
        for name, d in self.drives.items():
            d.finish(t_end, self.dt)
            rep.devices[name] = d.doc
            rep.problems += d.problems
            rep.notes += d.notes
        rep.devices["loadcell"] = lc_doc
        rep.problems += lc_problems
        for name, st in self.bus_state.items():
            b = cfg.buses[name]
            rep.buses[name] = {"interface": b.interface, "channel": b.channel, "bitrate": b.bitrate, "open": True, **st}
        rep.problems = self.bus_problems + rep.problems
        return rep

    # ---- load cell ------------------------------------------------------------------------------
    def _loadcell_open(self):
        lc = self.rig.loadcell
        doc = {"port": lc.port_path, "answers": False, "frames": 0, "rate": None,
               "nominal_rate": float(self.cfg.loadcell.rate), "tared": None, "tare_offset": None}
        try:
            lc.open()
        except EpsrigError as e:
            return doc, [str(e)], None
        return doc, [], {}

    def _loadcell_start(self, doc: dict, problems: list) -> dict | None:
        lc, cfg = self.rig.loadcell, self.cfg.loadcell
        try:
            lc.command(P.INFO_REQ, b"", self.wait_until)
            info = dict(lc.info or {})
            doc.update(answers=True, info=info)
            state = {"was_streaming": bool(info.get("streaming")), "rate0": info.get("rate")}
            if not state["was_streaming"]:
                lc.command(P.SET_RATE, int(round(cfg.rate)).to_bytes(2, "little"), self.wait_until)
                lc.command(P.START, b"", self.wait_until)
        except EpsrigError as e:  # a port that failed says how, not only that nothing answered
            problems.append(f"loadcell: {lc.transport.details[0]}" if lc.transport.details else str(e))
            return None
        state.update(t0=self.rig.clock.now(), frames0=lc.stats["frames"])
        return state

    def _loadcell_finish(self, doc: dict, problems: list, state: dict, t_end: float) -> None:
        lc, cfg = self.rig.loadcell, self.cfg.loadcell
        frames = lc.stats["frames"] - state["frames0"]
        span = t_end - state["t0"]
        rate = _rate(frames, span)
        xs = self.lc_samples
        mean = sum(xs) / len(xs) if xs else None
        std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else None
        st = lc.status
        doc.update(window=span, frames=frames, rate=rate, nominal_rate=float(cfg.rate), crc_errors=lc.stats["crc_errors"],
                   garbage_bytes=lc.stats["garbage_bytes"], lost_samples=lc.stats["lost_samples"],
                   tared=bool(st & P.ST_TARED), tare_offset=doc.get("info", {}).get("tare_offset"),
                   F_r_mean=mean, F_r_std=std, status=f"0x{st:02X}")
        if frames == 0:
            problems.append(f"loadcell: no DATA frame in {span * 1e3:.0f} ms after START on {lc.port_path}")
        elif abs(rate / cfg.rate - 1.0) > RATE_TOL:
            problems.append(f"loadcell: stream at {rate:.0f} Hz, loadcell.rate is {cfg.rate:.0f} Hz")
        if lc.stats["crc_errors"] or lc.stats["garbage_bytes"]:
            problems.append(f"loadcell: {lc.stats['crc_errors']} checksum errors, {lc.stats['garbage_bytes']} "
                            f"garbage bytes in {span * 1e3:.0f} ms on {lc.port_path}")
        if lc.stats["lost_samples"] > LOST_TOL * max(frames, 1):
            problems.append(f"loadcell: {lc.stats['lost_samples']} samples lost (sample counter gaps)")
        if st & P.ST_ADC_FAULT:
            problems.append("loadcell: amplifier reports an ADC fault")
        if st & P.ST_OVERLOAD:
            problems.append("loadcell: amplifier reports overload")
        if frames and not st & P.ST_TARED and not cfg.tare_on_start:
            problems.append("loadcell: not tared and loadcell.tare_on_start = false")

    def _loadcell_restore(self, problems: list, state: dict) -> None:
        lc, cfg = self.rig.loadcell, self.cfg.loadcell
        try:
            if not state["was_streaming"]:
                lc.command(P.STOP, b"", self.wait_until)
                if state["rate0"] and state["rate0"] != int(round(cfg.rate)):
                    lc.command(P.SET_RATE, int(state["rate0"]).to_bytes(2, "little"), self.wait_until)
        except EpsrigError as e:
            problems.append(f"{e} (restoring the amplifier's stream state)")


def _open_lab_buses(cfg: RigConfig) -> tuple[dict, list[str]]:
    """Every bus the devices use, opened once on its own: each one that cannot open is a problem."""
    from rig.backend import open_bus

    used = sorted({cfg.ecu.bus, cfg.linear_motor.bus, cfg.steering_robot.bus})
    buses, problems = {}, []
    for n in used:
        b = cfg.buses[n]
        doc = {"interface": b.interface, "channel": b.channel, "bitrate": b.bitrate, "open": False}
        try:
            open_bus(n, b).shutdown()
            doc["open"] = True
        except EpsrigError as e:
            problems.append(str(e))
        buses[n] = doc
    port = cfg.loadcell.port
    if port != "auto" and not os.path.exists(port):
        problems.append(f"loadcell.port {port!r}: cannot open: no such device")
    return buses, problems


@contextmanager
def opened_rig(cfg: RigConfig, seed: int = 0, faults=None):
    """The rig of `cfg` opened for a check (never started), closed after; the drivers' warnings
    are held back meanwhile (they repeat what the report says)."""
    rig_log = logging.getLogger("rig")
    level = rig_log.level
    rig_log.setLevel(logging.ERROR)
    try:
        rig = open_rig(cfg, seed=seed, faults=faults)
        try:
            yield rig
        finally:
            rig.close()
    finally:
        rig_log.setLevel(level)


def check_rig(cfg: RigConfig, seed: int = 0, faults=None, duration: float = DURATION) -> Report:
    """Open the rig of `cfg` (not started), check every device, close it."""
    if not duration > 0:
        raise EpsrigError(f"--duration must be > 0 s (got {duration})")
    if faults and cfg.kind != "sim":
        raise EpsrigError("--fault: fault injection exists only on the simulated rig (kind = 'sim')")
    if signal_level(cfg):
        raise EpsrigError("check: the signal-level rig (transport = 'direct') has no buses or serial port "
                          "to check; use --rig sim")
    # the files the config names, before any bus opens (a failing open_rig leaves its buses open)
    config_file(cfg.ecu.dbc, "ecu.dbc")
    for n in ("linear_motor", "steering_robot"):
        config_file(getattr(cfg, n).eds, f"{n}.eds")
    if cfg.kind != "sim":
        buses, problems = _open_lab_buses(cfg)
        if problems:
            rep = Report(cfg.name, cfg.kind, duration, buses=buses, problems=problems)
            rep.devices = {d: {"answers": None, "not_probed": "a bus or port of the rig cannot open"} for d in DEVICES}
            return rep
    with opened_rig(cfg, seed, faults) as rig:
        return Check(rig, cfg, duration).run()
