"""`epsrig import FILE.csv[.gz|.bz2|.xz]|.mf4|.mat [--out LOG.mcap] [--map NAME=SOURCE ...]`: lab data
into a log."""

from __future__ import annotations

from epsrig import app
from epsrig.console import emit_json, say


def add_parser(sub) -> None:
    p = sub.add_parser(
        "import", help="import CSV, MDF4 (.mf4) or MATLAB (.mat) data into a log",
        description="Imports a CSV file (header row of contract signal names, 't' required, optional "
        "unit suffix like 'F_r [N]' or a units row under the header; ';' with decimal comma; ISO "
        "date-times as the time column; also compressed as .csv.gz, .csv.bz2 or .csv.xz, read as they are), an MDF4 file (.mf4, via asammdf; channel groups at other rates "
        "resampled onto the first contract signal's time base) or a MATLAB .mat file (via "
        "scipy.io; dSPACE X/Y exports too) into an epsrig MCAP log that every other command reads like a "
        "rig log. Columns that are not contract signals are kept as extra signals (with a warning). "
        "Nothing is written unless the whole file is valid. Prints the path of the log.")
    p.add_argument("file", metavar="FILE", help="input .csv (or .csv.gz, .csv.bz2, .csv.xz), .mf4 or .mat file")
    p.add_argument("--out", metavar="LOG",
                   help="output log (default: FILE with suffix .mcap; run.csv.gz gives run.mcap)")
    p.add_argument("--map", action="append", default=[], metavar="NAME=SOURCE",
                   help="use the file's channel SOURCE as signal NAME, e.g. --map T_sen=TorsionBarTrq "
                   "(repeatable)")
    p.add_argument("--allow-nan", action="store_true", help="keep NaN cells and read empty CSV cells as gaps (missing values); the time "
                   "column must still be complete (default: an error naming the line and column)")
    p.add_argument("--decimal", choices=[".", ","], default=None,
                   help="CSV decimal separator (default: detected; ',' needs a ';' or tab separator)")
    p.add_argument("--unit", metavar="NAME",
                   help="the unit under test (serial number, name), recorded as the log's metadata 'unit': "
                   "commands that pool logs stop when their units differ")
    p.add_argument("--ecu-delay", type=float, default=0.0, metavar="S",
                   help="how late the file's ECU signals (T_sen, T_em, omega_rot, phi_rot, temp) are against its "
                   "load cell (F_r, x_r), e.g. the ECU's signal filter, recorded in the log for the fits, compare "
                   "and diagnose to align by (s, default 0: the file's time stamps as they are; a delay left "
                   "out shows in diagnose as signal_delay)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output log")
    p.add_argument("--json", action="store_true",
                   help='one JSON document on stdout: {"log", "rows", "signals", "warnings", "format"}')
    p.set_defaults(func=handler)


def handler(args) -> int:
    res = app.import_log(args.file, args.out, args.map, allow_nan=args.allow_nan, force=args.force,
                         decimal=args.decimal, unit=args.unit, ecu_delay=args.ecu_delay)
    for w in res.warnings:
        say(f"epsrig: warning: {w}")
    if args.json:
        emit_json({"log": str(res.log), "rows": res.rows, "signals": res.signals, "warnings": res.warnings,
                   "format": res.source_format})
    else:
        say(f"imported {res.rows} samples of {len(res.signals)} signal(s) from {args.file}")
        print(res.log)
    return 0
