"""Logs in and out: a log's signals as arrays, lab data (CSV, MDF4, .mat) into a log, a log's
signals out to CSV (`epsrig.log`, `epsrig.log.importers`)."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from epsrig.errors import EpsrigError
from epsrig.log import LogReader
from epsrig.log.importers import ImportResult, export_csv, import_file
from epsrig.notes import tell_once

from ._outputs import per_log_outputs

__all__ = ["Export", "ImportResult", "LogSummary", "describe_log", "export_logs", "import_log", "read_signals"]


def read_signals(log: str | Path, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Signals of `log` by name as float64 arrays in SI units, plus `t` (s); None: every signal.
    Names on other channels are resampled onto the first name's time base (`LogReader.signals`)."""
    return LogReader(log).signals(names)


def import_log(file: str | Path, out: str | Path | None = None, maps: Sequence[str] = (), *,
               allow_nan: bool = False, force: bool = False, decimal: str | None = None,
               unit: str | None = None, ecu_delay: float = 0.0) -> ImportResult:
    """`epsrig import FILE`: a CSV (also .gz/.bz2/.xz), MDF4 or .mat file into an epsrig log (`out`,
    default FILE with .mcap); `maps` NAME=SOURCE channel renames; nothing is written unless the whole
    file is valid. `ecu_delay` (s): how late the file's ECU signals are against its load cell, which
    the identification aligns by (0: as logged)."""
    return import_file(file, out, list(maps), allow_nan=allow_nan, force=force, decimal=decimal, unit=unit,
                       ecu_delay=ecu_delay)


@dataclass
class Export:
    """One log written to CSV: `csv` the file ("-" for stdout), `rows`, the `signals` ("t" first)
    and the reader's `notes`."""

    log: str
    csv: str
    rows: int
    signals: list[str]
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"log": self.log, "csv": self.csv, "rows": self.rows, "signals": self.signals, "notes": self.notes}

    def line(self) -> str:
        return f"wrote {self.rows} rows x {len(self.signals)} columns to {self.csv}"


def export_logs(logs: Sequence[str], out: str, signals: Sequence[str] | None = None, *, units: bool = False,
                stream=None) -> list[Export]:
    """`epsrig export LOG... --out PATH`: decoded signals to CSV, full precision, one file per log
    (`out` a file, a folder or a {stem} pattern; "-" writes the one log's CSV to `stream`, default
    stdout); `units` adds unit suffixes to the header."""
    if signals is not None and not list(signals):
        raise EpsrigError("--signals: no signal names given")
    if out == "-":
        if len(logs) > 1:
            raise EpsrigError(f"--out -: {len(logs)} logs do not fit one CSV stream (give a folder or a "
                              "pattern with {stem})")
        outs = ["-"]
    else:
        outs = [str(p) for p in per_log_outputs(logs, out, ".csv", "csv/{stem}.csv")]
    done = []
    for log, o in zip(logs, outs, strict=True):
        rows, cols, notes = export_csv(log, o, list(signals) if signals is not None else None, units=units,
                                       stream=stream or sys.stdout)
        for n in notes:
            tell_once(n)  # the reader said its own (truncation) when it opened the log
        done.append(Export(str(log), o, rows, ["t", *cols], notes))
    return done


def describe_log(path: str | Path) -> LogSummary:
    """`epsrig info LOG`: duration, channels with counts and rates, metadata, events of one log."""
    with LogReader(path) as r:
        return LogSummary({"file": str(path), "duration": r.duration, "truncated": r.truncated, "notes": list(r.notes),
                "exit_reason": r.exit_reason, "metadata": r.metadata, "channels": r.channels(),
                "signals": r.signal_names(), "units": r.units(), "events": r.events,
                "timing": r.run_end.get("timing")})


def _short(v, n: int = 70) -> str:
    s = v if isinstance(v, str) else json.dumps(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def _timing_lines(timing: dict | None) -> list[str]:
    """How well a realtime run kept time (the run_end `timing` the session records)."""
    if not timing:
        return []
    lat = timing.get("lateness_ms") or {}

    def ms(q: str) -> str:
        v = lat.get(q)
        return f"{v:.3f}" if isinstance(v, int | float) else "-"

    live = ("no live view" if timing.get("live_batches") is None else
            f"live view: {timing.get('live_dropped')} of {timing.get('live_batches')} batches dropped")
    return [f"  timing       tick lateness p50 {ms('p50')} ms, p99 {ms('p99')} ms, max {ms('max')} ms; "
            f"{timing.get('overruns')} overruns in {timing.get('ticks')} ticks; {live}"]


@dataclass
class LogSummary:
    """What `epsrig info` tells of a log; `doc` is its JSON document (file, duration, truncated,
    notes, exit_reason, metadata, channels, signals, units, events, timing)."""

    doc: dict

    def to_json(self) -> dict:
        return dict(self.doc)

    def __repr__(self) -> str:
        return self.text()

    def text(self) -> str:
        """The summary `epsrig info` prints."""
        doc = self.doc
        out = [f"{doc['file']}",
               f"  duration     {doc['duration']:.3f} s",
               f"  truncated    {'yes' if doc['truncated'] else 'no'}",
               f"  exit reason  {doc['exit_reason'] if doc['exit_reason'] is not None else '(log not closed)'}",
               *_timing_lines(doc["timing"]),
               "  metadata"]
        for k, v in doc["metadata"].items():
            out.append(f"    {k:<18} {_short(v)}")
        out.append("  channels")
        w = max((len(c["topic"]) for c in doc["channels"]), default=8)
        for c in doc["channels"]:
            sig = f"  [{', '.join(c['signals'])}]" if c["signals"] else ""
            out.append(f"    {c['topic']:<{w}}  {c['count']:>9} msgs  {c['rate']:>8.1f} Hz  {c['kind']}{sig}")
        out.append(f"  events ({len(doc['events'])})")
        for e in doc["events"]:
            params = f"  {_short(e['params'], 60)}" if e["params"] else ""
            t = f"{e['t']:.3f}" if isinstance(e["t"], int | float) else str(e["t"])
            out.append(f"    {t:>10}  {e['kind']:<10} {e['detail']}{params}")
        return "\n".join(out)
