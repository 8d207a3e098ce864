"""The ECU filter delay (s) is an argument passed down (`--ecu-delay` -> read_log/prepare/compare),
never module state: calls with different delays in one process each get the result of their own
delay, and `identification.measured.ECU_DELAY` (the reference ECU's) is never changed."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_compare_arrays import P, synth

from epsrig.cli import main
from epsrig.config import config_path
from epsrig.log import LogWriter
from identification import compare as C
from identification import measured
from identification.effect_data import ECU_DELAY, align, prepare

D = 0.02  # s, far from the 2 ms default so that the two results differ clearly


@pytest.fixture(scope="module")
def sig():
    return synth(T=6.0)  # four 1.5 s constant-speed segments: enough for the two delays to differ (dD != d0)


@pytest.fixture(scope="module")
def log(sig, tmp_path_factory):
    path = tmp_path_factory.mktemp("ecu_delay") / "synth.mcap"
    names = [k for k in sig if k != "t"]
    with LogWriter(path, metadata={"procedure": "preload-id", "seed": 0}) as w:
        w.add_signals("/signals", names)
        w.write_block("/signals", sig["t"], np.column_stack([sig[k] for k in names]))
    return path


def test_prepare_uses_the_delay_of_each_call(sig):
    a = prepare(sig, P, "s", "preload-id", ecu_delay=0.0)
    b = prepare(sig, P, "s", "preload-id", ecu_delay=D)
    a2 = prepare(sig, P, "s", "preload-id", ecu_delay=0.0)
    dflt = prepare(sig, P, "s", "preload-id")
    np.testing.assert_array_equal(a.y_full, a2.y_full)
    np.testing.assert_array_equal(a.blocks, a2.blocks)
    assert not np.allclose(a.y_full, b.y_full, equal_nan=True)
    # the result for D is that of the signals shifted by D, whatever came before
    ref = prepare(align(sig, D), P, "s", "preload-id", ecu_delay=0.0)
    np.testing.assert_array_equal(b.y_full, ref.y_full)
    np.testing.assert_array_equal(dflt.y_full, prepare(sig, P, "s", "preload-id", ecu_delay=ECU_DELAY).y_full)
    # None (what the commands pass when --ecu-delay is not given) is the default too
    np.testing.assert_array_equal(dflt.y_full, prepare(sig, P, "s", "preload-id", ecu_delay=None).y_full)
    assert measured.ECU_DELAY == ECU_DELAY == 2.0e-3


def _cli(argv, capsys) -> dict:
    code = main(argv)
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return json.loads(cap.out)


@pytest.mark.parametrize("cmd", ["compare", "diagnose"])
def test_cli_ecu_delay_does_not_leak_between_calls(cmd, log, capsys):
    base = [cmd, str(log), "--params", str(config_path("eps.toml")), "--json"]
    d0 = _cli(base, capsys)                                 # default delay
    dD = _cli(base + ["--ecu-delay", str(D)], capsys)       # another delay, same process
    d0_again = _cli(base, capsys)                           # default again: unaffected by the call before
    dD_again = _cli(base + ["--ecu-delay", str(D)], capsys)
    assert d0_again == d0 and dD_again == dD
    assert dD != d0
    assert measured.ECU_DELAY == ECU_DELAY
    if cmd == "compare":
        # each CLI result is the API's for its own delay
        from epsrig.jsonable import json_values
        from estimator.params import load_params

        pl = [(str(config_path("eps.toml")), load_params(config_path("eps.toml")))]
        for doc, d in ((d0, ECU_DELAY), (dD, D)):
            api = json.loads(json.dumps(json_values(C.strip_series(C.compare([str(log)], pl, ecu_delay=d)))))
            assert {k: v for k, v in doc.items() if k != "left_out"} == api  # the CLI adds the logs it left out
