"""`epsrig export LOG --out FILE.csv [--signals a,b,...]`: decoded signals to CSV, full precision."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="export a log's signals to CSV (t first, full precision)",
        description="Writes the decoded signals of a log to CSV: a header row of names, 't' first, every "
        "value in the shortest form that reads back to the same float64, so import -> export is lossless. "
        "Signals from different channels are resampled onto the first one's time base (noted on stderr).")
    p.add_argument("log", metavar="LOG", help="an epsrig MCAP log")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV ('-' for stdout)")
    p.add_argument("--signals", metavar="a,b,...", help="signals to export (default: all)")
    p.add_argument("--units", action="store_true", help="unit suffixes in the header, e.g. 'F_r [N]'")
    p.add_argument("--json", action="store_true",
                   help='one JSON document on stdout: {"csv", "rows", "signals", "notes"}')
    p.set_defaults(func=handler)


def handler(args) -> int:
    import sys

    from epsrig.cli import emit_json, say
    from epsrig.errors import EpsrigError
    from epsrig.log.importers import export_csv
    from epsrig.notes import tell_once

    names = [s.strip() for s in args.signals.split(",") if s.strip()] if args.signals else None
    if args.signals is not None and not names:
        raise EpsrigError("--signals: no signal names given")
    if args.json and args.out == "-":
        raise EpsrigError("--json and --out - both want stdout")
    rows, names, notes = export_csv(args.log, args.out, names, units=args.units, stream=sys.stdout)
    for n in notes:
        tell_once(n)  # the reader said its own (truncation) when it opened the log
    if args.json:
        emit_json({"csv": args.out, "rows": rows, "signals": ["t", *names], "notes": notes})
    elif args.out != "-":
        say(f"wrote {rows} rows x {len(names) + 1} columns to {args.out}")
    return 0
