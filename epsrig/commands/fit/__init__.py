"""`epsrig fit friction|lugre|frf`: identification from logs (docs/explanation/identification.md).

    epsrig fit friction LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json]
                               [--per-log [--jobs N | --scheduler ADDRESS]]
    epsrig fit lugre LOG... --params P [--out PARAMS.toml] [--report DIR] [--json]
    epsrig fit frf LOG... [--params P] [--out PARAMS.toml] [--report DIR] [--json]

The work is `epsrig.app` (fit_friction, fit_friction_per_log, fit_lugre, fit_frf); one module per
WHAT parses its options and prints the result. A written params file starts from `--params` (or
`config/eps.toml`), replaces what was fitted, records the provenance under `[fit.<what>]` and is
validated before it is written, so it is always a valid `--params` file.
"""

from __future__ import annotations

import sys

from . import frf, friction, lugre


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit the friction model, LuGre parameters or plant response from logs",
                       description="Offline identification from logs: the 2Q static friction map and "
                       "its eq. (3) linear approximation (friction), the LuGre dynamic parameters "
                       "(lugre), the plant frequency response and J_1m (frf).")
    fsub = p.add_subparsers(title="what", metavar="WHAT", parser_class=type(p))

    for what in (friction, lugre, frf):
        what.add(fsub)

    def _no_what(args) -> int:
        p.print_help(sys.stderr)
        return 2

    p.set_defaults(func=_no_what)


