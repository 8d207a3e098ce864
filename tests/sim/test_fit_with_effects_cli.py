"""`epsrig fit friction LOG --with EFFECT` for every library effect, on a log with procedure events
and on the same data without them (an imported log): exit 0, searched parameters printed with their
grid and bounds (they have no least-squares CI), a params file with the effect written."""

from __future__ import annotations

import numpy as np
import pytest

from epsrig.cli import main
from epsrig.log import LogReader, LogWriter
from estimator.effects import BUILTIN
from estimator.params import load_params


@pytest.fixture(scope="module")
def no_event_log(preload_log, tmp_path_factory):
    """The preload-id log's signals alone: no events, no procedure metadata (as `import` writes)."""
    r = LogReader(preload_log)
    names = [n for n in r.signal_names() if n in ("T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "temp")]
    sig = r.signals(names)
    path = tmp_path_factory.mktemp("noev") / "imported.mcap"
    with LogWriter(path, metadata={"procedure": ""}) as w:
        w.add_signals("/signals", names)
        w.write_block("/signals", np.asarray(sig["t"]), np.column_stack([sig[n] for n in names]))
    return path


@pytest.mark.parametrize("effect", [e.name for e in BUILTIN])
@pytest.mark.parametrize("events", [True, False], ids=["events", "no-events"])
def test_fit_friction_with_every_effect(effect, events, preload_log, no_event_log, tmp_path, capsys):
    log = preload_log if events else no_event_log
    out = tmp_path / "p.toml"
    code = main(["fit", "friction", str(log), "--with", effect, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    eff = next(e for e in BUILTIN if e.name == effect)
    for p in eff.nonlinear_params:
        line = next(ln for ln in err.splitlines() if ln.strip().startswith(f"{effect}.{p.name} "))
        assert "searched: grid" in line and "bounds" in line
    for p in eff.linear_params:
        line = next(ln for ln in err.splitlines() if ln.strip().startswith(f"{effect}.{p.name} "))
        assert "95 % CI" in line
    params = load_params(out)
    assert [e.name for e in params.effects] == [effect]
