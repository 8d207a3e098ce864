"""Tick rows (epsrig/log/tick_rows.py, procedures/tick_rows.py): one packed row a tick carries the
samples of several channels; the log splits them by the row's mask into the same records that one
`write` per channel and sample makes, the memory log into the same tuples, and the live-view
process plots the rows of the selected channel by column name."""

from __future__ import annotations

import math

import numpy as np
import pytest

import epsrig.log.writer as writer_mod
from epsrig.errors import EpsrigError
from epsrig.log import LogReader, LogWriter
from epsrig.log.tick_rows import RowLayout
from procedures.live import ENTITIES, RESIDUAL, _plot_rows, _plotted
from procedures.testing import MemoryLog
from procedures.tick_rows import TickRows

LAYOUT = RowLayout(("a", "b", "c", "F_r", "F_r_hat"), ("/one", "/two", "/three"))
CHANNELS = {"/one": ["a", "b"], "/two": ["c"], "/three": ["F_r", "F_r_hat"]}


@pytest.fixture(autouse=True)
def fixed_clock(monkeypatch):
    monkeypatch.setattr(writer_mod, "utc_now", lambda: "2000-01-01T00:00:00Z")


def _ticks(n: int) -> list[tuple]:
    """n ticks: most a sample of every channel, every 7th of /one and /three only, every 11th of
    /two only; NaN among the values."""
    rows = []
    for k in range(n):
        mask = LAYOUT.every_channel
        if k % 7 == 3:
            mask = LAYOUT.bit("/one") | LAYOUT.bit("/three")
        elif k % 11 == 5:
            mask = LAYOUT.bit("/two")
        rows.append((k * 1e-3, float(k), -0.5 * k, math.nan if k % 13 == 0 else 1e-3 * k, 2.0 * k, 3.0 * k, mask))
    return rows


def _open(log) -> None:
    for topic, names in CHANNELS.items():
        log.add_signals(topic, names)


def _expected(rows: list[tuple]) -> dict[str, list[tuple]]:
    """Each channel's samples: the rows whose mask has its bit, t and its columns."""
    out: dict[str, list[tuple]] = {}
    for topic, names in CHANNELS.items():
        idx = [0, *(1 + LAYOUT.columns.index(n) for n in names)]
        out[topic] = [tuple(r[i] for i in idx) for r in rows if r[-1] & LAYOUT.bit(topic)]
    return out


def test_log_splits_the_rows_into_the_records_of_single_writes(tmp_path):
    rows = _ticks(2300)  # several blocks and flushes, a last batch that is not full
    a = LogWriter(tmp_path / "rows.mcap", metadata={"git_commit": "x"}, chunk_size=4 << 10)
    a.start_thread()
    _open(a)
    tr = TickRows(LAYOUT, 1000.0, a, None)
    for r in rows:
        tr.add(r)
    tr.hand_over()
    a.close()
    b = LogWriter(tmp_path / "writes.mcap", metadata={"git_commit": "x"}, chunk_size=4 << 10)
    _open(b)
    for topic, samples in _expected(rows).items():
        for s in samples:
            b.write(topic, s[0], s[1:])
    b.close()
    with LogReader(tmp_path / "rows.mcap") as ra, LogReader(tmp_path / "writes.mcap") as rb:
        for topic, names in CHANNELS.items():
            got, want = ra.signals(names, topic=topic), rb.signals(names, topic=topic)
            assert len(got["t"]) == len(_expected(rows)[topic])
            for n in ["t", *names]:
                np.testing.assert_array_equal(got[n], want[n])


def test_memory_log_keeps_the_samples_of_each_channel():
    rows = _ticks(250)
    log = MemoryLog()
    _open(log)
    tr = TickRows(LAYOUT, 1000.0, log, None)
    for r in rows:
        tr.add(r)
    tr.hand_over()
    want = _expected(rows)
    for topic in CHANNELS:
        np.testing.assert_array_equal(np.array(log.rows[topic]), np.array(want[topic]))


def test_a_channel_of_the_rows_takes_no_single_writes(tmp_path):
    w = LogWriter(tmp_path / "x.mcap")
    _open(w)
    w.write("/one", 0.0, (1.0, 2.0))  # before the rows: kept, in order
    w.write_rows(LAYOUT, bytearray(LAYOUT.row.pack(1e-3, *range(5), LAYOUT.every_channel)), 1)
    with pytest.raises(EpsrigError, match="write_rows only"):
        w.write("/one", 2e-3, (1.0, 2.0))
    w.close()
    with LogReader(tmp_path / "x.mcap") as r:
        np.testing.assert_array_equal(r.signals(["a"], topic="/one")["t"], [0.0, 1e-3])


def test_rows_of_a_channel_the_log_lacks_are_refused(tmp_path):
    w = LogWriter(tmp_path / "x.mcap")
    w.add_signals("/one", ["a", "b"])
    with pytest.raises(EpsrigError, match="/two"):
        w.write_rows(LAYOUT, bytearray(LAYOUT.row.size), 1)
    w.close()


def test_a_value_that_is_none_is_nan_and_a_short_row_an_error():
    log = MemoryLog()
    _open(log)
    tr = TickRows(LAYOUT, 1000.0, log, None)
    tr.add((0.0, None, 1, True, 2.0, 3.0, LAYOUT.every_channel))
    with pytest.raises(EpsrigError, match="got 3 values"):
        tr.add((0.0, 1.0, LAYOUT.every_channel))
    with pytest.raises(EpsrigError, match="not a number"):
        tr.add((0.0, "x", 1.0, 1.0, 1.0, 1.0, LAYOUT.every_channel))
    tr.hand_over()
    (row,) = log.rows["/one"]
    assert math.isnan(row[1]) and row[2] == 1.0
    assert log.rows["/two"] == [(0.0, 1.0)]


class _Series:
    def __init__(self):
        self.got: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def add(self, path, t, values):
        self.got[path] = (np.array(t), np.array(values))


def test_live_view_plots_the_selected_rows_by_column_name():
    rows = _ticks(40)
    payload = len(rows).to_bytes(4, "little") + b"".join(LAYOUT.row.pack(*r) for r in rows)
    series = _Series()
    _plot_rows(series, payload, _plotted(list(LAYOUT.columns)), LAYOUT.bit("/two"))
    sel = [r for r in rows if r[-1] & LAYOUT.bit("/two")]
    t, f = series.got[ENTITIES["F_r"]]
    np.testing.assert_array_equal(t, [r[0] for r in sel])
    np.testing.assert_array_equal(f, [r[4] for r in sel])
    np.testing.assert_array_equal(series.got[RESIDUAL][1], [r[4] - r[5] for r in sel])
    assert np.isnan(series.got[ENTITIES["omega_rot"]][1]).all()  # not a column of these rows
