"""A run's per-tick values as tick rows (epsrig/log/tick_rows.py): one `struct.pack_into` a tick
into a preallocated batch, and every batch (BATCH_S of ticks) goes to the live view and to the log.

The log splits the rows into its channels on its writer thread; the live-view process picks the
columns it plots. So what a tick pays for logging and the live view together is building one
tuple and packing it, the same for every sink added.
"""

from __future__ import annotations

import math
import struct
from operator import attrgetter

from epsrig.errors import EpsrigError
from epsrig.log.tick_rows import RowLayout
from epsrig.signals import SIGNAL_COLUMNS
from rig.command import Reading

from .ports import LiveSink, LogSink

#: /signals: the decoded contract signals of the Reading, one sample per tick
SIGNAL_NAMES = SIGNAL_COLUMNS
#: /commands: what the safety layer let through to rig.send (and the law's raw demand)
COMMAND_NAMES = ("override_enable", "T_override", "lm_mode", "F_lm", "robot_mode", "omega_sw_cmd",
                 "T_override_demand", "F_lm_demand", "omega_sw_demand")
COMMAND_UNITS = {"override_enable": "1", "T_override": "Nm", "lm_mode": "1", "F_lm": "N",
                 "robot_mode": "1", "omega_sw_cmd": "rad/s", "T_override_demand": "Nm",
                 "F_lm_demand": "N", "omega_sw_demand": "rad/s"}
#: /status: input health per tick (stream ages in s), override state, e-stop, step index
STATUS_NAMES = ("age_ecu", "age_loadcell", "age_linear_motor", "age_steering_robot", "override_active",
                "ecu_fault_bits", "estop", "step_index")
STATUS_UNITS = {"age_ecu": "s", "age_loadcell": "s", "age_linear_motor": "s", "age_steering_robot": "s",
                "override_active": "1", "ecu_fault_bits": "1", "estop": "1", "step_index": "1"}
EST_NAMES = ("F_r_hat", "T_f_hat")
#: the /commands row (COMMAND_NAMES) of the sent command and the law's demand; the modes and the
#: override flag are logged as the float64 their ints and bools convert to
SENT = attrgetter("override_enable", "T_override", "lm_mode", "F_lm", "robot_mode", "omega_sw")
DEMANDED = attrgetter("T_override", "F_lm", "omega_sw")
#: the /commands and /status columns of a tick row that is no sample of them
NO_COMMAND = (math.nan,) * len(COMMAND_NAMES)
NO_STATUS = (math.nan,) * len(STATUS_NAMES)
_NAN = math.nan


def status_row(rd: Reading, step_index: float) -> tuple:
    """The /status values (STATUS_NAMES) of a reading in step `step_index` (-1: the safe-state tail);
    the flags and the fault bits are logged as the float64 they convert to."""
    a = rd.age
    return (a.get("ecu", _NAN), a.get("loadcell", _NAN), a.get("linear_motor", _NAN), a.get("steering_robot", _NAN),
            bool(rd.override_active), rd.ecu_fault_bits or 0, bool(rd.estop), step_index)

#: s of ticks in a batch: how often the live view gets rows (so how far behind the run it shows
#: them), and the log's rows are handed over to it (it keeps them until it has a block's worth)
BATCH_S = 0.1


def open_channels(log: LogSink, estimator: bool) -> None:
    """The log's channels of the tick rows (in the order of their channel ids)."""
    log.add_signals("/signals", list(SIGNAL_NAMES))
    log.add_signals("/commands", list(COMMAND_NAMES), units=COMMAND_UNITS)
    log.add_signals("/status", list(STATUS_NAMES), units=STATUS_UNITS)
    if estimator:
        log.add_signals("/estimator", list(EST_NAMES))


def tick_layout(estimator: bool) -> RowLayout:
    """A run's tick row: the /signals, /estimator, /commands and /status values. The estimate is a
    column also without an estimator (NaN, on no channel): the live view plots it."""
    channels = ("/signals", *(("/estimator",) if estimator else ()), "/commands", "/status")
    return RowLayout((*SIGNAL_NAMES, *EST_NAMES, *COMMAND_NAMES, *STATUS_NAMES), channels)


class TickRows:
    """The batch of tick rows being filled, and its hand-over to the sinks."""

    def __init__(self, layout: RowLayout, fs: float, log: LogSink | None, live: LiveSink | None):
        self.layout = layout
        self.log, self.live = log, live
        st = layout.row
        self._pack, self.size = st.pack_into, st.size
        self.n_batch = max(1, int(round(BATCH_S * fs)))
        self.end = self.size * self.n_batch
        self.buf = bytearray(self.end)
        self.off = 0  # byte offset of the next row

    def add(self, row: tuple) -> None:
        """One tick: t, the layout's columns, the mask (None is packed as NaN)."""
        off = self.off
        try:
            self._pack(self.buf, off, *row)
        except (struct.error, TypeError):
            self._pack(self.buf, off, *self._numbers(row))
        self.off = off = off + self.size
        if off == self.end:
            self.hand_over()

    def _numbers(self, row: tuple) -> list[float]:
        """The values of a row that did not pack as they are: None as NaN, or the error."""
        width = self.layout.width
        try:
            vals = [math.nan if v is None else float(v) for v in row]
        except (TypeError, ValueError) as e:
            raise EpsrigError(f"tick rows: a value is not a number ({e})") from None
        if len(vals) != width:
            raise EpsrigError(f"tick rows: a row is t, {len(self.layout.columns)} values and the mask, "
                              f"got {len(vals)} values")
        return vals

    def hand_over(self) -> None:
        """The rows so far to the live view (which copies them) and the log (which keeps the buffer)."""
        n = self.off // self.size
        if n == 0:
            return
        buf = self.buf
        self.buf = bytearray(self.end)
        self.off = 0
        if self.live is not None:
            self.live.add_rows(memoryview(buf)[:n * self.size], n)
        if self.log is not None:
            self.log.write_rows(self.layout, buf, n)
