"""`epsrig export LOG... --out FILE.csv|DIR/|PATTERN [--signals a,b,...]`: decoded signals to CSV, full
precision, one file per log."""

from __future__ import annotations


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
    import sys

    from epsrig.cli import emit_json, say
    from epsrig.commands._outputs import per_log_outputs
    from epsrig.errors import EpsrigError
    from epsrig.log.importers import export_csv
    from epsrig.notes import tell_once

    names = [s.strip() for s in args.signals.split(",") if s.strip()] if args.signals else None
    if args.signals is not None and not names:
        raise EpsrigError("--signals: no signal names given")
    if args.out == "-":
        if args.json:
            raise EpsrigError("--json and --out - both want stdout")
        if len(args.logs) > 1:
            raise EpsrigError(f"--out -: {len(args.logs)} logs do not fit one CSV stream (give a folder or a "
                              "pattern with {stem})")
        outs = ["-"]
    else:
        outs = [str(p) for p in per_log_outputs(args.logs, args.out, ".csv", "csv/{stem}.csv")]
    docs = []
    for log, out in zip(args.logs, outs, strict=True):
        rows, cols, notes = export_csv(log, out, names, units=args.units, stream=sys.stdout)
        for n in notes:
            tell_once(n)  # the reader said its own (truncation) when it opened the log
        docs.append({"log": str(log), "csv": out, "rows": rows, "signals": ["t", *cols], "notes": notes})
        if not args.json and out != "-":
            say(f"wrote {rows} rows x {len(cols) + 1} columns to {out}")
    if args.json:
        emit_json(docs[0] if len(docs) == 1 else docs)
    return 0
