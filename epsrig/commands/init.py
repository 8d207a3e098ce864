"""`epsrig init DIR`: a lab folder with editable copies of the config shipped with epsrig."""

from __future__ import annotations

import argparse

from epsrig import app
from epsrig.console import say

HELP = """\
Writes DIR/config/ with a copy of every config file shipped with epsrig (rig, EPS params, procedure
defaults, DBC, EDS) and DIR/README.txt saying what is there. Run epsrig from DIR: its ./config/ is
looked up before the shipped defaults, file by file, so an edited file overrides just that file (a
file deleted from DIR/config/ falls back to the shipped one), and runs log to DIR/logs/. Existing
files are never overwritten unless --force.
"""

def add_parser(sub) -> None:
    p = sub.add_parser("init", help="write a lab folder with editable copies of the config",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", metavar="DIR", help="the lab folder (created when missing)")
    p.add_argument("--force", action="store_true", help="overwrite files that are already there")
    p.set_defaults(func=handler)


def handler(args) -> int:
    for line in app.init_lab(args.dir, force=args.force).lines():
        say(line)
    return 0
