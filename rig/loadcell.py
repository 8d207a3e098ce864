"""Load-cell amplifier client over pyserial (protocol: ``rig/loadcell_protocol.py``).

``open()`` opens the configured port with pyserial's ``serial_for_url`` (``loadcell.port``,
``loadcell.baudrate``): a device file (a USB adapter, the simulated rig's pseudo-terminal) or a URL of
a pyserial protocol handler (the lockstep simulation's in-memory line). A device file is read through
its file descriptor (``os.read``: pyserial's ``read`` adds a ``select`` per call on the 1 kHz path),
a URL port through its ``Serial`` API; ``start(wait_until)`` stops a running
stream, sets the rate, tares (optional) and starts the stream, each command confirmed by its ACK.
``poll(t)`` reads whatever bytes are there (non-blocking), parses frames with resynchronisation
after garbage, and updates ``F_r`` (N) and ``t_update`` (rig time of the last valid DATA frame).

Garbage, CRC errors and sample-counter gaps never raise: they are counted (``stats``) and logged;
``garbage_fault_bytes`` skipped bytes within 100 ms add one fault message (at most one per second).
A port that fails (a read or write error, or a device file that hung up: an unplugged USB adapter)
is one ``transport`` fault message naming the port; it is not read again.
"""

from __future__ import annotations

import logging
import math
import os
import select
import sys

if sys.platform != "win32":
    import fcntl
    import termios

import serial

from epsrig.errors import EpsrigError
from rig import loadcell_protocol as P
from rig.ecu import RigFault
from rig.transport import TransportFaults

log = logging.getLogger("rig.loadcell")


class LoadcellClient:
    def __init__(self, cfg, port: str, clock, faults: list):
        self.cfg = cfg
        self.port_path = port
        self.clock = clock
        self.faults = faults
        self.port: serial.Serial | None = None
        self.fd = -1
        self.parser = P.FrameParser()
        self.F_r = math.nan
        self.status = 0
        self.seq = -1
        self.t_update = -math.inf
        self.acks: list[tuple[int, int]] = []
        self.info: dict | None = None
        self.bytes_read = 0
        self.stats = {"frames": 0, "lost_samples": 0, "garbage_bytes": 0, "crc_errors": 0, "overload": 0}
        self._win_t = 0.0
        self._win_garbage = 0
        self._t_last_fault = -math.inf
        self.raw: list[tuple[float, bytes, bool]] | None = None  # (t, data, is_rx) when capturing
        self.label = f"serial port '{port}' of the load cell"
        self.transport = TransportFaults(faults, clock)
        self.failed = False  # the port went away: not read or written again
        self._hup: select.poll | None = None
        self._tty = False
        self._inq = bytearray(4)

    def open(self) -> None:
        try:
            self.port = serial.serial_for_url(self.port_path, baudrate=self.cfg.baudrate, timeout=0,
                                              write_timeout=0.2)
        except (serial.SerialException, OSError, ValueError) as e:
            raise EpsrigError(f"loadcell.port {self.port_path!r}: cannot open: {e}") from None
        if isinstance(self.port, serial.Serial):  # the platform's device-file port
            self.fd = self.port.fileno()
            os.set_blocking(self.fd, False)
            self._tty = os.isatty(self.fd)
            if hasattr(select, "poll"):  # hang-up check of a read that returned nothing
                self._hup = select.poll()
                self._hup.register(self.fd, select.POLLIN)

    def close(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except Exception:  # noqa: BLE001 - teardown
                pass
            self.port = None
        self.fd = -1

    def _waiting(self) -> bool:
        """Bytes are ready in the tty (FIONREAD). Asked before reading because a read (or poll) of
        a tty whose bytes the kernel has not yet moved out of its flip buffer waits for the tty
        worker, a normal-priority kernel thread: on a busy machine that is milliseconds in the
        tick. Not yet moved means the next tick reads them. An error (a hung-up port) is left
        for the read to report."""
        try:
            fcntl.ioctl(self.fd, termios.FIONREAD, self._inq)
        except OSError:
            return True
        return self._inq != b"\0\0\0\0"

    # ---- commands -------------------------------------------------------------------------------
    def send_command(self, ftype: int, payload: bytes = b"") -> None:
        data = P.encode_frame(ftype, payload)
        if self.failed:
            return
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as e:
            self._lost("write", e)
            return
        if self.raw is not None:
            self.raw.append((self.clock.now(), data, False))

    def command(self, ftype: int, payload: bytes, wait_until) -> None:
        """Send a command and wait for its ACK (EpsrigError on timeout or a refusal)."""
        self.acks.clear()
        self.send_command(ftype, payload)
        name = P.COMMAND_NAMES.get(ftype, hex(ftype))
        wait_until(lambda: any(a[0] == ftype for a in self.acks), self.cfg.command_timeout,
                   f"loadcell: no answer to {name} on {self.port_path}")
        res = next(a[1] for a in self.acks if a[0] == ftype)
        if res != P.ACK_OK:
            raise EpsrigError(f"loadcell: {name} refused (code {res}); check loadcell.rate / baudrate")

    def start(self, wait_until) -> None:
        cfg = self.cfg
        self.command(P.STOP, b"", wait_until)
        self.command(P.SET_RATE, int(round(cfg.rate)).to_bytes(2, "little"), wait_until)
        self.command(P.START, b"", wait_until)
        if cfg.tare_on_start:
            self.tare(wait_until)

    def tare(self, wait_until) -> None:
        n = self.cfg.tare_samples
        self.command(P.TARE, n.to_bytes(2, "little"), wait_until)
        wait_until(lambda: bool(self.status & P.ST_TARED) and not self.status & P.ST_TARING,
                   max(self.cfg.command_timeout, 4 * n / self.cfg.rate), "loadcell: tare did not complete")

    # ---- cyclic ---------------------------------------------------------------------------------
    def poll(self, t: float) -> int:
        """Read and parse what arrived; returns the number of bytes read."""
        try:
            if self.fd >= 0:
                if self._tty and not self._waiting():
                    return 0
                data = os.read(self.fd, 65536)
                if not data and self._hung_up():
                    raise serial.SerialException("the device hung up (disconnected?): read gives end of file")
            elif self.port is not None and not self.failed:
                data = self.port.read(65536)
            else:
                return 0
        except BlockingIOError:
            return 0
        except (serial.SerialException, OSError) as e:
            self._lost("read", e)
            return 0
        if not data:
            return 0
        self.bytes_read += len(data)
        if self.raw is not None:
            self.raw.append((t, data, True))
        p = self.parser
        g0, c0 = p.garbage_bytes, p.crc_errors
        for ftype, payload in p.feed(data):
            if ftype == P.DATA:
                seq, F, status = P.decode_data(payload)
                if self.seq >= 0:
                    gap = ((seq - self.seq) & 0xFFFF) - 1
                    if gap:
                        self.stats["lost_samples"] += gap
                self.seq = seq
                self.F_r = F * self.cfg.scale
                if status & P.ST_OVERLOAD and not self.status & P.ST_OVERLOAD:
                    self.stats["overload"] += 1
                    self._fault("overload", "amplifier reports overload")
                self.status = status
                self.t_update = t
                self.stats["frames"] += 1
            elif ftype == P.ACK:
                self.acks.append((payload[0], payload[1]))
            elif ftype == P.INFO:
                self.info = {"rate": int.from_bytes(payload[0:2], "little"), "streaming": bool(payload[2]),
                             "tare_offset": int.from_bytes(payload[3:7], "little", signed=True) * 1e-3,
                             "firmware": payload[7]}
        g = p.garbage_bytes - g0
        if g or p.crc_errors != c0:
            self.stats["garbage_bytes"] = p.garbage_bytes
            self.stats["crc_errors"] = p.crc_errors
            log.debug("loadcell: %d garbage bytes skipped", g)
            if t - self._win_t > 0.1:
                self._win_t, self._win_garbage = t, 0
            self._win_garbage += g
            if self._win_garbage >= self.cfg.garbage_fault_bytes and t - self._t_last_fault > 1.0:
                self._t_last_fault = t
                self._fault("loadcell_garbage", f"garbage on the serial line ({self._win_garbage} bytes "
                            f"skipped within 100 ms, {p.crc_errors} CRC errors so far)")
        return len(data)

    def _hung_up(self) -> bool:
        """The device file hung up: a tty in non-blocking raw mode reads nothing either way, poll
        tells (POLLHUP / POLLERR, as pyserial checks)."""
        if self._hup is None:
            return False
        return any(ev & (select.POLLHUP | select.POLLERR) for _, ev in self._hup.poll(0))

    def _lost(self, op: str, e: BaseException) -> None:
        self.failed = True
        self.fd = -1  # nothing more is read from it (also ends the rig's wait for the emulator's bytes)
        self.transport.failed("loadcell", self.label, op, e)

    def _fault(self, kind: str, detail: str) -> None:
        log.warning("loadcell: %s", detail)
        self.faults.append(RigFault(self.clock.now(), "loadcell", kind, detail))
