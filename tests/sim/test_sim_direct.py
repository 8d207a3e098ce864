"""The signal-level simulated rig (``--rig sim-direct``): the protocol rig's decoded signals without
frames or bytes, a log without raw channels, wire-level faults refused, device faults still there."""

from __future__ import annotations

import numpy as np
import pytest

from epsrig.errors import EpsrigError
from epsrig.log import LogReader
from procedures.engine import RunStatus
from procedures.session import run_procedure
from rig.backends import load_rig, open_rig
from rig.config import config_file
from rig.e2e import codecs_from_dbc

SWEEP = ["T_sweep=2.5", "t_pre=0.3", "t_post=0.3", "t_fade=0.2", "seed=5"]


def _quanta(cfg) -> dict[str, float]:
    """One step of each /signals value as the protocols carry it (DBC scale, drive increment, 1 mN)."""
    codecs = codecs_from_dbc(config_file(cfg.ecu.dbc, "ecu.dbc"))
    scale = {s.name: float(s.scale) for c in codecs.values() for s in c.message.signals}
    return {"T_sen": scale["T_sen"], "T_em": scale["T_em"], "omega_rot": scale["omega_rot"],
            "phi_rot": scale["phi_rot_wrapped"], "temp": scale["temp"], "F_r": 1e-3 * cfg.loadcell.scale,
            "x_r": cfg.linear_motor.position_unit, "delta_sw": cfg.steering_robot.position_unit,
            "omega_sw": 10.0 * cfg.steering_robot.velocity_unit, "t": 1e-9}


@pytest.fixture(scope="module")
def both_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("direct")
    out = {}
    for rig in ("sim", "sim-direct"):
        res = run_procedure("sine-sweep", sets=SWEEP, rig=rig, path=d / f"{rig}.mcap", live=False, progress=False)
        assert res.completed, res.reason
        out[rig] = LogReader(res.path)
    return out


def test_same_seed_same_decoded_signals(both_logs):
    """Every /signals sample of a seeded sweep agrees with the protocol rig's within one quantum of the
    codec that carries it (in practice they are equal: the rounding is the protocols' own)."""
    q = _quanta(load_rig("sim"))
    a = both_logs["sim"].signals(topic="/signals")
    b = both_logs["sim-direct"].signals(topic="/signals")
    assert set(a) == set(b) == set(q)
    for name in q:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.shape == y.shape and x.size > 2500, name
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        ok = np.isfinite(x)
        assert np.max(np.abs(x[ok] - y[ok])) <= q[name], name
    assert np.ptp(a["F_r"]) > 1000.0  # the sweep really moved the rack


def test_log_has_no_raw_channels_and_says_so(both_logs):
    direct, proto = both_logs["sim-direct"], both_logs["sim"]
    topics = {c["topic"] for c in direct.channels()}
    assert not any(t.startswith(("/can", "/serial")) for t in topics), topics
    assert {"/can/ecu", "/can/drives", "/serial/loadcell"} <= {c["topic"] for c in proto.channels()}
    md = direct.metadata
    assert md["rig_transport"] == "direct" and md["raw_channels"] is False
    assert proto.metadata["rig_transport"] == "protocol" and proto.metadata["raw_channels"] is True
    assert direct.metadata["rig_config"]["transport"] == "direct"


@pytest.mark.parametrize("kind", ["ecu_bad_crc", "loadcell_garbage", "bus_off"])
def test_wire_level_faults_refused_in_one_line(kind):
    with pytest.raises(EpsrigError, match=f"--fault {kind}: .*signal-level") as e:
        open_rig(load_rig("sim-direct"), faults=[(kind, 1.0)])
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("kind", ["estop", "loadcell_dropout", "ecu_silent", "drive_fault:steering_robot",
                                  "end_stop"])
def test_device_faults_as_on_the_protocol_rig(tmp_path, kind):
    """A device fault stops the run with the protocol rig's reason, fault time and safe-state time."""
    got = {}
    for rig in ("sim", "sim-direct"):
        res = run_procedure("sine-sweep", sets=SWEEP, rig=rig, path=tmp_path / f"{rig}.mcap", live=False,
                            progress=False, faults=[(kind, 0.8)])
        assert res.status is RunStatus.FAULT, res.reason
        got[rig] = (res.reason, res.t_fault, res.t_safe)
    assert got["sim-direct"] == got["sim"]
    kinds = [e["kind"] for e in LogReader(tmp_path / "sim-direct.mcap").events]
    assert "fault" in kinds and "safe_state" in kinds


def test_transport_key_and_sim_direct_config_agree():
    a, b = load_rig("sim-direct"), load_rig("sim", ['transport="direct"'])
    assert a.transport == b.transport == "direct"
    assert a.model_dump(exclude={"name"}) == b.model_dump(exclude={"name"})


def test_check_refuses_the_signal_level_rig():
    from procedures.check import check_rig

    with pytest.raises(EpsrigError, match="signal-level rig .* no buses or serial port .* --rig sim"):
        check_rig(load_rig("sim-direct"))
