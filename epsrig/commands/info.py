"""`epsrig info LOG... [--json]`: duration, channels with counts and rates, metadata, procedure events."""

from __future__ import annotations

from epsrig import app
from epsrig.console import emit_json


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


def handler(args) -> int:
    docs = [app.describe_log(log) for log in args.logs]  # the reader says its notes (truncation) on stderr
    if args.json:
        emit_json(docs[0].to_json() if len(docs) == 1 else [d.to_json() for d in docs])
    else:
        print("\n\n".join(d.text() for d in docs))
    return 0
