"""`epsrig import` of compressed CSV (as labs store long exports) and of CSV with gaps (empty cells)."""

from __future__ import annotations

import bz2
import gzip
import json
import lzma
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogReader

# a ';' file with decimal comma and a units row: every detection the plain CSV reader does
DIALECT = "t;T_sen;F_r\ns;Nm;kN\n0,000;1,5;-2,25\n0,001;-0,125;0,5\n0,002;0,25;1\n"


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("suffix,opener", [(".gz", gzip.open), (".bz2", bz2.open), (".xz", lzma.open)])
def test_compressed_csv_reads_like_the_plain_file(tmp_path, capsys, suffix, opener):
    plain = tmp_path / "plain.csv"
    plain.write_text(DIALECT)
    packed = tmp_path / f"run.csv{suffix}"
    with opener(packed, "wb") as f:
        f.write(DIALECT.encode())
    code, out, err = run_cli(capsys, "import", plain, "--json")
    assert code == 0, err
    ref = json.loads(out)
    code, out, err = run_cli(capsys, "import", packed, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["log"] == str(tmp_path / "run.mcap")  # the compression suffix goes, not only the last one
    assert doc["rows"] == ref["rows"] == 3 and doc["signals"] == ref["signals"]
    assert any("decimal comma (detected" in w for w in doc["warnings"])
    a = LogReader(ref["log"]).signals(["T_sen", "F_r"])
    b = LogReader(doc["log"]).signals(["T_sen", "F_r"])
    for k in ("t", "T_sen", "F_r"):
        assert np.array_equal(a[k], b[k]), k
    assert list(b["F_r"]) == [-2250.0, 500.0, 1000.0]


def test_broken_or_unsupported_compressed_files_are_one_line(tmp_path, capsys):
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(gzip.compress(DIALECT.encode())[:-12])  # a download cut short
    code, out, err = run_cli(capsys, "import", cut)
    assert code == 2 and err.count("\n") == 1 and err.startswith(f"epsrig: error: {cut}: ")
    mdf = tmp_path / "x.mf4.gz"
    mdf.write_bytes(gzip.compress(b"MDF"))
    code, out, err = run_cli(capsys, "import", mdf)
    assert code == 2 and err == (f"epsrig: error: {mdf}: compressed .mf4 file: only CSV is read compressed "
                                 "(.csv.gz); decompress it first\n")
    assert not (tmp_path / "cut.mcap").exists()


GAPS = [
    (",", "t,T_sen,F_r\n0,1,2\n0.001,,3\n\n0.002,1.5,\n0.003,\"\",4\n"),
    ("\t", "t\tT_sen\tF_r\n0\t1\t2\n0.001\t \t3\n\n0.002\t1.5\t\n0.003\t\"\"\t4\n"),
    (";", "t;T_sen;F_r\n0;1;2\n0,001;;3\n\n0,002;1,5;\n0,003;\"\";4\n"),
]


@pytest.mark.parametrize("delim,text", GAPS, ids=["comma", "tab", "semicolon"])
def test_empty_cells_are_gaps_with_allow_nan(tmp_path, capsys, delim, text):
    src = tmp_path / "gaps.csv"
    src.write_text(text)
    code, out, err = run_cli(capsys, "import", src, "--out", tmp_path / "a.mcap")
    assert code == 2 and out == ""
    assert err == (f"epsrig: error: {src}: line 3 (data row 2), column 'T_sen': empty cell (--allow-nan "
                   "accepts gaps as missing values)\n")
    assert not (tmp_path / "a.mcap").exists()
    code, out, err = run_cli(capsys, "import", src, "--allow-nan", "--out", tmp_path / "b.mcap")
    assert code == 0, err
    s = LogReader(tmp_path / "b.mcap").signals(["T_sen", "F_r"])
    assert list(s["t"]) == [0.0, 0.001, 0.002, 0.003]
    assert np.array_equal(s["T_sen"], [1.0, np.nan, 1.5, np.nan], equal_nan=True)
    assert np.array_equal(s["F_r"], [2.0, 3.0, np.nan, 4.0], equal_nan=True)


def test_a_gap_in_the_time_column_stops_even_with_allow_nan(tmp_path, capsys):
    src = tmp_path / "t.csv"
    src.write_text("t,T_sen\n0,1\n,2\n")
    code, out, err = run_cli(capsys, "import", src, "--allow-nan")
    assert code == 2 and err == f"epsrig: error: {src}: line 3, column 't': nan is not a finite number\n"


@pytest.mark.skipif(not os.environ.get("EPSRIG_INDEPENDENT_RIG"),
                    reason="EPSRIG_INDEPENDENT_RIG (a folder of independent-rig units) not set")
def test_independent_rig_sweep_imports_compressed(tmp_path, capsys):
    src = Path(os.environ["EPSRIG_INDEPENDENT_RIG"]) / "null" / "sweep.csv.gz"
    local = tmp_path / src.name
    shutil.copy(src, local)  # the folder may be read-only: the log goes next to the copy
    code, out, err = run_cli(capsys, "import", local, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["log"] == str(tmp_path / "sweep.mcap") and doc["warnings"] == []
    r = LogReader(doc["log"])
    assert {"T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r"} <= set(r.signal_names())
    t = r.signals(["F_r"])["t"]
    assert abs(float(np.median(np.diff(t))) - 1e-3) < 1e-9  # the README's 1 kHz
