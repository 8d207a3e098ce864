"""The `epsrig` command line contract: `--help` everywhere, one-line errors, no tracebacks.

Runs the real entry point in a subprocess (`python -m epsrig.cli`)."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from epsrig.cli import build_parser


def epsrig(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epsrig.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def _subcommands() -> list[str]:
    parser = build_parser()
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return sorted(a.choices)
    return []


def test_top_level_help_lists_the_commands():
    r = epsrig("--help")
    assert r.returncode == 0 and r.stderr == ""
    for cmd in ("info", "import", "export"):
        assert cmd in r.stdout
    assert {"info", "import", "export"} <= set(_subcommands())


def test_version():
    r = epsrig("--version")
    assert r.returncode == 0 and r.stdout.startswith("epsrig ")


def test_every_subcommand_has_help():
    cmds = _subcommands()
    assert len(cmds) >= 3
    # one interpreter for all of them (each --help is its own parse), then spot-check one subprocess
    code = ("import sys\nfrom epsrig.cli import main\nfailed = []\n"
            f"for c in {cmds!r}:\n"
            "    try:\n        main([c, '--help'])\n        failed.append((c, 'no exit'))\n"
            "    except SystemExit as e:\n        if e.code not in (0, None): failed.append((c, e.code))\n"
            "print(failed, file=sys.stderr)\nsys.exit(1 if failed else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    for cmd in ("info", "import", "export"):
        r = epsrig(cmd, "--help")
        assert r.returncode == 0 and "usage: epsrig " + cmd in r.stdout, r.stderr


@pytest.mark.parametrize("argv,needle", [
    (["no-such-command"], "invalid choice"),
    (["info"], "the following arguments are required: LOG"),
    (["export", "x.mcap"], "the following arguments are required: --out"),
    (["info", "missing.mcap"], "missing.mcap: no such log file"),
    (["info", "notes.txt"], "notes.txt: not an MCAP log (bad magic)"),
    (["import", "bad.csv"], "bad.csv: line 3, column 'T_sen': 'x' is not a number"),
    (["import", "missing.csv"], "missing.csv: file not found"),
    (["import", "bad.csv", "--map", "oops"], "--map 'oops': expected NAME=SOURCE_CHANNEL"),
    (["export", "notes.txt", "--out", "o.csv"], "not an MCAP log"),
])
def test_bad_input_gives_one_line_and_no_traceback(tmp_path, argv, needle):
    (tmp_path / "notes.txt").write_text("not a log\n")
    (tmp_path / "bad.csv").write_text("t,T_sen\n0,1\n0.001,x\n")
    r = epsrig(*argv, cwd=tmp_path)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("epsrig"), r.stderr
    assert needle in r.stderr, r.stderr


def test_no_command_prints_help_and_fails():
    r = epsrig()
    assert r.returncode == 2 and "usage: epsrig" in r.stderr and "Traceback" not in r.stderr


def test_benchmark_runner_lists_and_rejects_unknown_names():
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--list"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "log_read" in r.stdout.split()
    r = subprocess.run([sys.executable, "-m", "benchmarks", "no_such_bench"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "unknown benchmark 'no_such_bench'" in r.stderr


def test_benchmark_table_format():
    from benchmarks.__main__ import table

    out = table({"log_read": {"value": 0.2187, "unit": "s", "peer": "asammdf", "ratio": 1.6019}})
    lines = out.splitlines()
    assert lines[0].split() == ["benchmark", "value", "unit", "peer", "ratio"]
    assert lines[2].split() == ["log_read", "0.2187", "s", "asammdf", "1.602"]


def test_blas_runs_one_thread_unless_the_user_chose(monkeypatch):
    from epsrig.cli import BLAS_THREADS, single_threaded_blas

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "4")  # the user's choice stands
    single_threaded_blas()
    import os

    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    assert os.environ["OMP_NUM_THREADS"] == "4"
    assert "OPENBLAS_NUM_THREADS" in BLAS_THREADS
