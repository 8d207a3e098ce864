"""Long analysis shows progress on a terminal and nothing in a pipe: `diagnose`, `compare` and
`fit lugre` tick a bar on stderr when it is a terminal (what a lab engineer watches for a minute),
and print exactly their results when it is not (CI logs, `--json` piped into another tool)."""

from __future__ import annotations

import contextlib
import io

import pytest

from epsrig.cli import main
from epsrig.config import config_path


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _stderr_of(argv, err) -> str:
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    return err.getvalue()


@pytest.mark.parametrize("cmd", ["diagnose", "compare", "fit lugre"])
def test_a_bar_on_a_terminal_none_in_a_pipe(cmd, preload_log, sine_sweep_log):
    eps = str(config_path("eps.toml"))
    logs = [str(sine_sweep_log)] if cmd == "fit lugre" else [str(preload_log), str(sine_sweep_log)]
    argv = [*cmd.split(), *logs, "--params", eps, "--json"]
    piped = _stderr_of(argv, io.StringIO())
    shown = _stderr_of(argv, Terminal())
    name = cmd.split()[-1] if cmd != "fit lugre" else "fit lugre"
    assert name + ":" in shown and "\r" in shown, shown[-400:]  # tqdm redraws the line in place
    assert name + ":" not in piped and "\r" not in piped, piped[-400:]
