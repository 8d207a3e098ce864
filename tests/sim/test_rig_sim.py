"""The Rig plug on the simulated rig: drivers against the emulators (lockstep), faults, safe state."""

from __future__ import annotations

import copy
import math

import can
import pytest

from rig.backends import load_rig, open_rig
from rig.command import (
    LM_FORCE,
    LM_OFF,
    LM_POSITION,
    ROBOT_FREE,
    ROBOT_POSITION,
    ROBOT_VELOCITY,
    Command,
)
from rig.sim.bus import LockstepBus


def make_rig(seed=0, faults=None, sets=(), **kw):
    rig = open_rig(load_rig("sim", ["log_raw=false", *sets]), seed=seed, faults=faults, **kw)
    rig.start()
    return rig


def run(rig, cmd, n):
    rds = []
    for _ in range(n):
        rig.send(cmd)
        rig.advance()
        rds.append(copy.deepcopy(rig.read()))  # the rig fills one Reading in place
    return rds


PRELOAD = Command(True, 0.2, LM_FORCE, -600.0, ROBOT_VELOCITY, 2.0)


def test_start_read_send_advance():
    rig = make_rig()
    try:
        rd0 = rig.read()
        assert rd0.t == 0.0 and rd0.drive_state == {"linear_motor": "OPERATION ENABLED",
                                                   "steering_robot": "OPERATION ENABLED"}
        assert abs(rd0.F_r) < 15.0  # tared at start
        rds = run(rig, PRELOAD, 400)
        rd = rds[-1]
        assert rd.t == pytest.approx(0.4)
        assert rd.override_active and rd.ecu_fault_bits == 0 and not rd.estop
        assert all(rd.age[s] <= 1.5e-3 for s in ("ecu", "loadcell", "linear_motor", "steering_robot")), rd.age
        assert rd.age["ecu_status"] <= 0.0105
        assert rd.F_r == pytest.approx(600.0, abs=30.0)  # LM pushes to -x_r: F_r positive
        assert rd.F_lm_actual == pytest.approx(-600.0)
        assert rd.omega_sw == pytest.approx(2.0, abs=0.05)
        assert all(math.isfinite(getattr(rd, n)) for n in ("T_sen", "T_em", "omega_rot", "phi_rot", "temp",
                                                            "x_r", "delta_sw"))
        assert not any(r.faults for r in rds)
        # phi_rot arrives as wrapped angle + turn count and is unwrapped (several turns by now)
        true_phi = rig.backend.world.plant.truth["phi_rot"]
        assert abs(true_phi) > 2.0 * math.pi
        assert rd.phi_rot == pytest.approx(true_phi, abs=0.01 + 0.005 * abs(rd.omega_rot))
    finally:
        rig.close()


def _trace(seed, n=300, faults=None):
    rig = make_rig(seed, faults=faults, sets=["emulation.fault_duration=0.05"])
    try:
        cmds = [Command(True, 0.3 * math.sin(k * 0.02), LM_FORCE, -300.0 * math.cos(k * 0.01), ROBOT_FREE, 0.0)
                for k in range(n)]
        out = []
        for c in cmds:
            rig.send(c)
            rig.advance()
            rd = rig.read()
            out.append((rd.t, rd.T_sen, rd.T_em, rd.omega_rot, rd.phi_rot, rd.temp, rd.F_r, rd.x_r, rd.delta_sw,
                        rd.omega_sw))
        return out
    finally:
        rig.close()


def test_same_seed_identical_signals_different_seed_differs():
    a, b, c = _trace(7), _trace(7), _trace(8)
    assert a == b
    assert a != c
    # a different seed changes noise only: the rack force follows the same command
    assert abs(a[-1][6] - c[-1][6]) < 30.0
    # with faults (seeded garbage on the serial line, a drive fault) runs stay identical
    f = [("loadcell_garbage", 0.05), ("drive_fault:steering_robot", 0.2)]
    assert _trace(3, 280, f) == _trace(3, 280, f)


def test_safe_state_within_20ms():
    rig = make_rig()
    try:
        run(rig, Command(True, 1.0, LM_FORCE, -2500.0, ROBOT_VELOCITY, 4.0), 300)
        t_call = rig.read().t
        t_safe = rig.safe_state()
        rd = rig.read()
        assert rd.safe and t_safe - t_call <= 0.020
        assert not rd.override_active and rd.F_lm_actual == 0.0
        assert rd.drive_state["linear_motor"] != "OPERATION ENABLED"
        assert rd.drive_state["steering_robot"] == "QUICK STOP ACTIVE"
        run(rig, PRELOAD, 5)  # latched: later commands are ignored
        assert not rig.read().override_active and rig.stats["send_ignored"] == 5
    finally:
        rig.close()


def test_override_timeout_and_ramp():
    rig = make_rig()
    try:
        run(rig, Command(True, 1.0, LM_OFF, 0.0, ROBOT_VELOCITY, 0.0), 100)
        ecu = rig.backend.world.ecu
        assert ecu.state == 1 and ecu.T_em_demand == pytest.approx(1.0)
        rig.ecu.transmit = lambda t: None  # the PC stops sending override frames
        states, ramp = [], []
        for _ in range(40):
            rig.advance()
            states.append(ecu.state)
            ramp.append(ecu.T_ramp)
        k = states.index(2)  # ramp-out starts after 10 ms (+1 tick) without a valid frame
        assert 9 <= k <= 11
        # the override torque ramps at override_ramp (200 Nm/s = 0.2 Nm per tick) to zero, then assist
        assert ramp[k] == pytest.approx(0.8) and ramp[k + 2] == pytest.approx(0.4)
        assert states[k + 5] == 0 and states[-1] == 0
        assert rig.read().ecu_fault_bits & 0x1  # Flt_OverrideTimeout in the status frame
    finally:
        rig.close()


def test_ecu_rejects_bad_crc_repeated_counter_and_driver_survives_garbage():
    rig = make_rig()
    try:
        run(rig, Command(), 20)
        ecu_emu = rig.backend.world.ecu
        rogue = LockstepBus(rig.backend.world.buses["ecu"]._channel)
        codec = ecu_emu.c_ov
        good = codec.encode(0, 0, 1, 2.0)
        from rig.e2e import e2e_protect

        bad = bytearray(good)
        e2e_protect(bad, 9, codec.data_id)
        bad[0] ^= 1
        rig.ecu.transmit = lambda t: None
        r0 = ecu_emu.rejected
        rogue.send(can.Message(arbitration_id=codec.frame_id, data=bad, is_extended_id=False))
        rig.advance()
        assert ecu_emu.state == 0 and ecu_emu.rejected == r0 + 1
        ok = bytearray(good)
        e2e_protect(ok, ecu_emu.counter_rx.last, codec.data_id)  # repeats the last accepted counter
        rogue.send(can.Message(arbitration_id=codec.frame_id, data=ok, is_extended_id=False))
        rig.advance()
        assert ecu_emu.state == 0 and ecu_emu.rejected == r0 + 2
        # malformed / unknown frames towards the driver: counted, never raised
        for msg in (can.Message(arbitration_id=0x123, data=b"\x01"),
                    can.Message(arbitration_id=ecu_emu.c_s1.frame_id, data=b"\x00\x01"),
                    can.Message(arbitration_id=ecu_emu.c_s2.frame_id, data=bytes(8))):
            rogue.send(msg)
        run(rig, Command(), 12)
        st = rig.ecu.stats
        assert st["unknown_ids"] >= 1 and st["dlc_errors"] >= 1 and st["crc_errors"] >= 1
        assert rig.read().ecu_fault_bits & 0x6  # CRC / counter error bits reported by the ECU
        rogue.shutdown()
        # the drives bus: a short TPDO, an unknown id, an error-free garbage frame
        rogue2 = LockstepBus(rig.backend.world.buses["linear_motor"]._channel)
        for msg in (can.Message(arbitration_id=rig.lm.tpdo_cob[1], data=b"\x27"),
                    can.Message(arbitration_id=0x7E5, data=b"\xff" * 8),
                    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=b"")):
            rogue2.send(msg)
        rds = run(rig, Command(), 3)
        assert rig.lm.stats["tpdo_errors"] == 1 and rig.stats["unknown_frames"] >= 2
        assert rds[-1].drive_state["linear_motor"] == "SWITCHED ON"  # still running
        rogue2.shutdown()
    finally:
        rig.close()


def test_cia402_quick_stop_fault_emcy_and_reset():
    rig = make_rig()
    try:
        run(rig, Command(False, 0.0, LM_FORCE, -800.0, ROBOT_VELOCITY, 0.0), 50)
        lm_emu = rig.backend.world.lm
        lm_emu.node.sdo[0x6087].raw = 100000  # torque slope 100 N/ms: the ramp takes 8 ticks
        rig.lm.quick_stop(True)
        rds = run(rig, Command(False, 0.0, LM_FORCE, -800.0, ROBOT_VELOCITY, 0.0), 3)
        assert rds[0].drive_state["linear_motor"] == "QUICK STOP ACTIVE"
        assert -800.0 < rds[2].F_lm_actual < -400.0  # ramping on the torque slope
        # option 2: force ramps to zero, then SWITCH ON DISABLED
        run(rig, Command(False, 0.0, LM_FORCE, -800.0, ROBOT_VELOCITY, 0.0), 8)
        assert rig.read().drive_state["linear_motor"] == "SWITCH ON DISABLED" and lm_emu.F_cmd == 0.0
        rig.lm.quick_stop(False)
        rds = run(rig, Command(False, 0.0, LM_FORCE, -800.0, ROBOT_VELOCITY, 0.0), 5)
        assert rds[-1].drive_state["linear_motor"] == "OPERATION ENABLED"  # SOD -> RTSO -> SO -> OE
        lm_emu.inject_fault = True
        rds = run(rig, Command(False, 0.0, LM_FORCE, -800.0, ROBOT_VELOCITY, 0.0), 3)
        faults = [f for r in rds for f in r.faults]
        assert any(f.kind == "emcy" and "0x2310" in f.detail for f in faults), faults
        assert rds[-1].drive_state["linear_motor"] == "FAULT" and lm_emu.F_cmd == 0.0
        assert rig.lm.node.emcy.active and rig.lm.node.emcy.active[-1].code == 0x2310
        run(rig, Command(), 5)
        assert rig.read().drive_state["linear_motor"] == "FAULT"  # never re-enabled by itself
        lm_emu.inject_fault = False
        rig.lm.fault_reset()
        rds = run(rig, Command(False, 0.0, LM_FORCE, -100.0, ROBOT_VELOCITY, 0.0), 8)
        assert rds[-1].drive_state["linear_motor"] == "OPERATION ENABLED"
        assert not rig.lm.node.emcy.active  # EMCY error reset received
    finally:
        rig.close()


def test_cia402_pdo_mapping_modes_and_heartbeat_loss():
    rig = make_rig()
    try:
        # the mapping the driver wrote over SDO is what the drive emulator compiled
        for drv, emu in ((rig.lm, rig.backend.world.lm), (rig.robot, rig.backend.world.robot)):
            got = {p.cob_id: [e[0] for e in p.entries] for p in emu.tpdos}
            for n, entries, _ in drv.tpdo_layout:
                assert got[drv.tpdo_cob[n]] == [e[0] for e in entries]
            assert set(emu.rpdos) == set(drv.rpdo_cob.values())
        rds = run(rig, Command(True, 0.0, LM_OFF, 0.0, ROBOT_VELOCITY, 1.5), 300)
        assert sum(r.omega_sw for r in rds[-100:]) / 100 == pytest.approx(1.5, abs=0.03)
        assert rig.backend.world.robot.mode_display == 3
        rds = run(rig, Command(True, 0.0, LM_OFF, 0.0, ROBOT_POSITION, 0.0, delta_sw=0.2), 1500)
        assert rig.backend.world.robot.mode_display == 1
        assert rds[-1].delta_sw == pytest.approx(0.2, abs=0.01)
        assert rds[-1].drive_state["linear_motor"] == "SWITCHED ON"  # LM_OFF: power stage off
        # linear motor profile position (PID on its own encoder, rack friction ~130-300 N)
        rds = run(rig, Command(True, 0.0, LM_POSITION, 0.0, ROBOT_FREE, 0.0, x_lm=0.005), 800)
        assert rig.backend.world.lm.mode_display == 1 and rds[-1].x_r == pytest.approx(0.005, abs=6e-4)
        assert max(r.x_r for r in rds) < 0.0065  # no large overshoot
        rig.backend.world.robot.hb_period = 0.0  # the robot stops its heartbeat
        rds = run(rig, Command(), 70)
        faults = [f for r in rds for f in r.faults]
        assert [f.source for f in faults if f.kind == "heartbeat"] == ["steering_robot"]
        assert rds[-1].heartbeat_age["steering_robot"] > 0.05 >= rds[-1].heartbeat_age["linear_motor"]
    finally:
        rig.close()


def test_loadcell_rate_stop_and_refused_rate():
    from rig import loadcell_protocol as P

    rig = make_rig()
    try:
        lc = rig.loadcell
        lc.command(P.SET_RATE, (500).to_bytes(2, "little"), rig.wait_until)
        f0 = lc.stats["frames"]
        rds = run(rig, Command(), 100)
        assert abs(lc.stats["frames"] - f0 - 50) <= 1 and lc.stats["lost_samples"] == 0
        assert max(r.age["loadcell"] for r in rds) == pytest.approx(0.002)  # 500 Hz + one tick of link
        lc.command(P.STOP, b"", rig.wait_until)
        rds = run(rig, Command(), 20)
        assert rds[-1].age["loadcell"] > 0.015
        with pytest.raises(Exception, match="refused"):
            lc.command(P.SET_RATE, (3000).to_bytes(2, "little"), rig.wait_until)  # > 2 kHz
        lc.command(P.START, b"", rig.wait_until)
        lc.tare(rig.wait_until)
        assert rig.backend.world.lc.tared
    finally:
        rig.close()


FAULT_CASES = {
    "ecu_silent": lambda rds, rig: rds[-1].age["ecu"] > 0.05,
    "ecu_bad_crc": lambda rds, rig: rig.ecu.stats["crc_errors"] > 50 and _kinds(rds) >= {"ecu_e2e"},
    "drive_fault": lambda rds, rig: rds[-1].drive_state["linear_motor"] == "FAULT" and "emcy" in _kinds(rds),
    "loadcell_dropout": lambda rds, rig: rds[-1].age["loadcell"] > 0.05,
    "loadcell_garbage": lambda rds, rig: ("loadcell_garbage" in _kinds(rds) and rds[-1].age["loadcell"] < 0.002
                                          and rig.loadcell.stats["garbage_bytes"] > 100),
    "estop": lambda rds, rig: rds[-1].estop and set(rds[-1].drive_state.values()) == {"FAULT"},
    "bus_off": lambda rds, rig: "bus_off" in _kinds(rds) and rds[-1].age["linear_motor"] > 0.05,
    "end_stop": lambda rds, rig: (max(r.x_r for r in rds) > 0.07 and "limit_switch" in _kinds(rds)),
    "can_bus_error": lambda rds, rig: "transport" in _kinds(rds) and rds[-1].age["linear_motor"] > 0.05,
    "serial_closed": lambda rds, rig: "transport" in _kinds(rds) and rds[-1].age["loadcell"] > 0.05,
}


def _kinds(rds):
    return {f.kind for r in rds for f in r.faults}


@pytest.mark.parametrize("kind", list(FAULT_CASES))
def test_each_fault_kind_is_visible_to_the_drivers(kind):
    rig = make_rig(faults=[(kind, 0.05)], sets=["emulation.fault_duration=0.05"])
    try:
        cmd = Command(True, 0.0, LM_FORCE, 0.0, ROBOT_FREE, 0.0)
        before = run(rig, cmd, 50)
        assert not any(r.faults for r in before)
        rds = run(rig, cmd, 450 if kind == "end_stop" else 200)
        assert FAULT_CASES[kind](rds, rig), (kind, _kinds(rds), rds[-1])
    finally:
        rig.close()


def test_python_can_virtual_bus_and_threaded_startup():
    rig = make_rig(sim_bus="python-can")
    try:
        rds = run(rig, PRELOAD, 200)
        assert rds[-1].F_r == pytest.approx(600.0, abs=40.0) and not any(r.faults for r in rds)
    finally:
        rig.close()


def test_lab_path_against_free_running_devices():
    """kind = 'lab': the drivers against devices that run on their own (a thread with a monotonic
    clock, python-can virtual buses, the pty): no lockstep, no barrier, threaded start-up."""
    import sys
    import threading

    from rig.clock import MonotonicClock
    from rig.sim.world import World

    # devices and rig share one interpreter here (on hardware they do not): switch threads often
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    # generous device/heartbeat timeouts: this box is shared, the test checks the path, not timing
    sim_cfg = load_rig("sim", ["log_raw=false", "linear_motor.sync_watchdog=300ms",
                               "steering_robot.sync_watchdog=300ms", "watchdogs.heartbeat=1s",
                               "ecu.override_timeout=300ms"])
    clock = MonotonicClock(1000.0, spin=0.0, keep_lateness=False)
    chans = {"ecu": "lab_test_ecu", "drives": "lab_test_drives"}
    world = World(sim_cfg, 0, [], chans, clock,
                  bus_factory=lambda ch: can.Bus(interface="virtual", channel=ch))
    world.t_run0 = 0.0
    stop = threading.Event()

    def devices():
        while not stop.is_set():
            world.step(clock.now())
            clock.tick()

    th = threading.Thread(target=devices, daemon=True)
    th.start()
    data = sim_cfg.model_dump()
    data.update(kind="lab")
    del data["sim"], data["transport"]
    data["buses"] = {"ecu": {"interface": "virtual", "channel": chans["ecu"]},
                     "drives": {"interface": "virtual", "channel": chans["drives"]}}
    data["loadcell"]["port"] = world.loadcell_port
    from rig.config import RigConfig

    rig = open_rig(RigConfig.model_validate(data))
    try:
        rig.start()
        assert rig.read().drive_state["linear_motor"] == "OPERATION ENABLED"
        rds = run(rig, PRELOAD, 300)
        rd = rds[-1]
        assert rd.F_r == pytest.approx(600.0, abs=40.0) and rd.override_active
        assert rd.t == pytest.approx(0.3)
        assert not [f for r in rds for f in r.faults]
    finally:
        rig.close()
        stop.set()
        th.join(2.0)
        world.close()
        sys.setswitchinterval(old_switch)


def _fingerprint(path):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "log_fingerprint", Path(__file__).resolve().parents[2] / "scripts" / "log_fingerprint.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.fingerprint(path)


def test_loadcell_links_log_the_same_bytes(tmp_path):
    """The lockstep load cell on pyserial's URL mechanism (in memory) and on a pty: one seeded sweep
    with garbage on the line (the run ends on its fault) gives byte-identical logs on every channel."""
    from procedures.session import run_procedure

    prints = {}
    for link in ("url", "pty"):
        res = run_procedure("sine-sweep", sets=["T_sweep=1.5", "t_pre=0.3", "t_post=0.3", "t_fade=0.2", "seed=3"],
                            path=tmp_path / f"{link}.mcap", live=False, progress=False, loadcell_link=link,
                            faults=[("loadcell_garbage", 0.5)])
        prints[link] = _fingerprint(res.path)
    assert "/serial/loadcell" in prints["url"] and prints["url"]["/serial/loadcell"][0] > 500
    assert prints["url"] == prints["pty"]


def test_loadcell_url_port_opens_and_refuses_unknown():
    rig = open_rig(load_rig("sim", ["log_raw=false"]))
    try:
        assert rig.loadcell.port_path.startswith("epsrigsim://loadcell/")
        rig.start()
        rd = run(rig, PRELOAD, 50)[-1]
        assert rd.F_r == pytest.approx(600.0, abs=60.0) and rig.loadcell.stats["crc_errors"] == 0
    finally:
        rig.close()
    from epsrig.errors import EpsrigError
    from rig.loadcell import LoadcellClient

    lc = LoadcellClient(load_rig("sim").loadcell, "epsrigsim://loadcell/nowhere", None, [])
    with pytest.raises(EpsrigError, match="nowhere.*no simulated device"):
        lc.open()
