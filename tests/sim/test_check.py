"""`epsrig check` against the simulated rig: healthy devices, every injectable fault, a dead node,
the identity / PDO comparison against the EDS, and the lab rig without its hardware."""

from __future__ import annotations

import json
import math
import shutil
import struct

import can
import pytest

from epsrig.cli import main
from procedures.check import Check, opened_rig
from procedures.session import load_rig
from rig.check_canopen import DriveProbe
from rig.cia402_states import SOD
from rig.config import config_file
from rig.sim.drives.node import CanopenNodeEmulator
from rig.sim.faults import KINDS

DUR = 0.2  # s of rig time: 200 sensor frames, 20 heartbeats per drive


def _check(faults=(), sets=()):
    """(report, world after the check, frames the check sent)."""
    cfg = load_rig("sim", ["log_raw=false", *sets])
    with opened_rig(cfg, faults=list(faults)) as rig:
        chk = Check(rig, cfg, DUR)
        return chk.run(), {"world": rig.backend.world, "sent": list(chk.sent)}


def test_healthy_sim_rig_and_nothing_commanded():
    rep, seen = _check()
    assert rep.ok, rep.problems
    dev = rep.devices
    assert all(dev[d]["answers"] for d in ("ecu", "linear_motor", "steering_robot", "loadcell"))
    for name in ("EPS_Sensors1", "EPS_Sensors2", "EPS_Status"):
        m = dev["ecu"]["messages"][name]
        # counted over a whole number of ticks of a lockstep world: exact to one frame
        assert abs(m["frames"] - dev["ecu"]["window"] * m["nominal_rate"]) <= 1.0, m
        assert m["crc_errors"] == 0 and m["counter_repeated"] == 0 and m["counter_lost"] == 0
    assert dev["ecu"]["override_state"] == "assist" and dev["ecu"]["fault_flags"] == []
    for d in ("linear_motor", "steering_robot"):
        hb = dev[d]["heartbeat"]
        assert hb["period"] == pytest.approx(0.010, abs=1e-6) and hb["count"] >= DUR / 0.010 - 1
        assert dev[d]["nmt_state"] == "PRE-OPERATIONAL"
        assert dev[d]["cia402_state"] == "SWITCH ON DISABLED"
        assert all(v["device"] == v["eds"] for k, v in dev[d]["identity"].items() if k != "serial")
    assert dev["steering_robot"]["pdo"]["TPDO1"]["entries"][2]["index"] == "0x2100"
    lc = dev["loadcell"]
    assert abs(lc["frames"] - lc["window"] * 1000.0) <= 1.0 and lc["crc_errors"] == 0 and lc["garbage_bytes"] == 0
    # the noise of the simulated amplifier (sim.sensors.noise_F_r = 2 N) at rest
    assert 1.0 < lc["F_r_std"] < 3.0
    # nothing commanded: the check sent SDO requests only (no NMT, SYNC, RPDO, override frame) and
    # wrote no object but the heartbeat producer time
    sent = seen["sent"]
    assert {bus for bus, _ in sent} == {"drives"}
    for _, msg in sent:
        nid = msg.arbitration_id - 0x600
        assert nid in (2, 3), hex(msg.arbitration_id)
        cmd, index = msg.data[0], struct.unpack_from("<H", msg.data, 1)[0]
        assert cmd == 0x40 or (cmd == 0x2B and index == 0x1017), msg
    w = seen["world"]
    for emu in (w.lm, w.robot):
        assert emu.state == SOD and not emu.operational and emu.hb_period == 0.0  # restored
    assert w.ecu.state == 0 and w.ecu.t_valid == -math.inf  # assist law, never an override frame
    assert not w.lc.streaming and not w.lc.tared  # stream off again, no tare


@pytest.mark.parametrize("fault", [*KINDS, "drive_fault:steering_robot", "bus_off:ecu"])
def test_each_fault_names_device_and_problem(fault):
    expect = {  # device prefix of every problem line, and a word of the problem
        "ecu_silent": ({"ecu"}, "no frame"),
        "ecu_bad_crc": ({"ecu"}, "bad E2E CRC"),
        "drive_fault": ({"linear_motor"}, "EMCY 0x2310"),
        "drive_fault:steering_robot": ({"steering_robot"}, "EMCY 0x2310"),
        "loadcell_dropout": ({"loadcell"}, "no answer"),
        "loadcell_garbage": ({"loadcell"}, "checksum errors"),
        "estop": ({"linear_motor", "steering_robot"}, "e-stop chain open"),
        "bus_off": ({"bus drives", "linear_motor", "steering_robot"}, "bus-off"),
        "bus_off:ecu": ({"bus ecu", "ecu"}, "bus-off"),
        "end_stop": (set(), ""),
        "can_bus_error": ({"bus drives", "linear_motor", "steering_robot"}, "cannot receive: CanOperationError"),
        "serial_closed": ({"loadcell"}, "of the load cell failed on read"),
    }
    devices, word = expect[fault]
    rep, seen = _check([f"{fault}@0"])
    prefixes = {p.split(":")[0] for p in rep.problems}
    assert prefixes == devices, rep.problems
    assert all("\n" not in p for p in rep.problems)
    if word:
        assert any(word in p for p in rep.problems), rep.problems
        for d in devices & {"linear_motor", "steering_robot"}:
            assert any(p.startswith(d) for p in rep.problems)
    if fault == "end_stop":  # the runaway acts only through an enabled power stage: the rack stays put
        assert abs(seen["world"].plant.truth["x_r"]) < 1e-4


def test_node_that_does_not_answer(monkeypatch):
    real = CanopenNodeEmulator.process_rx

    def dead(self, t):  # node 3 powered but mute: frames reach it and go nowhere
        if self.node_id == 3:
            while self.bus.recv(0) is not None:
                pass
            return
        real(self, t)

    monkeypatch.setattr(CanopenNodeEmulator, "process_rx", dead)
    rep, _ = _check()
    assert rep.devices["linear_motor"]["answers"] and not rep.devices["steering_robot"]["answers"]
    assert rep.problems == ["steering_robot: node 3 on bus 'drives' does not answer "
                            "(no answer to SDO read 0x1000:0 within 500 ms)"]


class _FakeNode:
    """SDO server from an object table: answers expedited uploads of a DriveProbe at once."""

    def __init__(self, values: dict):
        self.values = values
        self.probe: DriveProbe | None = None

    def send(self, msg: can.Message) -> bool:
        cmd, index, sub = struct.unpack_from("<BHB", msg.data)
        if cmd == 0x40 and (index, sub) in self.values:
            data = struct.pack("<BHBI", 0x43, index, sub, self.values[(index, sub)])
        elif cmd == 0x40:
            data = struct.pack("<BHBI", 0x80, index, sub, 0x06020000)
        else:
            data = struct.pack("<BHB4x", 0x60, index, sub)
        self.probe.on_frame(can.Message(arbitration_id=0x580 + self.probe.nid, data=data), 0.0)
        return True


def _probe_against(tmp_path, edit):
    eds = tmp_path / "drive.eds"
    eds.write_text(edit(config_file("linear_motor.eds", "eds").read_text()))
    cfg = load_rig("sim").linear_motor
    values = {(0x1000, 0): 0x00020192, (0x1018, 1): 0xE95, (0x1018, 2): 1026, (0x1018, 3): 65536,
              (0x1018, 4): 7, (0x6041, 0): 0x0240, (0x60FD, 0): 0, (0x603F, 0): 0, (0x6502, 0): 0x205,
              (0x1017, 0): 10}
    for idx in (0x6040, 0x6060, 0x6071, 0x607A, 0x6081, 0x6064, 0x6077, 0x606C):
        values[(idx, 0)] = 0
    node = _FakeNode(values)
    probe = DriveProbe("linear_motor", "linear_motor", cfg, eds, node.send)
    node.probe = probe

    def wait(pred, timeout, what):
        if not pred():
            raise RuntimeError(what)

    probe.probe(wait, lambda: 0.0)
    return probe


def test_identity_and_pdo_objects_against_the_eds(tmp_path):
    ok = _probe_against(tmp_path, lambda s: s)
    assert ok.problems == [] and ok.doc["identity"]["serial"]["device"] == 7
    other = _probe_against(tmp_path, lambda s: s.replace("ProductNumber=0x402", "ProductNumber=0x406")
                           .replace("[6077]", "[6078]"))
    assert any("0x1018:2 (product_code) is 0x402" in p and "0x406" in p for p in other.problems), other.problems
    assert any("TPDO1 object 0x6077:0 is not in the EDS" in p for p in other.problems), other.problems


def test_cli_json_and_exit_codes(capsys):
    assert main(["check", "--json", "--duration", "0.1"]) == 0
    doc = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert doc["ok"] and set(doc["devices"]) == {"ecu", "linear_motor", "steering_robot", "loadcell"}
    assert main(["check", "--json", "--duration", "0.1", "--fault", "loadcell_dropout@0"]) == 1
    cap = capsys.readouterr()
    doc = json.loads(cap.out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert doc["devices"]["loadcell"]["rate"] is None  # unknown is null, never NaN
    assert cap.err.splitlines() == [f"problem: {p}" for p in doc["problems"]] and len(doc["problems"]) == 1


def test_lab_rig_without_hardware_names_each_bus(capsys):
    if shutil.which("ip") and __import__("os").path.exists("/sys/class/net/can0"):
        pytest.skip("a can0 interface exists here")
    assert main(["check", "--rig", "lab"]) == 1
    err = capsys.readouterr().err
    problems = [ln for ln in err.splitlines() if ln.startswith("problem: ")]
    assert any("[buses.drives]" in p and "'pcan'" in p for p in problems), err
    assert any("[buses.ecu]" in p for p in problems), err
    assert "uptime" not in err and "Traceback" not in err


def test_missing_config_file_is_one_line():
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, "-c", "import sys; from epsrig.cli import main; sys.exit(main())",
                        "check", "--set", "ecu.dbc=nope.dbc"], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(repo)), cwd=repo)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "ecu.dbc" in p.stderr, p.stderr
