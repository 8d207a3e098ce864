"""`epsrig info LOG... [--json]`: duration, channels with counts and rates, metadata, procedure events."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "info", help="summary of a log: duration, channels, metadata, events",
        description="Shows a log's duration, its channels with message counts and rates, the run "
        "metadata (procedure, parameters, versions, seed), the exit reason and the procedure events. "
        "A log cut short by a crash is read up to its last complete chunk and reported as truncated. "
        "Several logs: one summary after the other (--json: a list of the documents, in the order given).")
    p.add_argument("logs", nargs="+", metavar="LOG", help="epsrig MCAP log(s), one summary each")
    p.add_argument("--json", action="store_true",
                   help='one JSON document on stdout (several logs: a list, one per log): {"file", "duration", "truncated", "notes", '
                   '"exit_reason", "metadata", "channels", "signals", "events": [{"t", "kind", "detail", '
                   '"params"}], "timing": realtime runs: {"lateness_ms": {"p50", "p99", "max"}, "overruns", '
                   '"ticks", "live_batches", "live_dropped"}, else null}')
    p.set_defaults(func=handler)


def describe(path) -> dict:
    from epsrig.log import LogReader

    with LogReader(path) as r:
        return {"file": str(path), "duration": r.duration, "truncated": r.truncated, "notes": list(r.notes),
                "exit_reason": r.exit_reason, "metadata": r.metadata, "channels": r.channels(),
                "signals": r.signal_names(), "units": r.units(), "events": r.events,
                "timing": r.run_end.get("timing")}


def _short(v, n: int = 70) -> str:
    import json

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


def handler(args) -> int:
    from epsrig.cli import emit_json

    docs = [describe(log) for log in args.logs]  # the reader says its notes (truncation) on stderr
    if args.json:
        emit_json(docs[0] if len(docs) == 1 else docs)
        return 0
    print("\n\n".join(_text(doc) for doc in docs))
    return 0


def _text(doc: dict) -> str:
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
