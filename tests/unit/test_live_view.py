"""The live view's saved recording: the blueprint travels with it, and a sine sweep's series are
written in a few large chunks instead of one per 0.1 s batch."""

from __future__ import annotations

import math
import re
import subprocess
import sys

from procedures.engine import plan_duration
from procedures.live import ENTITIES, RESIDUAL, LiveView
from procedures.live_blueprint import ROWS_PER_CHUNK, blueprint
from procedures.session import prepare
from procedures.tick_rows import TickRows, tick_layout

RERUN = [sys.executable, "-m", "rerun"]
ORIGINS = {"/rack_force", "/residual", "/friction", "/speed", "/torque", "/command", "/position"}


def _rrd(*args: str) -> str:
    return subprocess.run([*RERUN, "rrd", *args], capture_output=True, text=True, check=True, timeout=300).stdout


def _num(s: str) -> int:
    return int(re.sub(r"\D", "", s))


def _stats(path) -> tuple[int, dict[str, int]]:
    """(num_rows, chunks per entity) from `rerun rrd stats` (a narrow space groups the thousands)."""
    text = _rrd("stats", str(path))
    rows = _num(re.search(r"^num_rows = ([^\n]+)$", text, re.M).group(1))
    section = text.split("Num chunks per entity", 1)[1].split("\n\n", 1)[0]
    per = {m.group(1): _num(m.group(2)) for m in re.finditer(r"^(/\S+): ([^\n]+)$", section, re.M)}
    return rows, per


def _sweep_recording(path) -> tuple[int, int]:
    """A sine sweep's ticks through a LiveView as the engine sends them (tick rows, in batches);
    (ticks, batches)."""
    prep = prepare("sine-sweep")
    fs = prep.fs
    n = int(round(plan_duration(prep.steps) * fs))
    view = LiveView("sine-sweep", rrd_path=path, spawn=False, lossless=True)
    layout = tick_layout(estimator=True)
    view.start(layout, layout.bit("/commands"))
    rows = TickRows(layout, fs, None, view)
    values = len(layout.columns)
    try:
        for k in range(n):
            t = k / fs
            rows.add((t, *(math.sin(2 * math.pi * (0.2 + 0.1 * t) * t),) * values, layout.every_channel))
            if k % 10000 == 0:
                view.event(t, "step", f"step {k // 10000}")
        rows.hand_over()
        view.event(n / fs, "fault", "end of the test feed")
    finally:
        view.close(timeout=120)
    return n, view.batches


def test_saved_rrd_has_the_blueprint_and_tenfold_fewer_chunks(tmp_path):
    path = tmp_path / "sweep.rrd"
    n, batches = _sweep_recording(path)
    rows, per = _stats(path)
    series = [*ENTITIES.values(), RESIDUAL]
    # a chunk per series and 0.1 s batch (one send_columns per batch) would be 321 per series for
    # the 32 s sweep; the coalescing writes at least ten times fewer, and loses no row
    assert batches >= 300
    for p in series:
        assert per[f"/{p}"] <= math.ceil(batches / 10), (p, per[f"/{p}"])
        assert per[f"/{p}"] >= math.ceil(n / (ROWS_PER_CHUNK + 100))  # a chunk holds at most ~ROWS rows
    assert rows >= n * len(series)
    assert per["/events"] >= 1
    # the blueprint store of the file: the seven plots and the event log
    text = _rrd("print", "-vvv", str(path))
    views = set(re.findall(r"┆ \[(TimeSeries|TextLog)\]\s*┆ \[[^\]]*\]\s*┆ \[(/[^\]]*)\]", text))
    assert views == {("TimeSeries", o) for o in ORIGINS} | {("TextLog", "/events")}, views


def test_layout_puts_the_residual_under_the_rack_force():
    root = blueprint().root_container
    top, events = root.contents
    assert events.origin == "/events" and events.class_identifier == "TextLog"
    left, right = top.contents
    force, residual = left.contents
    assert (force.origin, residual.origin) == ("/rack_force", "/residual")
    assert "/markers/**" in residual.contents  # step / fault markers on the residual's zero line
    assert [v.origin for v in right.contents] == ["/friction", "/speed", "/torque", "/command", "/position"]
    # every plotted signal lands in one of the views
    assert {"/" + p.split("/")[0] for p in [*ENTITIES.values(), RESIDUAL]} == ORIGINS
