"""Options shared by commands: the model's (`epsrig compare`, `epsrig diagnose`) and the rig's
(`epsrig run`, `check`, `investigate`).

Not a command: the leading underscore keeps epsrig/cli.py's discovery (`epsrig/commands/*.py` with
`add_parser`) from loading it. No heavy imports here, so that `epsrig --help` stays fast.
"""

from __future__ import annotations

#: s, shown in the --ecu-delay help; must equal identification.measured.ECU_DELAY (a test checks it;
#: not imported here because that module pulls in numpy/scipy)
ECU_DELAY_HELP_DEFAULT = 0.002


def add_rig_arg(p) -> None:
    """--rig: which rig config (config/rig.NAME.toml, or a file) the command drives."""
    p.add_argument("--rig", default="sim", metavar="RIG",
                   help="rig config: 'sim' (default: the simulated rig through its CAN and serial protocols), "
                   "'sim-direct' (the same plant at signal level, faster), 'lab' or a TOML file")


def add_model_args(p) -> None:
    """The LOG positional and --report, --ecu-delay, --json, after the command's own options
    (the order of the help text)."""
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP log(s) of one unit, pooled")
    p.add_argument("--report", metavar="DIR", help="write PNG plots and report.html here")
    # not given: None, which prepare_log resolves to the log's own (identification.measured.ecu_delay_of)
    p.add_argument("--ecu-delay", type=float, default=None, metavar="S",
                   help="ECU signal filter delay the load cell lacks (s; default: the log's own, which `epsrig "
                   f"import --ecu-delay` recorded, {ECU_DELAY_HELP_DEFAULT:g} for a log of epsrig's own rig)")
    p.add_argument("--json", action="store_true", help="the result as one JSON document on stdout")
    p.add_argument("--force", action="store_true",
                   help="pool logs whose metadata name different units: warn instead of stop (faulted runs "
                   "are left out all the same)")

