"""Emulated load-cell amplifier on a serial line (protocol: ``rig/loadcell_protocol.py``).

Two links, the same bytes: ``link="pty"`` - ``os.openpty()`` gives a master/slave pair; the
emulator owns the master, the driver opens the slave *path* (``port``, e.g. ``/dev/pts/7``) with
pyserial exactly like a USB-serial adapter (what a realtime run and driver development need);
``link="url"`` - an in-memory line (``rig.sim.protocol_epsrigsim``) the driver opens through
pyserial's URL mechanism (``port`` = ``epsrigsim://loadcell/...``): no system calls, for lockstep.  Per tick the emulator reads and answers commands, and while streaming emits DATA frames
at the configured rate from the plant's measured load-cell force (``Plant.measure()["F_r"]``).

The amplifier models: tare (average of the next n samples, subtracted from then on), rate limited
by the line (``rate * 12 bytes * 10 bit`` must fit the baud rate, else the SET_RATE is refused),
overload status bit, sample counter.  Fault injection: ``dropout`` (the amplifier goes quiet: no
frames, no answers), ``garbage`` (random bytes - seeded - interleaved with and inside frames,
like a noisy line) and ``hang_up()`` (the line goes away: the driver's port fails).
"""

from __future__ import annotations

import os
import select
import tty

import numpy as np

from rig import loadcell_protocol as P
from rig.sim.protocol_epsrigsim import MemoryLine

LINKS = ("pty", "url")


class LoadcellAmplifier:
    """What the amplifier does with the measured force, whatever the line: tare (the mean of the
    next n samples, subtracted from then on), the sample rate, the sample counter, the overload bit."""

    def __init__(self, overload: float):
        self.overload = float(overload)
        self.rate = 1000.0
        self.streaming = False
        self.seq = 0
        self.n_due = 0.0
        self.tare_offset = 0.0
        self.tared = False
        self.tare_n = 0
        self.tare_acc: list[float] = []
        self.dropout = False

    def samples(self, F_meas: float, dt: float) -> list[tuple[int, float, int]]:
        """The samples (seq, F in N, status bits) taken in a tick of dt; none while not streaming."""
        if self.tare_n:
            self.tare_acc.append(F_meas)
            if len(self.tare_acc) >= self.tare_n:
                self.tare_offset = sum(self.tare_acc) / len(self.tare_acc)
                self.tare_n = 0
                self.tared = True
        if not self.streaming:
            return []
        n_due = self.n_due + self.rate * dt
        out = []
        if n_due >= 1.0 - 1e-9:
            # the status bits and the tared force are those of the tick: the same for its samples
            status = ((P.ST_OVERLOAD if abs(F_meas) > self.overload else 0)
                      | (P.ST_TARED if self.tared else 0) | (P.ST_TARING if self.tare_n else 0))
            F = F_meas - self.tare_offset
            seq = self.seq
            while n_due >= 1.0 - 1e-9:
                n_due -= 1.0
                out.append((seq, F, status))
                seq = (seq + 1) & 0xFFFF
            self.seq = seq
        self.n_due = n_due
        return out


class LoadcellEmulator(LoadcellAmplifier):
    """The amplifier on a serial line (module docstring)."""

    def __init__(self, baudrate: int, overload: float, seed: int = 0, link: str = "pty"):
        super().__init__(overload)
        if link not in LINKS:
            raise ValueError(f"load-cell link {link!r} unknown (known: {', '.join(LINKS)})")
        self.link = link
        self.line: MemoryLine | None = None
        self.master = self.slave = -1
        if link == "url":
            self.line = MemoryLine("loadcell")
            self.port = self.line.url
        else:
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            tty.setraw(self.master)
            os.set_blocking(self.master, False)
            # readiness check before the per-tick read: the driver sends commands rarely, and a
            # poll(0) is cheaper than a read that fails with EAGAIN (an exception per tick)
            self._rx_poll = select.poll()
            self._rx_poll.register(self.master, select.POLLIN)
            self.port = os.ttyname(self.slave)
        self.baudrate = int(baudrate)
        self.parser = P.FrameParser()
        self.bytes_written = 0
        self.rng = np.random.default_rng(np.random.PCG64(seed ^ 0x10AD))
        self.garbage_until = -1.0
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.line is not None:
                self.line.close()
                return
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def hang_up(self) -> None:
        """The line goes away (USB adapter unplugged): the pty's master side closes, so the driver's
        device file hangs up; the in-memory line fails the driver's reads and writes."""
        self.dropout = True
        if self.line is not None:
            self.line.hung_up = True
        elif self.master >= 0:
            self._rx_poll.unregister(self.master)
            os.close(self.master)
            self.master = -1

    def _write(self, data: bytes) -> None:
        line = self.line
        if line is not None:
            line.to_driver += data
            self.bytes_written += len(data)
            return
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, OSError):
            return
        self.bytes_written += n

    def _ack(self, cmd: int, result: int) -> None:
        self._write(P.encode_frame(P.ACK, bytes((cmd, result))))

    def _read(self) -> bytes:
        line = self.line
        if line is not None:
            data = bytes(line.to_device[:4096])
            del line.to_device[:4096]
            return data
        if not self._rx_poll.poll(0):  # nothing to read (errors/hang-up also show up here)
            return b""
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def process_rx(self, t: float) -> None:
        line = self.line
        if line is not None and not line.to_device:  # the common case of a tick: no command
            return
        data = self._read()
        if not data:
            return
        if self.dropout:
            return
        for ftype, payload in self.parser.feed(data):
            if ftype == P.TARE:
                n = int.from_bytes(payload, "little") or 64
                self.tare_n = n
                self.tare_acc = []
                self._ack(ftype, P.ACK_OK)
            elif ftype == P.SET_RATE:
                r = int.from_bytes(payload, "little")
                if 1 <= r <= 2000 and r * P.DATA_FRAME_BYTES * 10 <= self.baudrate:
                    self.rate = float(r)
                    self._ack(ftype, P.ACK_OK)
                else:
                    self._ack(ftype, P.ACK_BAD_PARAM)
            elif ftype == P.START:
                if not self.streaming:
                    self.n_due = 0.0
                self.streaming = True
                self._ack(ftype, P.ACK_OK)
            elif ftype == P.STOP:
                self.streaming = False
                self._ack(ftype, P.ACK_OK)
            elif ftype == P.INFO_REQ:
                off = int(round(self.tare_offset * 1000.0))
                self._write(P.encode_frame(P.INFO, int(self.rate).to_bytes(2, "little")
                                           + bytes((int(self.streaming),))
                                           + off.to_bytes(4, "little", signed=True) + b"\x01"))
                self._ack(ftype, P.ACK_OK)
            else:
                self._ack(ftype, P.ACK_UNKNOWN)

    def transmit(self, t: float, F_meas: float, dt: float) -> None:
        """Emit the DATA frames due in this tick (rate / fs per tick, accumulated)."""
        if self.dropout:
            return
        due = self.samples(F_meas, dt)
        if not due:
            self._garbage(t)
            return
        if len(due) == 1:  # the usual tick: one sample at rate = fs
            out = P.encode_data(*due[0])
        else:
            out = b"".join(P.encode_data(seq, F, status) for seq, F, status in due)
        if t < self.garbage_until:
            out = self._corrupt(out)
        self._write(out)

    def _garbage(self, t: float) -> None:
        if t < self.garbage_until:
            self._write(self._corrupt(b""))

    def _corrupt(self, frame: bytes) -> bytes:
        """Random bytes before, inside and after the frame (a noisy line)."""
        rng = self.rng
        g = rng.integers(0, 256, size=int(rng.integers(4, 24)), dtype=np.uint8).tobytes()
        if not frame:
            return g
        k = int(rng.integers(0, len(frame)))
        return g[:4] + frame[:k] + g[4:] + frame[k:]
