"""A log cut short by a crash is said, not hidden: every command that reads a log prints the
reader's truncation note once on stderr and goes on with the data up to the last complete chunk;
a log cut before its first complete chunk of signals stops with one line naming the file and the
truncation."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from test_compare_arrays import synth
from test_ident_arrays import _sweep_signals, synth_preload_log

from epsrig.cli import main
from epsrig.config import config_path
from epsrig.log import LogReader, LogWriter

EPS = str(config_path("eps.toml"))
NOTE = re.compile(r"^epsrig: note: (?P<path>.+): truncated at byte \d+ of \d+ \(writer did not close the "
                  r"log\); read \d+ complete chunks, data up to log time [0-9.]+ s$")


def _write(path, sig, events=(), procedure="preload-id", **writer):
    names = [k for k in sig if k != "t"]
    writer = {"chunk_size": 1 << 16, **writer}
    with LogWriter(path, metadata={"procedure": procedure, "seed": 0}, **writer) as w:
        w.add_signals("/signals", names)
        for e in events:
            w.write_event(e["t"], e["kind"], e.get("detail", ""), **(e.get("params") or {}))
        step = 500  # 0.5 s per block, as the online writer flushes
        for i in range(0, len(sig["t"]), step):
            w.write_block("/signals", sig["t"][i: i + step],
                          np.column_stack([sig[k][i: i + step] for k in names]))
    return path


def _cut(path, fraction):
    data = path.read_bytes()
    out = path.with_name(path.stem + f"-cut{int(fraction * 100)}.mcap")
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("truncated")
    pre, ev = synth_preload_log(seed=1)
    sweep, _ = _sweep_signals()
    return {
        "synth": _cut(_write(d / "synth.mcap", synth(T=12.0)), 0.8),
        "preload": _cut(_write(d / "preload.mcap", pre, ev), 0.8),
        "sweep": _cut(_write(d / "sweep.mcap", sweep, procedure="sine-sweep"), 0.8),
        # one chunk of signals (written at close), cut in half: no complete chunk is left
        "half": _cut(_write(d / "onechunk.mcap", synth(T=12.0), chunk_size=1 << 30, flush_interval=1e9), 0.5),
    }


def _run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err.splitlines()


def _notes(err, path):
    found = [ln for ln in err if ln.startswith("epsrig: note:") and "truncated" in ln]
    assert len(found) == 1, err  # said once, even by a command that opens the log twice
    m = NOTE.match(found[0])
    assert m and m.group("path") == str(path), found[0]


@pytest.mark.parametrize("cmd,log", [
    (["estimate", "--params", EPS, "--json"], "synth"),
    (["compare", "--params", EPS, "--json"], "synth"),
    (["diagnose", "--params", EPS, "--json"], "synth"),
    (["fit", "friction", "--json"], "preload"),
    (["fit", "lugre", "--params", EPS, "--json"], "sweep"),
    (["info", "--json"], "synth"),
    (["export", "--out", "-"], "synth"),
])
def test_commands_say_the_truncation_once_and_go_on(cmd, log, logs, capsys):
    path = logs[log]
    r = LogReader(path)
    assert r.truncated
    n_read = len(r.signals(["T_sen"])["t"])
    r.close()
    capsys.readouterr()
    code, out, err = _run(cmd + [str(path)], capsys)
    assert code == 0, err
    _notes(err, path)
    if cmd[0] == "export":
        assert len(out.splitlines()) == n_read + 1  # header + every sample up to the cut
    else:
        json.loads(out)
    assert 1000 < n_read  # the cut left most of the data, which the command used


@pytest.mark.parametrize("cmd", [
    ["fit", "friction"],
    ["estimate", "--params", EPS],
    ["compare", "--params", EPS],
    ["diagnose", "--params", EPS],
    ["fit", "lugre", "--params", EPS],
])
def test_a_log_cut_before_its_first_chunk_names_the_file_and_the_truncation(cmd, logs, capsys):
    path = logs["half"]
    code, out, err = _run(cmd + [str(path)], capsys)
    assert code == 2 and out == ""
    _notes(err, path)
    errors = [ln for ln in err if not ln.startswith("epsrig: note:")]
    assert len(errors) == 1, err
    assert re.match(rf"^epsrig: error: {re.escape(str(path))}: 0 sample\(s\) on /signals, the log is "
                    r"truncated at byte \d+ of \d+", errors[0]), errors[0]
