"""`epsrig export LOG... --out FILE.csv|DIR/|PATTERN [--signals a,b,...]`: decoded signals to CSV, full
precision, one file per log."""

from __future__ import annotations

from epsrig import app
from epsrig.console import emit_json, say
from epsrig.errors import EpsrigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="export a log's signals to CSV (t first, full precision)",
        description="Writes the decoded signals of a log to CSV: a header row of names, 't' first, every "
        "value in the shortest form that reads back to the same float64, so import -> export is lossless. "
        "Signals from different channels are resampled onto the first one's time base (noted on stderr). "
        "Several logs: one CSV each, --out a folder (DIR/ gets LOG.csv per log) or a pattern with {stem} "
        "(the log's name without .mcap), e.g. --out csv/{stem}.csv.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="epsrig MCAP log(s)")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="output CSV ('-' for stdout, one log only); several logs: a folder ending in '/' or "
                   "existing, or a pattern with {stem}")
    p.add_argument("--signals", metavar="a,b,...", help="signals to export (default: all)")
    p.add_argument("--units", action="store_true", help="unit suffixes in the header, e.g. 'F_r [N]'")
    p.add_argument("--json", action="store_true",
                   help='one JSON document on stdout: {"log", "csv", "rows", "signals", "notes"} (several '
                   'logs: a list, one per log)')
    p.set_defaults(func=handler)


def handler(args) -> int:
    names = [s.strip() for s in args.signals.split(",") if s.strip()] if args.signals is not None else None
    if args.out == "-" and args.json:
        raise EpsrigError("--json and --out - both want stdout")
    done = app.export_logs(args.logs, args.out, names, units=args.units)
    if args.json:
        emit_json(done[0].to_json() if len(done) == 1 else [d.to_json() for d in done])
    elif args.out != "-":
        for d in done:
            say(d.line())
    return 0
