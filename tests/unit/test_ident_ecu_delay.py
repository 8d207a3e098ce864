"""`fit lugre` measures the friction (eq. 1d) as every other fit does: with F_r aligned to the ECU
signals by the ECU filter delay (identification.measured). On a sweep whose ECU signals lag the load
cell by that delay, as on the rig, the LuGre parameters of the truth come back."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from epsrig.cli import main
from identification.measured import ECU_DELAY

sys.path.insert(0, str(Path(__file__).parent))
from test_ident_arrays import _sweep_signals  # noqa: E402
from test_ident_cli import write_log  # noqa: E402


def test_fit_lugre_aligns_the_load_cell(tmp_path, capsys):
    sig, _ = _sweep_signals(T=12.0)
    t = sig["t"]
    # the ECU filters its signals (a pure delay here); the load cell's F_r is not delayed
    late = {k: (np.interp(t - ECU_DELAY, t, v) if k in ("T_sen", "T_em", "omega_rot") else v) for k, v in sig.items()}
    log = write_log(tmp_path / "sweep.mcap", late, procedure="sine-sweep")
    start = tmp_path / "start.toml"
    start.write_text("[lugre]\nsigma0 = 2.0\nsigma1_0 = 0.02\nomega_sigma1 = 2.0\n")
    code = main(["fit", "lugre", str(log), "--params", str(start), "--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    doc = json.loads(cap.out)
    # truth: sigma0 = 4.5 Nm/rad; without the alignment the fit lands 4 % low with 4x the residual
    assert doc["params"]["sigma0"] == pytest.approx(4.5, rel=0.02)
    assert doc["rmse"] < 2e-3
