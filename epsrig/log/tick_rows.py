"""Several signal channels' samples of one tick as one row: how a run hands its per-tick values to
the log (and to its live view) with one `struct.pack_into` a tick instead of one write per channel.

A row is float64: ``t``, the layout's ``columns``, then a bit mask of the channels the row is a
sample of (bit i: ``channels[i]``), so ticks that do not reach every channel (the one that ends in
a fault sends no command) share the layout. A channel's values are the columns of its names; a
column may be on none of the channels (the live view plots it, the log does not keep it).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class RowLayout:
    """The columns of a tick row and the channels (topics) its bit mask names."""

    columns: tuple[str, ...]
    channels: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(set(self.columns)) != len(self.columns):
            raise ValueError(f"tick rows: a column given twice in {self.columns}")
        if "t" in self.columns:
            raise ValueError("tick rows: 't' is the first column of every row, not one of `columns`")

    @property
    def width(self) -> int:
        """float64 values per row: t, the columns, the mask."""
        return len(self.columns) + 2

    @cached_property
    def row(self) -> struct.Struct:
        """One packed row (little endian, as the log's records store float64s)."""
        return struct.Struct(f"<{self.width}d")

    def bit(self, topic: str) -> int:
        """The mask bit of channel `topic`."""
        return 1 << self.channels.index(topic)

    @property
    def every_channel(self) -> int:
        """The mask of a row that is a sample of every channel."""
        return (1 << len(self.channels)) - 1

    def indices(self, names: list[str]) -> np.ndarray:
        """The row positions of t and then `names` (columns of this layout)."""
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise ValueError(f"tick rows: no column {missing[0]!r} in {self.columns}")
        return np.array([0, *(1 + self.columns.index(n) for n in names)], dtype=np.intp)


def channel_samples(rows: np.ndarray, bit: int, idx: np.ndarray) -> np.ndarray:
    """The samples of one channel in `rows` (n, width): the rows whose mask has `bit`, t and the
    channel's values (`idx`, RowLayout.indices), in their order; (m, len(idx))."""
    have = (rows[:, -1].astype(np.int64) & bit) != 0
    if have.all():
        return rows[:, idx]
    return rows[have][:, idx]
