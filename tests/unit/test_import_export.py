"""`epsrig import` / `epsrig export` / `epsrig info`: lossless round trips and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogReader, LogWriter
from epsrig.log.importers import export_csv, import_file


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _awkward_floats(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    v[:8] = [0.1, -0.0, 5e-324, 1.7976931348623157e308, 2.2250738585072014e-308, 1 / 3, 1e16 + 2, 123456789.0]
    return v


def test_csv_import_export_is_bit_exact(tmp_path, capsys):
    n = 2000
    t = np.cumsum(np.full(n, 1e-3)) - 0.5  # negative start, inexact decimal steps
    T_sen = _awkward_floats(n)
    F_r = np.random.default_rng(4).uniform(-3000, 3000, n)
    extra = _awkward_floats(n, 9)
    src = tmp_path / "lab.csv"
    with open(src, "w") as f:
        f.write("t [s],T_sen [Nm],F_r,coil_temp [K]\n")
        for row in zip(t, T_sen, F_r, extra, strict=True):
            f.write(",".join(f"{x:.17g}" for x in row) + "\n")  # 17 digits, not repr: still exact
    code, out, err = run_cli(capsys, "import", src, "--out", tmp_path / "lab.mcap")
    assert code == 0, err
    assert out.strip() == str(tmp_path / "lab.mcap")
    assert "warning" in err and "coil_temp" in err  # extra column kept, with a warning
    r = LogReader(tmp_path / "lab.mcap")
    s = r.signals(["T_sen", "F_r", "coil_temp"])
    for a, b in ((s["t"], t), (s["T_sen"], T_sen), (s["F_r"], F_r), (s["coil_temp"], extra)):
        assert a.tobytes() == b.tobytes()
    assert r.units()["coil_temp"] == "K" and r.metadata["procedure"] == "import"
    code, out, err = run_cli(capsys, "export", tmp_path / "lab.mcap", "--out", tmp_path / "back.csv")
    assert code == 0, err
    lines = (tmp_path / "back.csv").read_text().splitlines()
    assert lines[0] == "t,T_sen,F_r,coil_temp" and len(lines) == n + 1
    back = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    assert back.tobytes() == np.column_stack([t, T_sen, F_r, extra]).tobytes()
    assert lines[1].split(",")[1] == repr(float(T_sen[0])) == "0.1"  # shortest repr
    # and again: export of the re-import is textually identical
    code, _, err = run_cli(capsys, "import", tmp_path / "back.csv", "--out", tmp_path / "again.mcap")
    assert code == 0, err
    export_csv(tmp_path / "again.mcap", tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == (tmp_path / "back.csv").read_text()


def test_units_suffixes_map_and_subset_export(tmp_path, capsys):
    src = tmp_path / "u.csv"
    src.write_text("time;Torque (Nm);x_r [mm];temp [°C]\n0;1.5;2;20\n0.5;2.5;-3;21\n")
    code, out, err = run_cli(capsys, "import", src, "--map", "t=time", "--map", "Torque=T_sen", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["signals"] == ["T_sen", "x_r", "temp"] and doc["rows"] == 2
    assert any("scaled by 0.001" in w for w in doc["warnings"])
    s = LogReader(doc["log"]).signals(["x_r", "T_sen", "temp"])
    assert list(s["x_r"]) == [0.002, -0.003] and list(s["T_sen"]) == [1.5, 2.5] and list(s["t"]) == [0.0, 0.5]
    code, out, err = run_cli(capsys, "export", doc["log"], "--out", "-", "--signals", "temp,T_sen", "--units")
    assert code == 0, err
    assert out.splitlines() == ["t [s],temp [degC],T_sen [Nm]", "0.0,20.0,1.5", "0.5,21.0,2.5"]


BAD_CSV = [
    ("missing_t.csv", "T_sen,F_r\n1,2\n", r"line 1: no 't' column"),
    ("text_cell.csv", "t,T_sen,F_r\n0,1,2\n0.001,abc,2\n", r"line 3, column 'T_sen': 'abc' is not a number"),
    ("empty_cell.csv", "t,T_sen\n0,1\n0.001,\n",
     r"line 3 \(data row 2\), column 'T_sen': empty cell \(--allow-nan accepts gaps as missing values\)"),
    ("nan.csv", "t,T_sen,F_r\n0,1,2\n\n0.001,1,nan\n", r"line 4, column 'F_r': nan is not a finite number"),
    ("inf.csv", "t,T_sen\n0,1\n0.001,-inf\n", r"line 3, column 'T_sen': -inf is not a finite number"),
    ("back_in_time.csv", "t,T_sen\n0,1\n0.002,1\n0.001,1\n", r"line 4: t = 0.001 is not after the previous t = 0.002"),
    ("repeat_t.csv", "t,T_sen\n0,1\n0,1\n", r"line 3: t = 0.0 is not after"),
    ("dup.csv", "t,T_sen,F_r,T_sen [Nm]\n0,1,2,3\n", r"duplicate column 'T_sen' \(columns 2 and 4\)"),
    ("empty.csv", "", r"empty file"),
    ("blank.csv", "\n\n  \n", r"empty file"),
    ("header_only.csv", "t,T_sen\n", r"no data rows"),
    ("unknown_unit.csv", "t,foo [furlong]\n0,1\n", r"column 'foo \[furlong\]': unknown unit 'furlong'"),
    ("wrong_unit.csv", "t,F_r [Nm]\n0,1\n", r"column 'F_r \[Nm\]': unit 'Nm' is not a unit of F_r \(N;"),
    ("wrong_t_unit.csv", "t [m],F_r\n0,1\n", r"column 't \[m\]': unit 'm' is not a unit of t"),
    ("ragged.csv", "t,T_sen\n0,1\n0.001,1,5\n", r"line 3: 3 fields, the header has 2"),
]


@pytest.mark.parametrize("name,content,message", BAD_CSV, ids=[b[0] for b in BAD_CSV])
def test_bad_csv_gives_one_line_and_writes_nothing(tmp_path, capsys, name, content, message):
    src = tmp_path / name
    src.write_text(content)
    out = tmp_path / "out.mcap"
    code, stdout, err = run_cli(capsys, "import", src, "--out", out)
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"epsrig: error: {src}: ")
    import re

    assert re.search(message, err), err
    assert not out.exists() and not (tmp_path / "out.mcap.partial").exists()


def test_existing_log_is_kept_unless_force(tmp_path, capsys):
    src = tmp_path / "a.csv"
    src.write_text("t,T_sen\n0,1\n1,2\n")
    out = tmp_path / "a.mcap"
    out.write_bytes(b"precious")
    code, _, err = run_cli(capsys, "import", src)
    assert code == 2 and "exists already (use --force" in err and out.read_bytes() == b"precious"
    code, _, err = run_cli(capsys, "import", src, "--force")
    assert code == 0 and list(LogReader(out).signals(["T_sen"])["T_sen"]) == [1.0, 2.0]
    code, _, err = run_cli(capsys, "import", src, "--out", out, "--force", "--allow-nan")
    assert code == 0
    src.write_text("t,T_sen\n0,nan\n1,2\n")
    code, _, err = run_cli(capsys, "import", src, "--force", "--allow-nan")
    assert code == 0 and np.isnan(LogReader(out).signals(["T_sen"])["T_sen"][0])
    src.write_text("t,T_sen\nnan,1\n1,2\n")
    code, _, err = run_cli(capsys, "import", src, "--force", "--allow-nan")
    assert code == 2 and "line 2, column 't': nan is not a finite number" in err


def _sample_log(path, closed=True):
    w = LogWriter(path, metadata={"procedure": "preload_id", "seed": 1})
    w.add_signals("/signals", ["T_sen", "F_r"])
    w.add_signals("/estimator", ["F_r_hat"])
    for i in range(3000):
        t = i * 1e-3
        w.write("/signals", t, (t, 2 * t))
        if i % 2 == 0:
            w.write("/estimator", t, (3 * t,))
        if i % 1000 == 0:
            w.write_event(t, "step", f"s{i}", phase="measure")
    w.write_event(2.9, "fault", "loadcell_dropout")
    w.write_event(2.95, "safe_state", "")
    if closed:
        w.close("abort: loadcell_dropout")
    else:
        w.flush()
    return w


def test_info_json_and_text(tmp_path, capsys):
    p = tmp_path / "run.mcap"
    _sample_log(p)
    code, out, err = run_cli(capsys, "info", p, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["truncated"] is False and doc["exit_reason"] == "abort: loadcell_dropout"
    assert doc["duration"] == pytest.approx(2.999)
    assert [(e["t"], e["kind"], e["detail"]) for e in doc["events"]] == [
        (0.0, "step", "s0"), (1.0, "step", "s1000"), (2.0, "step", "s2000"), (2.9, "fault", "loadcell_dropout"),
        (2.95, "safe_state", "")]
    ch = {c["topic"]: c for c in doc["channels"]}
    assert ch["/signals"]["count"] == 3000 and ch["/signals"]["rate"] == pytest.approx(1000.0)
    assert ch["/estimator"]["count"] == 1500 and ch["/events"]["count"] == 5
    assert doc["metadata"]["procedure"] == "preload_id" and doc["metadata"]["seed"] == 1
    code, out, err = run_cli(capsys, "info", p)
    assert code == 0 and "/signals" in out and "loadcell_dropout" in out and "truncated    no" in out


def test_truncated_log_info_and_export(tmp_path, capsys):
    p = tmp_path / "cut.mcap"
    _sample_log(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) * 2 // 3])
    code, out, err = run_cli(capsys, "info", p, "--json")
    assert code == 0 and "truncated" in err
    doc = json.loads(out)
    assert doc["truncated"] is True and doc["exit_reason"] is None and doc["notes"]
    code, out, err = run_cli(capsys, "export", p, "--out", tmp_path / "cut.csv", "--signals", "T_sen")
    assert code == 0 and "truncated" in err
    rows = (tmp_path / "cut.csv").read_text().splitlines()[1:]
    assert len(rows) > 1000 and all(float(a) == float(b) for a, b in (r.split(",") for r in rows))


def test_bad_logs(tmp_path, capsys):
    notlog = tmp_path / "x.mcap"
    notlog.write_text("hello")
    for cmd in (["info", notlog], ["export", notlog, "--out", tmp_path / "o.csv"]):
        code, out, err = run_cli(capsys, *cmd)
        assert code == 2 and err == f"epsrig: error: {notlog}: not an MCAP log (bad magic)\n"
    p = tmp_path / "run.mcap"
    _sample_log(p)
    code, out, err = run_cli(capsys, "export", p, "--out", tmp_path / "o.csv", "--signals", "T_sen,x_r")
    assert code == 2 and err.count("\n") == 1 and "no signal 'x_r'" in err and not (tmp_path / "o.csv").exists()
    code, out, err = run_cli(capsys, "info", tmp_path / "missing.mcap")
    assert code == 2 and "no such log file" in err
    code, out, err = run_cli(capsys, "import", tmp_path / "data.xlsx")
    assert code == 2 and "unknown file type '.xlsx'" in err


def test_export_resamples_other_channels_with_a_note(tmp_path, capsys):
    p = tmp_path / "run.mcap"
    _sample_log(p)
    code, out, err = run_cli(capsys, "export", p, "--out", tmp_path / "all.csv")
    assert code == 0 and "/estimator resampled onto the time base of /signals" in err
    rows = (tmp_path / "all.csv").read_text().splitlines()
    assert rows[0] == "t,T_sen,F_r,F_r_hat" and len(rows) == 3001
    t, _, _, f = (float(x) for x in rows[101].split(","))
    assert f == pytest.approx(3 * t)


def test_mdf4_import_with_map_units_and_two_rates(tmp_path, capsys):
    from asammdf import MDF, Signal

    t1 = np.arange(2000) * 1e-3
    t2 = np.arange(200) * 1e-2
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.sin(t1), t1, name="TorsionBarTorque", unit="Nm"),
                Signal(np.cos(t1), t1, name="omega_rot", unit="rad/s")], common_timebase=True)
    mdf.append([Signal(t2 * 2.0, t2, name="RackForce", unit="kN"),
                Signal(t2 + 20, t2, name="CoolantTemp", unit="degC")], common_timebase=True)
    src = tmp_path / "daq.mf4"
    mdf.save(src, overwrite=True)
    mdf.close()
    code, out, err = run_cli(capsys, "import", src, "--map", "T_sen=TorsionBarTorque", "--map", "F_r=RackForce",
                             "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc["signals"]) == {"T_sen", "omega_rot", "F_r", "CoolantTemp"}
    r = LogReader(doc["log"])
    # one channel on the 1 kHz time base of the first contract signal; the 100 Hz group resampled
    assert [(c["topic"], c["count"]) for c in r.channels()] == [("/signals", 2000)]
    s = r.signals(["T_sen", "omega_rot", "F_r", "CoolantTemp"])
    assert np.array_equal(s["t"], t1) and np.array_equal(s["T_sen"], np.sin(t1))  # as recorded
    # F_r is linear in t, so linear interpolation is exact up to rounding inside the 100 Hz span;
    # after its last sample (1.99 s) it holds the end value
    inside = t1 <= t2[-1]
    assert np.allclose(s["F_r"][inside], t1[inside] * 2000.0, rtol=0, atol=1e-9)  # kN → N
    assert np.all(s["F_r"][~inside] == t2[-1] * 2000.0)
    assert any("resampled 2 channel(s) of 1 other time base(s) (100 Hz) onto the time base of "
               "'TorsionBarTorque' (1000 Hz, 2000 samples)" in w for w in doc["warnings"])
    assert any("RackForce, CoolantTemp end inside" in w for w in doc["warnings"])
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"not an mdf file at all" * 10)
    code, out, err = run_cli(capsys, "import", bad)
    assert code == 2 and err.startswith(f"epsrig: error: {bad}: not a readable MDF file")
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.ones(10), np.arange(10) * 0.1, name="F_r", unit="Nm")])
    mdf.save(tmp_path / "unit.mf4", overwrite=True)
    mdf.close()
    code, out, err = run_cli(capsys, "import", tmp_path / "unit.mf4")
    assert code == 2 and "unit 'Nm' is not a unit of F_r" in err


def test_mat_import_plain_struct_and_dspace(tmp_path, capsys):
    import scipy.io

    t = np.arange(500) * 1e-3
    scipy.io.savemat(tmp_path / "plain.mat", {"t": t[:, None], "T_sen": np.sin(t), "meas": {"F_r": 2 * t, "x": t},
                                              "short": np.ones(3), "label": "run 7"})
    code, out, err = run_cli(capsys, "import", tmp_path / "plain.mat", "--map", "x_r=x", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc["signals"]) == {"T_sen", "F_r", "x_r"}
    assert any("short" in w for w in doc["warnings"])
    s = LogReader(doc["log"]).signals(["T_sen", "F_r", "x_r"])
    assert np.array_equal(s["t"], t) and np.array_equal(s["F_r"], 2 * t) and np.array_equal(s["x_r"], t)
    # dSPACE ControlDesk export: struct with X (time) and Y (Name, Data) entries
    y = np.empty((1, 2), dtype=[("Name", "O"), ("Data", "O")])
    y[0, 0] = ("Model Root/EPS/T_sen", np.cos(t))
    y[0, 1] = ("Model Root/Rig/F_r", 3 * t)
    x = np.empty((1, 1), dtype=[("Name", "O"), ("Data", "O")])
    x[0, 0] = ("Time", t)
    scipy.io.savemat(tmp_path / "ds.mat", {"rec001": {"X": x, "Y": y}})
    code, out, err = run_cli(capsys, "import", tmp_path / "ds.mat", "--json")
    assert code == 0, err
    s = LogReader(json.loads(out)["log"]).signals(["T_sen", "F_r"])
    assert np.array_equal(s["t"], t) and np.array_equal(s["T_sen"], np.cos(t)) and np.array_equal(s["F_r"], 3 * t)
    scipy.io.savemat(tmp_path / "not.mat", {"T_sen": np.sin(t)})
    code, out, err = run_cli(capsys, "import", tmp_path / "not.mat")
    assert code == 2 and "no time vector 't'" in err
    scipy.io.savemat(tmp_path / "back.mat", {"t": t[::-1], "T_sen": t})
    code, out, err = run_cli(capsys, "import", tmp_path / "back.mat")
    assert code == 2 and "variable 't', sample 1" in err and "increase strictly" in err
    (tmp_path / "junk.mat").write_bytes(b"\x00" * 300)
    code, out, err = run_cli(capsys, "import", tmp_path / "junk.mat")
    assert code == 2 and "not a readable .mat file" in err and err.count("\n") == 1


def test_import_file_api(tmp_path):
    src = tmp_path / "a.csv"
    src.write_text("# exported by the DAQ\n\nt,T_sen,T_em\r\n0,1,2\r\n0.001,3,4\r\n")
    res = import_file(src)
    assert res.log == tmp_path / "a.mcap" and res.rows == 2 and res.signals == ["T_sen", "T_em"]
    assert res.warnings == [] and res.source_format == "csv"
    s = LogReader(res.log).signals(["T_em"])
    assert list(s["t"]) == [0.0, 0.001] and list(s["T_em"]) == [2.0, 4.0]


def test_mdf4_groups_at_three_rates_resample_onto_the_first_contract_signal(tmp_path, capsys):
    from asammdf import MDF, Signal

    t_slow, t_fast, t_can = np.arange(20) * 0.1, np.arange(2000) * 1e-3, np.arange(400) * 5e-3
    mdf = MDF(version="4.10")
    mdf.append([Signal(t_slow + 20.0, t_slow, name="CoolantTemp", unit="degC")])  # no contract signal
    mdf.append([Signal(np.sin(t_fast), t_fast, name="T_sen", unit="Nm")])
    mdf.append([Signal(3.0 * t_can, t_can, name="omega_rot", unit="rad/s")])
    src = tmp_path / "three.mf4"
    mdf.save(src, overwrite=True)
    mdf.close()
    res = import_file(src)
    r = LogReader(res.log)
    s = r.signals(["T_sen", "omega_rot", "CoolantTemp"])
    assert np.array_equal(s["t"], t_fast) and np.array_equal(s["T_sen"], np.sin(t_fast))
    inside = t_fast <= t_can[-1]
    assert np.allclose(s["omega_rot"][inside], 3.0 * t_fast[inside], rtol=0, atol=1e-12)
    assert np.allclose(s["CoolantTemp"][t_fast <= t_slow[-1]], t_fast[t_fast <= t_slow[-1]] + 20.0, atol=1e-12)
    assert "(10 Hz, 200 Hz) onto the time base of 'T_sen' (1000 Hz, 2000 samples)" in " ".join(res.warnings)


def test_mdf4_group_outside_the_time_base_is_one_line(tmp_path, capsys):
    from asammdf import MDF, Signal

    t1, t2 = np.arange(100) * 1e-2, 5.0 + np.arange(10) * 0.1
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.ones(100), t1, name="T_sen", unit="Nm")])
    mdf.append([Signal(np.ones(10), t2, name="Late", unit="V")])
    src = tmp_path / "late.mf4"
    mdf.save(src, overwrite=True)
    mdf.close()
    code, out, err = run_cli(capsys, "import", src)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert err.startswith(f"epsrig: error: {src}: channel 'Late' (t = 5..5.9 s) does not overlap the time "
                          "base of 'T_sen' (t = 0..0.99 s)"), err
    assert not (tmp_path / "late.mcap").exists()


# --- CSV dialects that lab tools export ---------------------------------------------------------------
def _import_csv(tmp_path, capsys, text, *args, name="lab.csv"):
    src = tmp_path / name
    src.write_bytes(text.encode("utf-8"))
    code, out, err = run_cli(capsys, "import", src, "--json", *args)
    return src, code, out, err


def test_csv_semicolon_decimal_comma_is_detected(tmp_path, capsys):
    src, code, out, err = _import_csv(tmp_path, capsys, "t;T_sen;F_r\n0,000;1,5;-2,25e3\n0,001;-0,125;,5\n")
    assert code == 0, err
    doc = json.loads(out)
    assert any("decimal comma (detected" in w for w in doc["warnings"])
    s = LogReader(doc["log"]).signals(["T_sen", "F_r"])
    assert list(s["t"]) == [0.0, 0.001] and list(s["T_sen"]) == [1.5, -0.125] and list(s["F_r"]) == [-2250.0, 0.5]
    # a cell with a thousands point is not a number in that dialect: one line naming line and column
    src, code, out, err = _import_csv(tmp_path, capsys, "t;F_r\n0;1,5\n0,001;1.234,5\n", name="k.csv")
    assert code == 2 and err == (f"epsrig: error: {src}: line 3, column 'F_r': '1.234,5' is not a number "
                                 "(read with decimal comma)\n")


def test_csv_decimal_option(tmp_path, capsys):
    # tab separated, one column: nothing to detect from; --decimal , says it
    src, code, out, err = _import_csv(tmp_path, capsys, "t\tT_sen\n0\t2\n1\t3,25\n", "--decimal", ",")
    assert code == 0, err
    assert list(LogReader(json.loads(out)["log"]).signals(["T_sen"])["T_sen"]) == [2.0, 3.25]
    # --decimal . reads a ';' file with points even if a comma cell would suggest otherwise
    src, code, out, err = _import_csv(tmp_path, capsys, "t;T_sen\n0;1.5\n1;2.5\n", "--decimal", ".", name="p.csv")
    assert code == 0, err
    # a decimal comma cannot be told from the separator in a ',' file
    src, code, out, err = _import_csv(tmp_path, capsys, "t,T_sen\n0,1\n", "--decimal", ",", name="c.csv")
    assert code == 2 and err.startswith(f"epsrig: error: {src}: decimal comma given, but ',' also separates")
    mat = tmp_path / "x.mat"
    mat.write_bytes(b"")
    code, out, err = run_cli(capsys, "import", mat, "--decimal", ",")
    assert code == 2 and err == f"epsrig: error: {mat}: --decimal applies to CSV files only\n"


def test_csv_units_row_under_the_header(tmp_path, capsys):
    src, code, out, err = _import_csv(tmp_path, capsys, "t;T_sen;x_r;Supply\n[s];(Nm);mm;V\n0;1;2;12\n1;3;4;13\n")
    assert code == 0, err
    doc = json.loads(out)
    r = LogReader(doc["log"])
    s = r.signals(["T_sen", "x_r", "Supply"])
    assert list(s["x_r"]) == [0.002, 0.004] and list(s["T_sen"]) == [1.0, 3.0]  # mm → m, row 2 is no data
    assert r.units()["Supply"] == "V"
    bad = [("F_r\nNm", r"line 2 \(units row\): column 'F_r': unit 'Nm' is not a unit of F_r \(N;"),
           ("foo\nfurlong", r"line 2 \(units row\): column 'foo': unknown unit 'furlong'"),
           ("F_r [kN]\nN", r"line 2, column 'F_r \[kN\]': unit 'N' in the units row but 'kN' in the header")]
    import re

    for i, (cols, message) in enumerate(bad):
        head, units = cols.split("\n")
        src, code, out, err = _import_csv(tmp_path, capsys, f"t;{head}\ns;{units}\n0;1\n", name=f"u{i}.csv")
        assert code == 2 and err.count("\n") == 1 and err.startswith(f"epsrig: error: {src}: ")
        assert re.search(message, err), err


def test_csv_iso_date_times_as_time_column(tmp_path, capsys):
    text = ("Zeitstempel;T_sen;F_r\nISO 8601;Nm;kN\n"
            "2026-12-17T10:15:00,000;0,5;1,0\n2026-12-17T10:15:00,001;0,75;1,5\n"
            "2026-12-17 10:15:01.5;1;2\n")
    src, code, out, err = _import_csv(tmp_path, capsys, text)
    assert code == 0, err
    doc = json.loads(out)
    assert any("column 'Zeitstempel' (date-times) used as t" in w for w in doc["warnings"])
    r = LogReader(doc["log"])
    assert r.metadata["time_origin"] == "2026-12-17T10:15:00,000"
    s = r.signals(["T_sen", "F_r"])
    assert list(s["t"]) == [0.0, 0.001, 1.5] and list(s["F_r"]) == [1000.0, 1500.0, 2000.0]
    # with a time zone, and named t through --map
    text = "Time,T_sen\n2026-12-17T10:15:00Z,1\n2026-12-17T11:15:00.25+01:00,2\n"
    src, code, out, err = _import_csv(tmp_path, capsys, text, "--map", "t=Time", name="tz.csv")
    assert code == 0, err
    assert list(LogReader(json.loads(out)["log"]).signals(["T_sen"])["t"]) == [0.0, 0.25]
    bad = [("t,T_sen\n2026-12-17T10:15:00,1\n2026-12-17T10:15:61,2\n",
            r"line 3, column 't': '2026-12-17T10:15:61' is not an ISO date-time"),
           ("t,T_sen\n2026-12-17T10:15:00,1\n2026-12-17T10:15:01Z,2\n",
            r"line 3, column 't': '2026-12-17T10:15:01Z' mixes date-times with and without a time zone"),
           ("t,T_sen\n2026-12-17T10:15:01,1\n2026-12-17T10:15:00,2\n",
            r"line 3: t = -1.0 is not after the previous t = 0.0"),
           ("t,T_sen\n2026-12-17T10:15:00,1\n2026-12-17T10:15:01,x\n",
            r"line 3, column 'T_sen': 'x' is not a number"),
           ("t,T_sen\n2026-12-17T10:15:00,1\n2026-12-17T10:15:01,2,3\n",
            r"line 3: 3 fields, the header has 2")]
    import re

    for i, (text, message) in enumerate(bad):
        src, code, out, err = _import_csv(tmp_path, capsys, text, name=f"d{i}.csv")
        assert code == 2 and err.count("\n") == 1 and err.startswith(f"epsrig: error: {src}: "), err
        assert re.search(message, err), err
