"""`epsrig check`: which devices of the rig answer and how well, without commanding anything."""

from __future__ import annotations

import argparse

from epsrig import app
from epsrig.commands._model_args import add_rig_arg
from epsrig.console import emit_json, say

HELP = """\
Opens every configured bus and the load-cell port and listens for --duration seconds of rig time:
ECU frames per DBC message (rate, E2E CRC, alive counter, status flags), each CANopen drive
(heartbeat, NMT and CiA 402 state, identity 0x1018 against the EDS, the PDO mapping the driver will
use, EMCY), the load cell (stream rate, checksum errors, tare). Nothing is commanded: no override,
no drive enabled, no NMT command, no tare. Exit 0 when every device is healthy, 1 with one line per
problem on stderr (the report itself on stderr, or as JSON on stdout with --json).
"""


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="check which devices of the rig answer, and how well (changes no output)",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_arg(p)
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of rig time to listen (default 0.5)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="simulated rig: noise seed (default 0)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a rig config key, e.g. --set linear_motor.node_id=4")
    p.add_argument("--fault", dest="faults", action="append", default=[], metavar="KIND@SECONDS",
                   help="simulated rig: inject a fault, as in `epsrig run` (e.g. ecu_bad_crc@0)")
    p.add_argument("--json", action="store_true", help="the report as one JSON document on stdout")
    p.set_defaults(func=handler)


def handler(args) -> int:
    rep = app.check(args.rig, sets=args.sets, seed=args.seed, faults=args.faults, duration=args.duration)
    if args.json:
        emit_json(rep.to_json())
    else:
        for line in rep.lines():
            say(line)
        for n in rep.notes:
            say(f"note: {n}")
    for p in rep.problems:
        say(f"problem: {p}")
    if not args.json:
        say("all devices healthy" if rep.ok else f"{len(rep.problems)} problem(s)")
    return 0 if rep.ok else 1
