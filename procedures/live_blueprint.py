"""Shape of the live view's recording: the rerun blueprint (which plot shows what, where) and the
chunking of the scalar series.

Imported by the live-view process (``procedures/live.py`` run as a script), so it needs numpy and
rerun only.

Layout (the views follow the entity tree of ``procedures.live.ENTITIES``, so a signal added under
one of these roots shows up in its plot without a change here)::

    +-------------------------------+----------------------+
    | rack force: F_r vs F_r_hat    | friction torque      |
    |                               | speeds               |
    +-------------------------------+ torques              |
    | residual F_r - F_r_hat        | commands (after the  |
    | + step / fault markers        |   safety layer)      |
    |                               | rack position        |
    +-------------------------------+----------------------+
    | events (steps, faults, safe state)                   |
    +------------------------------------------------------+

Chunking: ``send_columns`` writes one chunk per call, and the live view sends a batch every 0.1 s
of rig time per series: a 32 s sweep made ~320 chunks of 100 rows for each of its 12 series.  A
saved recording is not watched while it is written, so :class:`SeriesChunks` collects
``ROWS_PER_CHUNK`` rows per series before one ``send_columns``; streaming to a viewer keeps the
0.1 s batches (``rows=0``: every batch at once), which the viewer compacts itself.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: rows per chunk of a saved scalar series: the chunk size the rerun store compacts to by default
#: (4096 rows); at 1 kHz a 4.1 s piece of 64 KiB (time + value)
ROWS_PER_CHUNK = 4096


def blueprint() -> rrb.Blueprint:
    """The live view's layout (module docstring)."""
    force = rrb.TimeSeriesView(origin="/rack_force", name="Rack force: measured F_r vs estimated F_r_hat (N)")
    residual = rrb.TimeSeriesView(origin="/residual", contents=["$origin/**", "/markers/**"],
                                  name="Residual F_r - F_r_hat (N), step and fault markers")
    side = rrb.Vertical(
        rrb.TimeSeriesView(origin="/friction", name="Friction torque T_f_hat (Nm)"),
        rrb.TimeSeriesView(origin="/speed", name="Speeds omega_rot, omega_sw (rad/s)"),
        rrb.TimeSeriesView(origin="/torque", name="Torques T_sen, T_em (Nm)"),
        rrb.TimeSeriesView(origin="/command", name="Commands as the safety layer let them through"),
        rrb.TimeSeriesView(origin="/position", name="Rack position x_r (m)"),
    )
    top = rrb.Horizontal(rrb.Vertical(force, residual, row_shares=[3, 2]), side, column_shares=[3, 2])
    events = rrb.TextLogView(origin="/events", name="Events")
    return rrb.Blueprint(rrb.Vertical(top, events, row_shares=[5, 1]), auto_views=False)


class SeriesChunks:
    """Scalar series on the ``t`` timeline, sent in chunks of at least `rows` rows (0: at once)."""

    def __init__(self, rec: rr.RecordingStream, rows: int = ROWS_PER_CHUNK):
        self.rec = rec
        self.rows = int(rows)
        self._t: dict[str, list[np.ndarray]] = {}
        self._v: dict[str, list[np.ndarray]] = {}
        self._n: dict[str, int] = {}

    def add(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        self._t.setdefault(path, []).append(t)
        self._v.setdefault(path, []).append(np.array(values, dtype=np.float64))
        self._n[path] = self._n.get(path, 0) + len(t)
        if self._n[path] >= self.rows:
            self._send(path)

    def _send(self, path: str) -> None:
        ts, vs = self._t.pop(path, []), self._v.pop(path, [])
        self._n.pop(path, None)
        if ts:
            self.rec.send_columns(path, indexes=[rr.TimeColumn("t", duration=np.concatenate(ts))],
                                  columns=rr.Scalars.columns(scalars=np.concatenate(vs)))

    def flush(self) -> None:
        for path in list(self._t):
            self._send(path)
