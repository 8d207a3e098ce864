"""Live view of a running procedure with rerun.

The engine packs one tick row a tick (procedures/tick_rows.py: the values it logs, the plotted
ones among them) and hands the view a batch of them every 0.1 s of rig time: `add_rows` passes the
batch, as raw bytes through a non-blocking pipe, to a separate *live-view process* (this file run
as a script) that picks the plotted columns (by name, from the layout `start` sent it) and does
the rerun work (`send_columns`, one call per plotted signal; ~0.1 ms each). So the live view costs
the tick loop nothing of its own but a memcpy and one `os.write` per batch, and a slow viewer can
never stall a realtime run: when the pipe is full, whole batches are dropped
(counted in `dropped`; the MCAP log is the record, the live view is best effort); a lockstep run
(`lossless=True`) waits instead. Step and fault markers are `TextLog` entries on `events` plus
scalar marker series (`markers/step`, `markers/fault`).

Entities (timeline `t`, seconds of rig time):
  rack_force/F_r, rack_force/F_r_hat            measured and estimated rack force (N)
  residual/F_r_minus_F_r_hat                     residual of the current model (params + effects) (N),
                                                 derived in the live-view process: costs the tick nothing
  friction/T_f_hat                              estimated friction torque (Nm, motor side)
  speed/omega_rot, speed/omega_sw               rotor and steering-wheel speed (rad/s)
  torque/T_sen, torque/T_em                     column and motor torque (Nm)
  position/x_r                                  rack position (m)
  command/T_override, command/F_lm, command/omega_sw_cmd   what the safety layer let through
  events                                        step / fault / safe_state text log

Where it goes: `spawn=True` starts (or connects to) a rerun viewer; otherwise the recording is saved
to `rrd_path` (next to the MCAP log, same stem, `.rrd`). `live_target()` decides (the default: a
viewer when `display_available()`; a viewer asked for without a display saves instead).
Both carry the layout of `procedures/live_blueprint.py`; a saved recording is written in chunks of
a few seconds per series, a viewer gets every batch as it comes.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the live-view process, run as a script, imports numpy and rerun only
    from epsrig.log.tick_rows import RowLayout

#: plotted signal → rerun entity path
ENTITIES: dict[str, str] = {
    "F_r": "rack_force/F_r",
    "F_r_hat": "rack_force/F_r_hat",
    "T_f_hat": "friction/T_f_hat",
    "omega_rot": "speed/omega_rot",
    "omega_sw": "speed/omega_sw",
    "T_sen": "torque/T_sen",
    "T_em": "torque/T_em",
    "x_r": "position/x_r",
    "T_override": "command/T_override",
    "F_lm": "command/F_lm",
    "omega_sw_cmd": "command/omega_sw_cmd",
}
NAMES = tuple(ENTITIES)
#: derived entity: measured minus estimated rack force with the run's current model
RESIDUAL = "residual/F_r_minus_F_r_hat"
_HDR = struct.Struct("<cI")  # kind (b"L" layout / b"D" data / b"E" event / b"Q" quit), payload length
_COUNT = struct.Struct("<I")  # the rows of a data batch, before them
#: s the live-view process sleeps when the pipe is empty (how much later than its batch a row shows)
POLL_S = 0.05
#: bytes the pipe holds (Linux: F_SETPIPE_SZ; the default 64 KiB is two batches): what the run writes
#: while the live-view process sleeps
PIPE_BYTES = 1 << 20
#: s `LiveView.start` waits at most for the live-view process to be ready
READY_TIMEOUT_S = 30.0
_MAX_PENDING = 512 * 1024  # bytes queued for the live-view process before batches are dropped
_MAX_PENDING_LOSSLESS = 64 << 20  # bytes queued before a lockstep run waits for the live view


def display_available() -> bool:
    """A graphical session is there (X11 / Wayland / macOS / Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def live_target(viewer: bool | None, display: bool | None = None) -> tuple[bool, str | None]:
    """Where a run's live view goes: (spawn a viewer, a warning for the user or None).

    `viewer`: True when asked for (``--viewer``), None for the default (a viewer when there is a
    display, else a saved recording). A viewer needs a window: asked for without a display, the
    recording is saved instead, and the warning says so."""
    if display is None:
        display = display_available()
    if viewer and not display:
        return False, ("--viewer: no display ($DISPLAY and $WAYLAND_DISPLAY unset), so no viewer can "
                       "open; the live view is saved to a .rrd file instead")
    return (display if viewer is None else bool(viewer)), None


def _write_parts(fd: int, parts: tuple) -> int:
    """Bytes of `parts` written, one after the other (non-blocking: maybe not all)."""
    if sys.platform == "win32":  # no writev
        return os.write(fd, b"".join(parts))
    return os.writev(fd, parts)


def _grow_pipe(fd: int) -> None:
    """The pipe to hold PIPE_BYTES (as far as the system allows; elsewhere it keeps its size)."""
    try:
        import fcntl

        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (ImportError, AttributeError, OSError):  # not Linux, or above the system's pipe-max-size
        pass


class LiveView:
    """Batched live stream of a run. `add` per tick, `event` for markers, `close` at the end."""

    def __init__(self, run_name: str, *, rrd_path: Path | None = None, spawn: bool | None = None,
                 lossless: bool = False):
        if spawn is None:
            spawn = display_available()
        if not spawn and rrd_path is None:
            raise ValueError("LiveView: rrd_path is needed when no viewer is spawned")
        self.target = "viewer" if spawn else str(rrd_path)
        # run this file as a script: the child imports numpy and rerun only (not the epsrig packages)
        args = [sys.executable, str(Path(__file__).resolve()), "--name", run_name]
        args += ["--spawn"] if spawn else ["--rrd", str(rrd_path)]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, close_fds=True)
        self.fd = self.proc.stdin.fileno()
        os.set_blocking(self.fd, False)
        _grow_pipe(self.fd)
        self.batches = 0
        self.dropped = 0
        self._pending = bytearray()
        self._row_size: int | None = None  # bytes of a tick row (`start`)
        self._closed = False
        self.lossless = lossless  # lockstep runs may wait for the viewer; realtime runs drop instead

    # ---- tick side -----------------------------------------------------------------------------
    def start(self, layout: RowLayout, select: int, ready_timeout: float = READY_TIMEOUT_S) -> None:
        """The rows `add_rows` gets are tick rows of `layout` (epsrig/log/tick_rows.py); the ones
        whose mask has a bit of `select` are plotted, a plotted signal it has no column of is NaN.
        Returns once the live-view process is ready (at most `ready_timeout` s): its start-up
        (importing rerun: about a second of a core) is over before the run's first tick."""
        self._row_size = layout.row.size
        spec = {"columns": list(layout.columns), "select": int(select)}
        self._queue(b"L", (json.dumps(spec).encode(),), droppable=False)
        self._wait_ready(ready_timeout)

    def _wait_ready(self, timeout: float) -> None:
        """Until the live-view process says it is ready (one byte on its stdout) or ends."""
        out = self.proc.stdout
        if out is None:
            return
        said = threading.Event()

        def read() -> None:
            try:
                out.read(1)
            except (OSError, ValueError):
                pass
            said.set()

        threading.Thread(target=read, name="live-view ready", daemon=True).start()
        said.wait(timeout)

    def add_rows(self, rows: bytes | bytearray | memoryview, n: int) -> None:
        """A batch of `n` tick rows (copied before it returns)."""
        if self._row_size is None:
            raise RuntimeError("LiveView.add_rows before start: the rows' layout is not known")
        if n <= 0:
            return
        self.batches += 1
        self._queue(b"D", (_COUNT.pack(n), memoryview(rows).cast("B")[:n * self._row_size]), droppable=True)

    def _queue(self, kind: bytes, parts: tuple, droppable: bool) -> None:
        """A message (its payload in `parts`, bytes-like) into the pipe, or behind what waits for it."""
        if len(self._pending) > (_MAX_PENDING_LOSSLESS if self.lossless else _MAX_PENDING):
            if self.lossless:
                self._push_all()
            elif droppable:
                self.dropped += 1
                self._push()
                return
        parts = (_HDR.pack(kind, sum(map(len, parts))), *parts)
        if self._pending:
            for p in parts:
                self._pending += p
            self._push()
            return
        # the common case, nothing waiting: the kernel copies the pieces, we copy only what it did not take
        try:
            n = _write_parts(self.fd, parts)
        except BlockingIOError:
            n = 0
        except (BrokenPipeError, OSError):  # the live-view process is gone: live view off
            return
        if n < sum(map(len, parts)):
            self._pending += b"".join(parts)[n:]

    def _push_all(self) -> None:
        os.set_blocking(self.fd, True)
        try:
            while self._pending:
                del self._pending[:os.write(self.fd, self._pending)]
        except (BrokenPipeError, OSError):
            self._pending.clear()
        finally:
            os.set_blocking(self.fd, False)

    def _push(self) -> None:
        if not self._pending:
            return
        try:
            n = os.write(self.fd, self._pending)
        except BlockingIOError:
            return
        except (BrokenPipeError, OSError):  # the live-view process is gone: live view off
            self._pending.clear()
            return
        del self._pending[:n]

    def event(self, t: float, kind: str, detail: str = "") -> None:
        """A marker: step starts, faults, safe state (placed on the `t` timeline)."""
        self._queue(b"E", (json.dumps({"t": float(t), "kind": kind, "detail": detail}).encode(),), droppable=False)

    def close(self, timeout: float = 10.0) -> None:
        if self._closed:
            return
        self._closed = True
        self._pending += _HDR.pack(b"Q", 0)
        os.set_blocking(self.fd, True)
        try:
            while self._pending:
                n = os.write(self.fd, self._pending)
                del self._pending[:n]
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


# ---------------------------------------------------------------------------------------------------
# the live-view process: reads batches from stdin, does the rerun work
def _serve(name: str, rrd: str | None, spawn: bool) -> None:
    if not spawn and sys.platform != "win32":
        # a saved recording is not watched while it is written: on a busy machine the run's tick
        # gets the core first, this process (its start-up included) the time left over
        os.nice(10)
    import rerun as rr

    if __package__:
        from .live_blueprint import ROWS_PER_CHUNK, SeriesChunks, blueprint
    else:  # run as a script: this folder is on sys.path, the package is not imported
        from live_blueprint import ROWS_PER_CHUNK, SeriesChunks, blueprint

    rec = rr.RecordingStream("epsrig")
    if spawn:
        rec.spawn(connect=True, default_blueprint=blueprint())
    else:
        rec.save(rrd, default_blueprint=blueprint())
    series = SeriesChunks(rec, rows=0 if spawn else ROWS_PER_CHUNK)  # a file is not watched live
    rec.send_recording_name(name)
    for key, path in ENTITIES.items():
        rec.log(path, rr.SeriesLines(names=key), static=True)
    rec.log(RESIDUAL, rr.SeriesLines(names="F_r - F_r_hat"), static=True)
    rec.log("markers/step", rr.SeriesPoints(names="step", markers="up", marker_sizes=4), static=True)
    rec.log("markers/fault", rr.SeriesPoints(names="fault", markers="cross", marker_sizes=8), static=True)
    _say_ready()
    inp = _Messages(sys.stdin.fileno())
    plot = None  # (the columns of the plotted signals, their entities; the mask bits plotted)
    while True:
        msg = inp.next()
        if msg is None or msg[0] == b"Q":
            break
        kind, payload = msg
        if kind == b"L":
            spec = json.loads(payload)
            plot = _plotted(spec["columns"]), int(spec["select"])
        elif kind == b"D" and plot is not None:
            _plot_rows(series, payload, *plot)
        elif kind == b"E":
            ev = json.loads(payload)
            rec.set_time("t", duration=ev["t"])
            kd = ev["kind"]
            level = "ERROR" if kd in ("fault", "abort") else ("WARN" if kd in ("safe_state", "limit") else "INFO")
            rec.log("events", rr.TextLog(f"{kd}: {ev['detail']}", level=level))
            if kd == "step":
                rec.log("markers/step", rr.Scalars(0.0))
            elif kd in ("fault", "abort"):
                rec.log("markers/fault", rr.Scalars(0.0))
    series.flush()
    rec.flush()
    rec.disconnect()


def _say_ready() -> None:
    """One byte on stdout for the run waiting in `LiveView.start`; stdout is /dev/null from then on
    (nobody reads it any more)."""
    sys.stdout.flush()
    os.write(1, b"R")
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.close(null)


class _Messages:
    """The run's messages, from a pipe read every POLL_S without blocking: a batch the run writes
    wakes no one (a woken reader would take the core from the tick that wrote it), and what came
    meanwhile is read at once."""

    def __init__(self, fd: int):
        self.fd = fd
        try:
            os.set_blocking(fd, False)
        except OSError:  # a pipe that cannot be non-blocking is read as it comes
            pass
        self.buf = bytearray()
        self.eof = False

    def next(self) -> tuple[bytes, bytes] | None:
        """(kind, payload) of the next message, or None at the end of the pipe."""
        while True:
            msg = self._parse()
            if msg is not None or self.eof:
                return msg
            try:
                chunk = os.read(self.fd, 1 << 20)
            except BlockingIOError:
                time.sleep(POLL_S)
                continue
            self.eof = not chunk
            self.buf += chunk

    def _parse(self) -> tuple[bytes, bytes] | None:
        buf = self.buf
        if len(buf) < _HDR.size:
            return None
        kind, size = _HDR.unpack_from(buf)
        end = _HDR.size + size
        if len(buf) < end:
            return None
        payload = bytes(buf[_HDR.size:end])
        del buf[:end]
        return kind, payload


def _plotted(columns: list[str]) -> list[tuple[int | None, str]]:
    """Each plotted signal's row position (after t; None: the rows have no such column) and entity."""
    return [(1 + columns.index(key) if key in columns else None, path) for key, path in ENTITIES.items()]


def _plot_rows(series, payload: bytes, plotted: list[tuple[int | None, str]], select: int) -> None:
    """A batch of tick rows (the count, then the rows) into the plotted series: the rows whose
    mask (the last column) has a bit of `select`."""
    import numpy as np

    (n,) = _COUNT.unpack_from(payload)
    width = (len(payload) - _COUNT.size) // (8 * n) if n else 0
    if width == 0:
        return
    from epsrig.log.tick_rows import channel_samples

    rows = np.frombuffer(payload, dtype=np.float64, count=n * width, offset=_COUNT.size).reshape(n, width)
    have = [j for j, _ in plotted if j is not None]
    got = channel_samples(rows, select, np.array([0, *have], dtype=np.intp))  # t, then the plotted columns
    if len(got) == 0:
        return
    t = got[:, 0]
    col = {j: got[:, k] for k, j in enumerate(have, start=1)}
    nan = np.full(len(got), np.nan)
    cols = {}
    for (j, path), key in zip(plotted, ENTITIES, strict=True):
        cols[key] = col[j] if j is not None else nan
        series.add(path, t, cols[key])
    # "watch the error fall": the residual of the model this run estimates with
    series.add(RESIDUAL, t, cols["F_r"] - cols["F_r_hat"])


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m procedures.live", description="epsrig live-view process "
                                 "(started by the engine; reads batches on stdin)")
    ap.add_argument("--name", default="epsrig")
    ap.add_argument("--rrd", default=None)
    ap.add_argument("--spawn", action="store_true")
    a = ap.parse_args(argv)
    _serve(a.name, a.rrd, a.spawn)
    return 0


if __name__ == "__main__":
    sys.exit(main())
