"""`compare` and `diagnose` share their LOG / --report / --ecu-delay / --json options through
epsrig/commands/_model_args.py, which is not itself a command."""

from __future__ import annotations

import re

from epsrig.cli import build_parser
from epsrig.commands import _model_args
from identification.measured import ECU_DELAY


def _sub(name):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub, sub.choices.get(name)


def _opts(p) -> dict[str, tuple]:
    return {a.dest: (tuple(a.option_strings), a.metavar, a.help, a.default, a.nargs, a.type)
            for a in p._actions if a.dest != "help"}


def test_helper_module_is_not_a_command():
    sub, _ = _sub("compare")
    assert "_model_args" not in sub.choices and "model_args" not in sub.choices
    assert {"compare", "diagnose", "fit", "run", "estimate"} <= set(sub.choices)


def test_shared_options_are_the_same_in_both_commands():
    _, pc = _sub("compare")
    _, pd = _sub("diagnose")
    oc, od = _opts(pc), _opts(pd)
    shared = ("logs", "report", "ecu_delay", "json", "force")
    for k in shared:
        assert oc[k] == od[k], k
    assert oc["ecu_delay"][3] is None  # not given -> the reference ECU's delay, resolved in the handler
    # each command keeps its own options, in the order of the help text
    assert [a.dest for a in pc._actions] == ["help", "params", "logs", "report", "ecu_delay", "json", "force"]
    assert [a.dest for a in pd._actions] == ["help", "params", "effect_file", "rig", "logs", "report",
                                              "ecu_delay", "json", "force"]
    assert pc.get_default("func").__module__ == "epsrig.commands.compare"
    assert pd.get_default("func").__module__ == "epsrig.commands.diagnose"


def test_help_default_is_the_module_default():
    assert _model_args.ECU_DELAY_HELP_DEFAULT == ECU_DELAY
    _, pc = _sub("compare")
    m = re.search(r", ([0-9.e-]+) for a log of epsrig's own rig\)", _opts(pc)["ecu_delay"][2])
    assert m and float(m.group(1)) == ECU_DELAY
