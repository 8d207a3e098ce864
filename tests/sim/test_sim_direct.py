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


def test_compiled_sensor_quantisation_is_the_codecs():
    """The ECU's sensor values quantised in one compiled call per tick are, bit for bit, what the
    per-signal `quantiser` and `wrap_phi` give: ties, the angle's wrap, saturation included."""
    import math

    from rig.sim.direct_devices import (
        K_OMEGA_ROT,
        K_PHI_ROT,
        K_T_EM,
        K_T_SEN,
        K_TEMP,
        _quantise_sensors,
        _signals,
        quantiser,
    )
    from rig.sim.ecu_emulator import wrap_phi
    from rig.sim.sensors import N_MEAS

    rig = open_rig(load_rig("sim-direct"), seed=1)
    try:
        emu = rig.ecu.emu
        s1, s2 = _signals(emu.c_s1), _signals(emu.c_s2)
        q = [quantiser(s) for s in (s1["T_sen"], s1["T_em"], s1["omega_rot"], s2["phi_rot_wrapped"],
                                    s2["phi_rot_turns"], s2["temp"])]
        rng = np.random.default_rng(3)
        out = np.zeros(6)
        for i in range(20000):
            m = np.zeros(N_MEAS)
            m[:5] = rng.normal(size=5) * rng.choice([1e-3, 1.0, 100.0, 1e4, 1e7])  # 1e7: saturated
            if i % 3 == 0:  # at the wrap of the angle
                m[K_PHI_ROT] = 2 * math.pi * rng.integers(-50, 50) + rng.uniform(-1e-4, 1e-4)
            if i % 5 == 0:  # ties: half a quantum
                m[K_T_SEN] = (rng.integers(-1000, 1000) + 0.5) * float(s1["T_sen"].scale)
            v = m.tolist()
            w, n = wrap_phi(v[K_PHI_ROT])
            want = [q[0](v[K_T_SEN]), q[1](v[K_T_EM]), q[2](v[K_OMEGA_ROT]), 2 * math.pi * q[4](n) + q[3](w), q[5](v[K_TEMP])]
            _quantise_sensors(m, rig.ecu._q, out)
            assert [x.hex() for x in out.tolist()[:5]] == [float(x).hex() for x in want], v
    finally:
        rig.close()
