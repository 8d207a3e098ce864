"""pyserial URL handler ``epsrigsim://loadcell/<id>``: the lockstep load-cell link without a kernel.

A pseudo-terminal costs each tick 20-27 us of system calls and a wake-up of the kernel's tty worker
before any Python runs. In lockstep nothing needs a real device file: the emulator and the driver
live in one process and one thread. This module is a pyserial protocol handler (pyserial imports
``<package>.protocol_<scheme>`` for a URL ``<scheme>://...``, from the packages listed in
``serial.protocol_handler_packages``; hence this module's name), so the driver opens the link with
``serial.serial_for_url(url)`` and uses the same ``Serial`` API, the same framed bytes and the same
parser as on a pty or a USB adapter; only the transport is two in-memory byte buffers.

The emulator side creates a `MemoryLine` (registered under its URL); `Serial.open` looks the URL up.
Importing this module registers the handler package with pyserial, so the rig, which sees only the
URL string of the backend's ``loadcell_port``, never imports the simulation.
"""

from __future__ import annotations

import itertools
import os

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

SCHEME = "epsrigsim"
_PACKAGE = __name__.rpartition(".")[0]
if _PACKAGE not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append(_PACKAGE)

_lines: dict[str, MemoryLine] = {}
_uid = itertools.count(1)


class MemoryLine:
    """Both directions of one serial line as byte buffers (what the kernel's tty buffers hold on
    a pty): ``to_driver`` is what the device wrote, ``to_device`` what the driver wrote."""

    def __init__(self, device: str = "loadcell"):
        self.url = f"{SCHEME}://{device}/{os.getpid()}.{next(_uid)}"
        self.to_driver = bytearray()
        self.to_device = bytearray()
        self.hung_up = False  # the device went away: the driver's reads and writes fail
        _lines[self.url] = self

    def close(self) -> None:
        _lines.pop(self.url, None)


class Serial(SerialBase):
    """The driver's end of a `MemoryLine` (non-blocking: ``read`` returns what is there)."""

    def open(self) -> None:
        if self.is_open:
            raise SerialException("port is already open")
        line = _lines.get(self.portstr)
        if line is None:
            raise SerialException(f"no simulated device at {self.portstr}")
        self._line = line
        self.is_open = True

    def close(self) -> None:
        self.is_open = False
        self._line = None

    def _reconfigure_port(self) -> None:
        """Baud rate and framing have no meaning in memory (the emulator checks the rate itself)."""

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        return len(self._line.to_driver)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        line = self._line
        if line.hung_up:  # what pyserial's posix port raises for an unplugged adapter
            raise SerialException("device reports readiness to read but returned no data "
                                  "(device disconnected or multiple access on port?)")
        buf = line.to_driver
        if not buf:
            return b""
        data = bytes(buf[:size])
        del buf[:size]
        return data

    def write(self, data) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        if self._line.hung_up:
            raise SerialException("write failed: [Errno 5] Input/output error")
        self._line.to_device += data
        return len(data)

    def reset_input_buffer(self) -> None:
        self._line.to_driver.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is held back on the driver's side."""
