"""The Rig: the only thing the procedure engine touches (one tick: read, send, advance).

    from rig.backends import load_rig, open_rig           # the backend is chosen there
    from rig.rig import Command
    rig = open_rig(load_rig("sim"), seed=0, faults=[("ecu_silent", 3.0)], realtime=False)
    rig.start()
    while ...:
        rd = rig.read()                       # Reading (latest decoded values, ages, faults)
        rig.send(Command(True, 0.5, LM_FORCE, -800.0, ROBOT_VELOCITY, 1.0))
        rig.advance()                         # one tick
    t_safe = rig.safe_state()                 # blocks (advancing ticks) until safe, <= 20 ms
    frames, chunks = rig.drain_raw()
    rig.close()

One tick (``advance``), the same code for the simulated and the real rig:

1. the latest ``Command`` goes to the drivers (``rig.control.RigControl``, the same code as the
   signal-level rig's): override frame (E2E), RPDOs, then one SYNC per drives bus (the SYNC
   producer is the tick);
2. the backend's ``step`` (``rig.backend``): on the simulated rig the world steps (emulators read
   those frames, plant physics, emulators send sensor frames / TPDOs / DATA frames);
3. the clock ticks: virtual (lockstep, no sleeping) or monotonic (sleeps to the next deadline);
4. every bus is pumped (``recv(timeout=0)`` until empty) and each frame dispatched by id to its
   driver; frames of canopen services (SDO, NMT/heartbeat, EMCY) go to ``canopen.Network.notify``;
   the load-cell port is read (in the simulation, until every byte the emulator wrote arrived: a
   lockstep barrier, so the result never depends on pty timing);
5. supervision: heartbeat consumer timeouts.

Start-up (``start``): NMT, PDO configuration and the CiA 402 state machine use canopen's blocking
SDO client.  In the lockstep simulation every frame the rig sends triggers the backend's
``service()`` at once (its send hook), so an SDO request is answered before canopen waits for it:
start-up is synchronous, single-threaded and deterministic.  Waits that need time to pass (boot-up,
tare) step whole ticks.  On hardware (and with ``sim_bus="python-can"``) a background thread pumps
the buses during start-up only; the tick loop never uses threads.

Time: ``Reading.t`` is rig time since the end of ``start()`` (t = 0 of the run and of
``--fault KIND@SECONDS``).
"""

from __future__ import annotations

import logging
import math
import select
import threading
import time
from collections.abc import Callable

import can
import canopen

from epsrig.errors import EpsrigError
from rig.backend import Backend, HardwareBackend
from rig.can_frame import data_frame
from rig.cia402 import Cia402Drive
from rig.command import (  # noqa: F401 - the rig's data types, re-exported
    LM_FORCE,
    LM_OFF,
    LM_POSITION,
    NAN,
    ROBOT_FREE,
    ROBOT_POSITION,
    ROBOT_VELOCITY,
    STREAMS,
    Command,
    Reading,
)
from rig.config import RigConfig, config_file
from rig.control import RigControl
from rig.ecu import EcuClient, RigFault
from rig.loadcell import LoadcellClient
from rig.transport import CAN_ERRORS, TransportFaults, can_bus_label, error_text

log = logging.getLogger("rig")


class _RigNetwork(canopen.Network):
    """canopen Network without a notifier thread; frames go out through the rig's recorder."""

    def __init__(self, bus, tx):
        super().__init__(bus)
        self._tx = tx

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if remote or can_id > 0x7FF:
            self._tx(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF,
                                 is_remote_frame=remote, check=False))
        else:  # SYNC every tick, SDO / NMT requests: a copy of canopen's bytes
            self._tx(data_frame(can_id, bytearray(data)))


class Rig:
    """The drivers of every device on `backend`'s buses, ticked by `clock` (see module docstring)."""

    def __init__(self, cfg: RigConfig, backend: Backend, clock):
        self.cfg = cfg
        self.dt = 1.0 / float(cfg.fs)
        self.clock = clock
        self.backend = backend
        self.faults: list[RigFault] = []
        self.transport = TransportFaults(self.faults, clock)  # an interface failing mid-run: reported once
        self._raw_can: list | None = [] if cfg.log_raw else None
        self._closed = False
        self._err_reported: set[str] = set()  # bus problems reported once each
        self.stats = {"unknown_frames": 0, "error_frames": 0, "handler_errors": 0, "send_ignored": 0}
        self.buses = backend.buses
        self.ecu = EcuClient(self.buses[cfg.ecu.bus], cfg.ecu, config_file(cfg.ecu.dbc, "ecu.dbc"),
                             self.clock, tx=self._sender(cfg.ecu.bus), faults=self.faults)
        self.ecu.T_limit = cfg.limits.T_override_max
        self.networks: dict[str, _RigNetwork] = {}
        for dcfg in (cfg.linear_motor, cfg.steering_robot):
            if dcfg.bus not in self.networks:
                self.networks[dcfg.bus] = _RigNetwork(self.buses[dcfg.bus], self._sender(dcfg.bus))
        self.lm = Cia402Drive("linear_motor", "linear_motor", self.networks[cfg.linear_motor.bus],
                              cfg.linear_motor, config_file(cfg.linear_motor.eds, "linear_motor.eds"),
                              self.clock, self.faults, tx=self._sender(cfg.linear_motor.bus))
        self.robot = Cia402Drive("steering_robot", "steering_robot", self.networks[cfg.steering_robot.bus],
                                 cfg.steering_robot,
                                 config_file(cfg.steering_robot.eds, "steering_robot.eds"),
                                 self.clock, self.faults, tx=self._sender(cfg.steering_robot.bus))
        self.loadcell = LoadcellClient(cfg.loadcell, backend.loadcell_port, self.clock, self.faults)
        if cfg.log_raw:
            self.loadcell.raw = []
        self.control = RigControl(cfg, clock, self.ecu, self.lm, self.robot, self.loadcell, self.faults,
                                  self.stats)
        self._build_dispatch()
        self._lock = threading.RLock()
        self._bg: threading.Thread | None = None
        self._bg_stop = False
        self._in_service = False

    # ---- buses ----------------------------------------------------------------------------------
    def _sender(self, bus_name: str):
        bus = self.buses[bus_name]
        raw = self._raw_can
        clock = self.clock
        label = can_bus_label(bus_name, self.cfg.buses[bus_name])
        failed = self.transport.failed

        def tx(msg: can.Message) -> None:
            try:
                bus.send(msg)
            except CAN_ERRORS as e:  # reported naming the interface; the driver counts its lost frame
                failed(bus_name, label, "send", e)
                raise can.CanOperationError(error_text(e)) from e
            if raw is not None:
                raw.append((bus_name, clock.now() - self.control.t0, msg.arbitration_id, msg.is_extended_id,
                            msg.data, False))
        return tx

    def _build_dispatch(self) -> None:
        cfg = self.cfg
        self._pumps = []
        for name, bus in self.buses.items():
            table: dict = {}
            parts = []
            if cfg.ecu.bus == name:
                parts.append(self.ecu.handlers())
            for d in (self.lm, self.robot):
                if d.cfg.bus == name:
                    parts.append(d.handlers())
            for p in parts:
                clash = set(table) & set(p)
                if clash:
                    raise EpsrigError(f"rig config [buses.{name}]: CAN id 0x{min(clash):X} used by two devices")
                table.update(p)
            net = self.networks.get(name)
            self._pumps.append((name, bus, table, net, self.ecu if cfg.ecu.bus == name else None,
                                can_bus_label(name, cfg.buses[name])))

    def _pump(self) -> None:
        t = self.clock.now()
        raw = self._raw_can
        t_rel = t - self.control.t0
        for name, bus, table, net, ecu, label in self._pumps:
            recv = bus.recv
            while True:
                try:
                    msg = recv(0)
                except CAN_ERRORS as e:  # the interface went away: the rest of the rig keeps ticking
                    self.transport.failed(name, label, "receive", e)
                    break
                if msg is None:
                    break
                aid = msg.arbitration_id
                if raw is not None:
                    raw.append((name, t_rel, aid, msg.is_extended_id, msg.data, True))
                try:
                    if msg.is_error_frame:
                        self._on_error_frame(name, msg, t)
                        continue
                    h = table.get(aid)
                    if h is not None:
                        h(msg, t)
                    elif net is not None and aid in net.subscribers:
                        net.notify(aid, msg.data, t)
                    else:
                        self.stats["unknown_frames"] += 1
                        if ecu is not None:
                            ecu.on_unknown(msg, t)
                        log.debug("bus %s: unknown frame id 0x%X", name, aid)
                except Exception as e:  # noqa: BLE001 - a malformed frame must never stop the rig
                    self.stats["handler_errors"] += 1
                    log.warning("bus %s: frame 0x%X not handled: %s: %s", name, aid, type(e).__name__, e)

    def _on_error_frame(self, name: str, msg, t: float) -> None:
        self.stats["error_frames"] += 1
        key = f"error:{name}"
        if key not in self._err_reported:
            self._err_reported.add(key)
            busoff = msg.arbitration_id & 0x040
            detail = (f"CAN bus '{name}': controller bus-off" if busoff
                      else f"CAN bus '{name}': error frame (class 0x{msg.arbitration_id:X})")
            log.warning(detail)
            self.faults.append(RigFault(t, name, "bus_off" if busoff else "bus_error", detail))

    def _poll_serial(self, t: float) -> None:
        lc = self.loadcell
        lc.poll(t)
        want = self.backend.serial_written()
        if want is not None:
            end = None
            while lc.bytes_read < want and lc.fd >= 0:
                if end is None:
                    end = time.monotonic() + 0.2
                elif time.monotonic() > end:
                    log.warning("loadcell: pty did not deliver %d bytes", want - lc.bytes_read)
                    break
                select.select([lc.fd], [], [], 0.002)
                lc.poll(t)

    # ---- start-up -------------------------------------------------------------------------------
    def _service_now(self) -> None:
        if self._in_service:
            return
        self._in_service = True
        try:
            self.backend.service()
            self._pump()
        finally:
            self._in_service = False

    def _service_and_poll(self) -> None:
        self._service_now()
        self._poll_serial(self.clock.now())

    def wait_until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Until pred() holds, or EpsrigError(what) after `timeout` s: whole ticks of rig time in
        lockstep, the start-up pump thread's ticks on hardware."""
        if self._bg is None:  # lockstep: deterministic, ticks of rig time
            self.control.wait_ticks(pred, timeout, what, self._service_and_poll, self._cycle)
            return
        end = time.monotonic() + timeout
        while True:
            with self._lock:
                self.loadcell.poll(self.clock.now())
                if pred():
                    return
            if time.monotonic() > end:
                raise EpsrigError(f"{what} (within {timeout:.3g} s)")
            time.sleep(0.001)

    def _bg_loop(self) -> None:
        while not self._bg_stop:
            with self._lock:
                # full ticks: override frames (enable off), SYNC once the drives run, bus pumping;
                # the monotonic clock paces them on hardware, the simulated world runs along
                self._cycle()
            time.sleep(0.0002)

    def start(self) -> None:
        """NMT, drives to OPERATION ENABLED, load-cell stream on (tared), ECU alive."""
        if self.control.started:
            return
        self._in_service = False
        lockstep = self.backend.lockstep
        if lockstep:
            self.backend.set_send_hook(self._service_now)
        else:
            self._bg_stop = False
            self._bg = threading.Thread(target=self._bg_loop, name="rig-startup-pump", daemon=True)
            self._bg.start()
        try:
            self.loadcell.open()
            self.control.configure_devices(self.wait_until, "frames")
            self.wait_until(lambda: self.lm.t_update > -math.inf and self.robot.t_update > -math.inf,
                            0.1, "drives: no TPDOs after NMT start")
        finally:
            if lockstep:
                self.backend.set_send_hook(None)
            else:
                self._bg_stop = True
                self._bg.join(2.0)
                self._bg = None
        if self._raw_can is not None:
            self._raw_can.clear()  # start-up traffic is not part of the run log
        if self.loadcell.raw is not None:
            self.loadcell.raw.clear()
        self.backend.run_started(self.control.begin_run())

    # ---- the tick -------------------------------------------------------------------------------
    def send(self, cmd: Command) -> None:
        """The command for the next tick (`RigControl.send`)."""
        self.control.send(cmd)

    def _cycle(self) -> None:
        t = self.clock.now()
        # the serial link: what the amplifier sent during the previous tick (one tick of transport
        # latency, like a USB-serial adapter; the pty's kernel work has had a tick to finish)
        self._poll_serial(t)
        self.control.outputs(t)
        for name, net in self.networks.items():
            try:
                net.send_message(net.sync.cob_id, b"")  # SYNC producer: one per tick
            except can.CanError as e:
                key = f"sync:{name}"
                if key not in self._err_reported:
                    self._err_reported.add(key)
                    self.faults.append(RigFault(t, name, "bus_off", f"cannot send SYNC on '{name}': {e}"))
        self.backend.step(t)
        self.clock.tick()
        self._pump()
        t1 = self.clock.now()
        if not self.backend.simulated:
            self.loadcell.poll(t1)  # hardware: take what is there now as well
        raw = self._raw_can
        if raw is not None and len(raw) > 200000:  # nobody drains: keep memory bounded
            self.stats["raw_dropped"] = self.stats.get("raw_dropped", 0) + len(raw)
            raw.clear()
        self.control.supervise(t1)

    def advance(self) -> None:
        """One engine tick (see module docstring)."""
        self.control.advance(self._cycle)

    def idle_tick(self) -> None:
        """One tick in which the rig sends nothing (a check listens to the buses itself): the
        devices step, the clock ticks, the load-cell bytes of the tick are read."""
        self.backend.step(self.clock.now())
        self.clock.tick()
        self._poll_serial(self.clock.now())

    def read(self) -> Reading:
        """Latest decoded values, ages and new faults: the rig's one Reading, filled in place
        (`RigControl.read`)."""
        return self.control.read()

    def safe_state(self, timeout: float = 0.05) -> float:
        """The safe-state sequence, ticking until confirmed (`RigControl.safe_state`)."""
        return self.control.safe_state(self._cycle, timeout)

    # ---- raw frames, close ----------------------------------------------------------------------
    def drain_raw(self) -> tuple[list, list]:
        """(can_frames, serial_chunks) since the last call: frames as (bus, t, arbitration_id,
        is_extended, data, is_rx); chunks as (device, t, data) with device 'loadcell' (received)
        or 'loadcell_tx' (sent)."""
        frames: list = []
        if self._raw_can is not None:
            frames, self._raw_can[:] = list(self._raw_can), []
        chunks: list = []
        raw = self.loadcell.raw
        if raw:
            t0 = self.control.t0
            chunks = [("loadcell" if rx else "loadcell_tx", t - t0, d) for t, d, rx in raw]
            raw.clear()
        return frames, chunks

    def close(self) -> None:
        """The safe state (when the run has not reached it), then the load-cell port, the buses and
        the backend."""
        if self._closed:
            return
        self._closed = True
        self.control.settle(self._cycle)
        self.loadcell.close()
        for b in self.buses.values():
            try:
                b.shutdown()
            except Exception:  # noqa: BLE001
                pass
        self.backend.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_lab_rig(cfg: RigConfig, clock, *, seed: int, faults: list, sim_bus: str, loadcell_link: str) -> Rig:
    """The lab rig (`rig.backends.BACKENDS` entry "lab"): the drivers on the interfaces of [buses]
    and the amplifier's serial device. The simulated world's options do not apply (`open_rig`
    refuses faults on it)."""
    return Rig(cfg, HardwareBackend(cfg), clock)
