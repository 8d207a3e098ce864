"""A log's signals out to CSV, every value as Python's repr, so import → export is bit-exact."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from epsrig.log.reader import LogReader


def export_csv(log: str | os.PathLike, out: str | os.PathLike | None, signals: Sequence[str] | None = None,
               units: bool = False, stream=None) -> tuple[int, list[str], list[str]]:
    """Write a log's signals to CSV, ``t`` first, every value as Python's repr (shortest string that
    reads back to the same float64: import → export is bit-exact).  Returns (rows, names, notes).
    Signals from several channels are resampled onto the first one's time base (LogReader.signals).
    ``out`` None writes to ``stream``."""
    r = LogReader(log)
    notes = list(r.notes)
    names = list(signals) if signals else r.signal_names()
    names = [n for n in dict.fromkeys(names) if n != "t"]
    for n in names:
        r.signal_topic(n)  # EpsrigError naming a missing signal
    topics = list(dict.fromkeys(r.signal_topic(n) for n in names))
    if len(topics) > 1:
        notes.append(f"{log}: signals of {', '.join(topics[1:])} resampled onto the time base of {topics[0]}")
    data = r.signals(names)
    cols = [data["t"], *(data[n] for n in names)]
    if units:
        u = r.units()
        header = [f"{n} [{u[n]}]" if u.get(n) else n for n in ["t", *names]]
    else:
        header = ["t", *names]
    r.close()
    n = len(cols[0])
    tmp = None
    try:
        if out is not None and str(out) != "-":
            out = Path(out)
            tmp = out.with_name(out.name + ".partial")
            f = open(tmp, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed below
        else:
            f = stream
        with f if tmp is not None else contextlib.nullcontext(f):
            f.write(",".join(header) + "\n")
            mat = np.column_stack(cols) if cols else np.zeros((n, 0))
            step = 65536
            rp = repr
            for i in range(0, n, step):
                rows = mat[i: i + step].tolist()
                f.write("".join(",".join(map(rp, row)) + "\n" for row in rows))
        if tmp is not None:
            os.replace(tmp, out)
    except BaseException:
        if tmp is not None and tmp.exists():
            tmp.unlink()
        raise
    return n, names, notes

