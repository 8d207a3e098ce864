"""A user effect file whose code raises (on import or in one of its functions: the model's, or what
diagnose and the refit ask of it) stops with one line naming the file and the line of the user's
code, exit 2 (never an internal error, exit 70)."""

from __future__ import annotations

import pytest

from epsrig.cli import main
from epsrig.config import config_path

HEADER = "import numpy as np\nfrom estimator.effects import Effect, Param\n"

RAISES_IN_COLUMNS = HEADER + '''

def columns(sig, nl):
    w = sig["abs_omega"]
    return {"c": w / sig["no_such_signal"]}


EFFECT = Effect(name="broken", summary="raises in columns_fn", doc="-", equation="T_extra = c",
                params=[Param("c", "Nm", 0.0)], uses=("omega_rot",), columns_fn=columns)
'''

#: the model is fine; the function standing in for HOOK raises on line 10 (its first argument is the
#: logs' excitation data, or the params)
RAISES_IN_HOOK = HEADER + '''

def columns(sig, nl):
    return {"c": sig["u"]}


def hook(*args):
    return args[0].no_such_field


EFFECT = Effect(name="broken", summary="raises in a hook", doc="-", equation="T_extra = c u",
                params=[Param("c", "Nm", 0.0)], uses=("omega_rot",), columns_fn=columns, HOOK=hook)
'''

RAISES_ON_IMPORT = HEADER + '''
SCALE = 1.0
OFFSET = SCALE / 0.0
'''


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("cmd,fn,text,line,error", [
    ("diagnose", "columns_fn", RAISES_IN_COLUMNS, 7, "KeyError: 'no_such_signal'"),
    ("fit", "columns_fn", RAISES_IN_COLUMNS, 7, "KeyError: 'no_such_signal'"),
    ("diagnose", "excitation_fn", RAISES_IN_HOOK, 10, "AttributeError"),
    ("diagnose", "cautions_fn", RAISES_IN_HOOK, 10, "AttributeError"),
    ("fit", "refit_step_fn", RAISES_IN_HOOK, 10, "AttributeError"),
])
def test_effect_function_raising_names_file_and_line(cmd, fn, text, line, error, tmp_path, preload_log, capsys):
    f = tmp_path / "broken.py"
    f.write_text(text.replace("HOOK", fn))
    if cmd == "diagnose":
        argv = ["diagnose", str(preload_log), "--params", str(config_path("eps.toml")), "--effect-file", str(f),
                "--json"]
    else:
        argv = ["fit", "friction", str(preload_log), "--with", "broken", "--effect-file", str(f),
                "--out", str(tmp_path / "p.toml")]
    code = main(argv)
    out = _one_line(capsys)
    assert code == 2, out
    assert f"{f}, line {line}: broken.{fn}: {error}" in out, out


def test_effect_file_raising_on_import_names_file_and_line(tmp_path, capsys):
    f = tmp_path / "bad_import.py"
    f.write_text(RAISES_ON_IMPORT)
    code = main(["effects", "--effect-file", str(f)])
    line = _one_line(capsys)
    assert code == 2 and f"{f}, line 5" in line and "ZeroDivisionError" in line


def test_effect_file_syntax_error_names_file_and_line(tmp_path, capsys):
    f = tmp_path / "bad_syntax.py"
    f.write_text(HEADER + "def columns(sig, nl)\n    return {}\n")
    code = main(["effects", "--effect-file", str(f)])
    line = _one_line(capsys)
    assert code == 2 and f"{f}, line 3" in line and "SyntaxError" in line
