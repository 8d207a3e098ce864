"""An imported log is aligned by its own ECU filter delay, not by the reference ECU's: `epsrig import
--ecu-delay S` records it (default 0, the file's time stamps as they are), the fits, compare and
diagnose align by it, and the `--ecu-delay` of compare and diagnose still overrides it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogReader
from identification.measured import ECU_DELAY, ecu_delay_of

sys.path.insert(0, str(Path(__file__).parent))
from test_ident_arrays import _sweep_signals  # noqa: E402


def _csv(path: Path, sig: dict) -> Path:
    names = list(sig)
    np.savetxt(path, np.column_stack([sig[k] for k in names]), delimiter=",", header=",".join(names),
               comments="", fmt="%.9g")
    return path


def _import(tmp_path, capsys, csv: Path, *extra: str) -> Path:
    out = tmp_path / (csv.stem + "".join(e.strip("-.") for e in extra) + ".mcap")
    code = main(["import", str(csv), "--out", str(out), *extra])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    return out


def _fit_lugre(tmp_path, capsys, log: Path) -> dict:
    start = tmp_path / "start.toml"
    start.write_text("[lugre]\nsigma0 = 2.0\nsigma1_0 = 0.02\nomega_sigma1 = 2.0\n")
    code = main(["fit", "lugre", str(log), "--params", str(start), "--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return json.loads(cap.out)


def test_resolution_order():
    assert ecu_delay_of({}, None) == ECU_DELAY              # a log of epsrig's own rig
    assert ecu_delay_of({"ecu_delay": 0.0}, None) == 0.0    # an imported log, as logged
    assert ecu_delay_of({"ecu_delay": 0.003}, None) == 0.003
    assert ecu_delay_of({"ecu_delay": 0.003}, 0.001) == 0.001  # the command's option wins


@pytest.mark.parametrize("bad", ["2 ms", -0.001, 0.5, float("nan")])
def test_a_log_whose_delay_is_not_one_stops_naming_the_file(bad):
    from epsrig.errors import EpsrigError

    with pytest.raises(EpsrigError, match=r"^run\.mcap: metadata ecu_delay"):
        ecu_delay_of({"ecu_delay": bad}, None, "run.mcap")


def test_import_records_the_delay_and_rejects_nonsense(tmp_path, capsys):
    sig, _ = _sweep_signals(T=2.0)
    csv = _csv(tmp_path / "run.csv", sig)
    assert LogReader(_import(tmp_path, capsys, csv)).metadata["ecu_delay"] == 0.0
    assert LogReader(_import(tmp_path, capsys, csv, "--ecu-delay", "0.0025")).metadata["ecu_delay"] == 0.0025
    for bad in ("-0.001", "0.5", "nan"):
        assert main(["import", str(csv), "--out", str(tmp_path / "bad.mcap"), "--ecu-delay", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "--ecu-delay" in err
    assert not (tmp_path / "bad.mcap").exists()


def test_in_step_signals_are_not_shifted(tmp_path, capsys):
    """A DAQ that logs all signals in step: shifting its load cell by the reference ECU's 2 ms makes the
    torques lead it, and the LuGre fit absorbs the misalignment (sigma0 off, residual up). Aligned by
    the log's own 0 the truth (sigma0 = 4.5 Nm/rad) comes back as from a log without any delay."""
    sig, _ = _sweep_signals(T=12.0)
    csv = _csv(tmp_path / "sweep.csv", sig)
    own = _fit_lugre(tmp_path, capsys, _import(tmp_path, capsys, csv))
    forced = _fit_lugre(tmp_path, capsys, _import(tmp_path, capsys, csv, "--ecu-delay", str(ECU_DELAY)))
    assert own["params"]["sigma0"] == pytest.approx(4.5, rel=0.02)
    assert own["rmse"] < 2e-3
    assert forced["rmse"] > 1.5 * own["rmse"]
