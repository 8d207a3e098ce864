"""`estimate`, `info`, `export` over several logs: one result each, in the order given; outputs per log."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogReader, LogWriter


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _log(path, scale: float, n: int = 500):
    with LogWriter(path, metadata={"procedure": "import", "seed": int(scale)}) as w:
        w.add_signals("/signals", ["T_sen", "F_r"])
        t = np.arange(n) * 1e-3
        w.write_block("/signals", t, np.column_stack([scale * t, -scale * t]))
    return path


def test_info_several_logs_one_summary_each(tmp_path, capsys):
    a, b = _log(tmp_path / "a.mcap", 1.0), _log(tmp_path / "b.mcap", 2.0, n=800)
    code, out, err = run_cli(capsys, "info", a, b, "--json")
    assert code == 0, err
    docs = json.loads(out)
    assert [d["file"] for d in docs] == [str(a), str(b)]
    assert [d["metadata"]["seed"] for d in docs] == [1, 2] and docs[1]["duration"] == pytest.approx(0.799)
    code, out, err = run_cli(capsys, "info", a, "--json")  # one log: the document itself, as before
    assert code == 0 and json.loads(out)["file"] == str(a)
    code, out, err = run_cli(capsys, "info", a, b)
    assert code == 0 and out.count("  duration ") == 2 and out.index(str(a)) < out.index(str(b))
    code, out, err = run_cli(capsys, "info", a, tmp_path / "missing.mcap")
    assert code == 2 and err == f"epsrig: error: {tmp_path / 'missing.mcap'}: no such log file\n"


def test_export_several_logs_to_a_folder_or_a_pattern(tmp_path, capsys):
    a, b = _log(tmp_path / "a.mcap", 1.0), _log(tmp_path / "b.mcap", 2.0)
    code, out, err = run_cli(capsys, "export", a, b, "--out", f"{tmp_path}/csv/", "--json")
    assert code == 0, err
    docs = json.loads(out)
    assert [d["csv"] for d in docs] == [str(tmp_path / "csv" / "a.csv"), str(tmp_path / "csv" / "b.csv")]
    for d, scale in zip(docs, (1.0, 2.0), strict=True):
        rows = np.loadtxt(d["csv"], delimiter=",", skiprows=1)
        assert np.array_equal(rows[:, 1], scale * rows[:, 0])  # each file holds its own log
    code, out, err = run_cli(capsys, "export", a, b, "--out", tmp_path / "p" / "{stem}-T.csv", "--signals", "T_sen")
    assert code == 0, err
    assert (tmp_path / "p" / "a-T.csv").read_text().startswith("t,T_sen\n") and (tmp_path / "p" / "b-T.csv").exists()
    bad = [(["--out", tmp_path / "one.csv"], "--out {0}: 2 logs need an output folder (ending in '/') or a "
            "pattern with {{stem}}, e.g. --out csv/{{stem}}.csv"),
           (["--out", "-"], "--out -: 2 logs do not fit one CSV stream (give a folder or a pattern with {{stem}})")]
    for args, message in bad:
        code, out, err = run_cli(capsys, "export", a, b, *args)
        assert code == 2 and err == "epsrig: error: " + message.format(args[1]) + "\n"
    assert not (tmp_path / "one.csv").exists()
    (tmp_path / "other").mkdir()
    a2 = shutil.copy(a, tmp_path / "other" / "a.mcap")
    code, out, err = run_cli(capsys, "export", a, a2, "--out", f"{tmp_path}/csv2/")
    assert code == 2 and err.startswith(f"epsrig: error: --out {tmp_path}/csv2/: {a} and {a2} would both write ")
    code, out, err = run_cli(capsys, "export", a, "--out", tmp_path / "{stem}.mcap")
    assert code == 2 and "would overwrite the log" in err


def test_estimate_several_logs_one_result_each(step_log, tmp_path, capsys):
    copy = shutil.copy(step_log, tmp_path / "again.mcap")
    code, out, err = run_cli(capsys, "estimate", step_log, "--params", "eps", "--json")
    assert code == 0, err
    one = json.loads(out)
    code, out, err = run_cli(capsys, "estimate", step_log, copy, "--params", "eps", "--json",
                             "--out", f"{tmp_path}/est/")
    assert code == 0, err
    docs = json.loads(out)
    assert [d["log"] for d in docs] == [str(step_log), str(copy)]
    for d in docs:  # the same data give the same figures, log by log
        assert d["rmse"] == one["rmse"] and d["max_abs"] == one["max_abs"]
    assert docs[1]["out"] == str(tmp_path / "est" / "again-estimate.mcap")
    est = LogReader(docs[1]["out"]).signals(["F_r_hat"])["F_r_hat"]
    assert est.size == one["n"] and np.isfinite(est).all()
    code, out, err = run_cli(capsys, "estimate", step_log, copy, "--params", "eps")
    assert code == 0 and err.count("F_r_hat vs F_r: rmse") == 2 and f"{copy}: F_r_hat vs F_r" in err
    code, out, err = run_cli(capsys, "estimate", step_log, copy, "--params", "eps", "--out", tmp_path / "e.mcap")
    assert code == 2 and "2 logs need an output folder" in err
