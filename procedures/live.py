"""Live view of a running procedure with rerun.

The engine calls `add(t, values)` once per tick: the row (t, values) is packed into a preallocated
buffer as float64 (one `struct.pack_into`). Every `batch_s` of rig time (default 0.1 s) the batch
is handed, as raw bytes through a non-blocking pipe, to a separate *live-view process* (this file
run as a script) that does the rerun work (`send_columns`, one call per plotted signal; ~0.1 ms
each). So the rerun SDK costs the tick loop nothing but a memcpy and one `os.write` per batch, and
a slow viewer can never stall a realtime run: when the pipe is full, whole batches are dropped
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
from pathlib import Path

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
_I_FR, _I_FR_HAT = NAMES.index("F_r"), NAMES.index("F_r_hat")
_HDR = struct.Struct("<cI")  # kind (b"D" data / b"E" event / b"Q" quit), payload length
_ROW = struct.Struct(f"<{1 + len(NAMES)}d")  # one tick of a data batch: t, then NAMES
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


class LiveView:
    """Batched live stream of a run. `add` per tick, `event` for markers, `close` at the end."""

    def __init__(self, run_name: str, *, rrd_path: Path | None = None, spawn: bool | None = None,
                 fs: float = 1000.0, batch_s: float = 0.1, lossless: bool = False):
        if spawn is None:
            spawn = display_available()
        if not spawn and rrd_path is None:
            raise ValueError("LiveView: rrd_path is needed when no viewer is spawned")
        self.target = "viewer" if spawn else str(rrd_path)
        # run this file as a script: the child imports numpy and rerun only (not the epsrig packages)
        args = [sys.executable, str(Path(__file__).resolve()), "--name", run_name]
        args += ["--spawn"] if spawn else ["--rrd", str(rrd_path)]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, close_fds=True)
        self.fd = self.proc.stdin.fileno()
        os.set_blocking(self.fd, False)
        self.n_batch = max(1, int(round(batch_s * fs)))
        self._row = _ROW.pack_into
        self.buf = bytearray(_ROW.size * self.n_batch)  # the batch's rows: t, then NAMES
        self.i = 0
        self.batches = 0
        self.dropped = 0
        self._pending = bytearray()
        self._closed = False
        self.lossless = lossless  # lockstep runs may wait for the viewer; realtime runs drop instead

    # ---- tick side -----------------------------------------------------------------------------
    def add(self, t: float, values) -> None:
        """One tick: `values` in the order of NAMES (NaN where a signal has no value)."""
        i = self.i
        self._row(self.buf, i * _ROW.size, t, *values)
        self.i = i = i + 1
        if i >= self.n_batch:
            self.flush()

    def _queue(self, kind: bytes, payload: bytes, droppable: bool) -> None:
        if len(self._pending) > (_MAX_PENDING_LOSSLESS if self.lossless else _MAX_PENDING):
            if self.lossless:
                self._push_all()
            elif droppable:
                self.dropped += 1
                self._push()
                return
        self._pending += _HDR.pack(kind, len(payload)) + payload
        self._push()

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

    def flush(self) -> None:
        n = self.i
        if n == 0:
            self._push()
            return
        payload = struct.pack("<I", n) + self.buf[:n * _ROW.size]
        self.i = 0
        self.batches += 1
        self._queue(b"D", payload, droppable=True)

    def event(self, t: float, kind: str, detail: str = "") -> None:
        """A marker: step starts, faults, safe state (placed on the `t` timeline)."""
        self._queue(b"E", json.dumps({"t": float(t), "kind": kind, "detail": detail}).encode(), droppable=False)

    def close(self, timeout: float = 10.0) -> None:
        if self._closed:
            return
        self._closed = True
        self.flush()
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


# ---------------------------------------------------------------------------------------------------
# the live-view process: reads batches from stdin, does the rerun work
def _serve(name: str, rrd: str | None, spawn: bool) -> None:
    if not spawn and sys.platform != "win32":
        # a saved recording is not watched while it is written: on a busy machine the run's tick
        # gets the core first, this process (its start-up included) the time left over
        os.nice(10)
    import numpy as np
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
    inp = sys.stdin.buffer
    k = len(NAMES)
    paths = list(ENTITIES.values())
    while True:
        hdr = inp.read(_HDR.size)
        if len(hdr) < _HDR.size:
            break
        kind, size = _HDR.unpack(hdr)
        payload = inp.read(size)
        if kind == b"Q" or len(payload) < size:
            break
        if kind == b"D":
            (n,) = struct.unpack_from("<I", payload)
            rows = np.frombuffer(payload, dtype=np.float64, count=n * (k + 1), offset=4).reshape(n, k + 1)
            t, vals = rows[:, 0], rows[:, 1:]
            for j, path in enumerate(paths):
                series.add(path, t, vals[:, j])
            # "watch the error fall": the residual of the model this run estimates with
            series.add(RESIDUAL, t, vals[:, _I_FR] - vals[:, _I_FR_HAT])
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
