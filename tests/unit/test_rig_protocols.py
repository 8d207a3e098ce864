"""Protocol building blocks: E2E CRC/counter, DBC codecs, load-cell framing, the CiA 402 state
table, and the emulated drive's CANopen node on canopen's public API (no simulated rig)."""

from __future__ import annotations

import random
import threading

import can
import canopen
import cantools
import pytest
from canopen.profiles.p402 import State402
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion
from crccheck.crc import Crc8Autosar

from epsrig.config import config_path
from epsrig.errors import EpsrigError
from rig import cia402_states as cs
from rig import loadcell_protocol as P
from rig.backends import load_rig
from rig.can_frame import data_frame
from rig.config import config_file
from rig.e2e import CounterCheck, FrameCodec, codecs_from_dbc, crc8_autosar, e2e_check, e2e_crc, e2e_protect
from rig.sim.bus import LockstepBus
from rig.sim.drives.linear_motor import LinearMotorEmulator

DBC = config_path("eps_ecu.dbc")


def test_crc8_matches_crccheck():
    rng = random.Random(1)
    for n in (1, 7, 8, 12):
        for _ in range(50):
            data = bytes(rng.randrange(256) for _ in range(n))
            assert crc8_autosar(data) == Crc8Autosar.calc(data)
    # E2E CRC = CRC over bytes 1..7 then the DataID
    frame = bytearray(rng.randrange(256) for _ in range(8))
    assert e2e_crc(frame, 0xA1) == Crc8Autosar.calc(bytes(frame[1:]) + b"\xa1")


def test_e2e_protect_and_check():
    f = bytearray(8)
    f[2:4] = b"\x12\x34"
    e2e_protect(f, 5, 161)
    assert f[1] & 0x0F == 5 and e2e_check(f, 161)
    assert not e2e_check(f, 162)  # right layout, wrong message (DataID)
    g = bytearray(f)
    g[3] ^= 0x01
    assert not e2e_check(g, 161)
    assert not e2e_check(f[:7], 161)


def test_e2e_protect_and_check_agree_with_the_crc_on_any_frame():
    rng = random.Random(2)
    for _ in range(200):
        f = bytearray(rng.randrange(256) for _ in range(8))
        data_id, counter = rng.randrange(256), rng.randrange(16)
        e2e_protect(f, counter, data_id)
        assert f[1] & 0x0F == counter and f[0] == e2e_crc(f, data_id) and e2e_check(f, data_id)
        assert e2e_check(f, data_id ^ 1) == (f[0] == e2e_crc(f, data_id ^ 1))


def test_data_frame_is_the_message_the_constructor_makes():
    for aid, data in ((0x80, b""), (0x181, b"\x01\x02\x03"), (0x7FF, bytearray(range(8)))):
        a, b = data_frame(aid, data), can.Message(arbitration_id=aid, data=data, is_extended_id=False)
        assert type(a) is can.Message and type(a.data) is bytearray
        assert all(getattr(a, k) == getattr(b, k) for k in can.Message.__slots__ if k != "__weakref__")


def test_lockstep_bus_routes_follow_filters_bus_off_and_endpoints():
    a, b = LockstepBus("test_routes"), LockstepBus("test_routes")
    try:
        a.send(data_frame(0x100, b"\x01"))
        assert b.recv(0).data == b"\x01"
        b.set_accept({0x200})  # a route taken before the filter changed is not used again
        a.send(data_frame(0x100, b"\x02"))
        assert b.recv(0) is None
        c = LockstepBus("test_routes")
        a.send(data_frame(0x200, b"\x03"))
        a.send(data_frame(0x100, b"\x04"))
        assert b.recv(0).data == b"\x03" and [m.data for m in (c.recv(0), c.recv(0))] == [b"\x03", b"\x04"]
        c.is_bus_off = True
        a.receive_own_messages = True
        a.send(data_frame(0x200, b"\x05"))
        assert c.recv(0) is None and a.recv(0).data == b"\x05" and b.recv(0).data == b"\x05"
        c.shutdown()
    finally:
        a.shutdown()
        b.shutdown()


def test_counter_check_rejects_repeats_and_counts_gaps():
    cc = CounterCheck()
    assert cc.accept(3) and not cc.accept(3) and cc.accept(4)
    assert cc.accept(7) and cc.lost == 2 and cc.repeated == 1
    assert cc.accept(0)  # wrap 7 -> 0 skips 8 values
    assert cc.lost == 2 + 8


def test_dbc_is_cantools_readable_and_codec_matches_cantools():
    db = cantools.database.load_file(str(DBC))
    names = {m.name for m in db.messages}
    assert {"EPS_Sensors1", "EPS_Sensors2", "EPS_OverrideCmd", "EPS_Status"} <= names
    codecs = codecs_from_dbc(DBC)
    rng = random.Random(2)
    for m in db.messages:
        c = codecs[m.name]
        for _ in range(30):
            vals = {}
            for s in m.signals:
                lo, hi = s.minimum, s.maximum
                if s.scale == 1 and s.offset == 0:
                    vals[s.name] = rng.randint(int(lo), int(hi))
                else:
                    raw = rng.randint(int(round((lo - s.offset) / s.scale)), int(round((hi - s.offset) / s.scale)))
                    vals[s.name] = raw * s.scale + s.offset
            fast = c.encode_dict(vals)
            ref = m.encode(vals, scaling=True, strict=False)
            assert bytes(fast) == ref, m.name
            dec = c.decode_dict(fast)
            ref_dec = m.decode(ref, decode_choices=False)
            for k, v in ref_dec.items():
                assert dec[k] == pytest.approx(v, abs=1e-9), (m.name, k)


def _random_message(rng: random.Random) -> Message:
    """An 8-byte frame cut into random little-endian integer signals: whole bytes and words, bit
    fields within a byte and across bytes (some across a whole signal's bytes once their field
    widens to 2, 4 or 8 bytes), signed or not, scaled (also negatively) with and without offset."""
    sigs, bit = [], 0
    while True:
        bit += rng.choice((0, 0, 0, 1, 3))
        if rng.random() < 0.4:
            bit = (bit + 7) // 8 * 8
            length = rng.choice((8, 16, 32))
        else:
            length = rng.choice((1, 2, 3, 4, 5, 7, 9, 12, 13, 20, 24))
        if bit + length > 64:
            break
        scale, offset = (1, 0) if rng.random() < 0.5 else (rng.choice((0.001, 0.02, 0.5, -0.25, 3.0)),
                                                           rng.choice((0.0, -40.0, 2.5)))
        sigs.append(Signal(f"s{len(sigs)}", bit, length, is_signed=rng.random() < 0.5,
                           conversion=BaseConversion.factory(scale=scale, offset=offset)))
        bit += length
    return Message(0x100, "Random", 8, sigs)


def test_codec_matches_cantools_on_any_little_endian_layout():
    rng = random.Random(7)
    for _ in range(150):
        m = _random_message(rng)
        c = FrameCodec(m)
        for _ in range(8):
            data = bytes(rng.randrange(256) for _ in range(8))  # reserved bits set too
            ref = m.decode(data, decode_choices=False)
            assert c.decode_dict(data) == pytest.approx(ref, abs=1e-9), [(s.name, s.start, s.length) for s in m.signals]
            raw = {s.name: rng.randint(*((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed
                                         else (0, (1 << s.length) - 1))) for s in m.signals}
            vals = {s.name: raw[s.name] * s.scale + s.offset if (s.scale, s.offset) != (1, 0) else raw[s.name]
                    for s in m.signals}
            assert bytes(c.encode_dict(vals)) == m.encode(vals, strict=False), [(s.name, s.start, s.length)
                                                                                 for s in m.signals]


def test_codec_refuses_a_layout_no_struct_field_holds():
    m = Message(0x101, "Odd", 3, [Signal("wide", 4, 16)])  # bytes 0..2 of a 3-byte frame
    with pytest.raises(EpsrigError, match=r"DBC Odd: signals wide span 3 bytes"):
        FrameCodec(m)
    with pytest.raises(EpsrigError, match=r"DBC Short.beyond: bits 8..23 lie beyond the 2-byte frame"):
        FrameCodec(Message(0x102, "Short", 2, [Signal("beyond", 8, 16)], strict=False))


def test_codec_saturates_out_of_range():
    c = codecs_from_dbc(DBC)["EPS_Sensors1"]
    d = c.decode_dict(c.encode(0, 0, 1e6, -1e6, 0.0))
    assert d["T_sen"] == pytest.approx(32.767) and d["T_em"] == pytest.approx(-16.384)


def test_loadcell_parser_resyncs_after_garbage():
    p = P.FrameParser()
    frames = [P.encode_data(i, 100.0 + i, P.ST_TARED) for i in range(5)]
    garbage = bytes([0xA5, 0x5A, 0x81, 0x07, 1, 2, 3]) + bytes(range(40)) + b"\xa5"
    stream = frames[0] + garbage + frames[1] + frames[2][:5] + b"\x00\x11" + frames[3] + frames[4]
    out = []
    for k in range(0, len(stream), 5):  # arbitrary chunking
        out += p.feed(stream[k:k + 5])
    seqs = [P.decode_data(pl)[0] for t, pl in out if t == P.DATA]
    assert seqs == [0, 1, 3, 4]  # frame 2 was cut by garbage, the rest is recovered
    assert p.garbage_bytes > 40
    seq, F, st = P.decode_data(out[-1][1])
    assert F == pytest.approx(104.0) and st == P.ST_TARED


def test_loadcell_parser_rejects_bad_crc():
    p = P.FrameParser()
    f = bytearray(P.encode_data(1, 5.0, 0))
    f[6] ^= 0xFF
    assert p.feed(bytes(f)) == [] and p.crc_errors == 1
    assert len(p.feed(P.encode_frame(P.ACK, bytes((P.TARE, P.ACK_OK))))) == 1


def test_device_state_table_is_canopens_transition_table_read_backwards():
    for (frm, to), cw in State402.TRANSITIONTABLE.items():
        if frm not in ("START", cs.NOT_READY, cs.FRA, cs.FAULT):  # left automatically / by the reset edge
            assert cs.next_state(frm, cw) == to, (frm, to)
    # a controlword carries its command in bits 0-3 and 7, whatever the mode bits say
    assert cs.next_state(cs.OE, 0x0B) == cs.QSA and cs.next_state(cs.SO, 0x0F | 0x170) == cs.OE
    assert cs.next_state(cs.RTSO, 0x02) == cs.SOD and cs.next_state(cs.SO, 0x03) == cs.SOD  # transitions 7, 10
    assert cs.next_state(cs.SOD, 0x86) is None  # shutdown bits with bit 7 (fault reset) set: no command


def test_driver_path_reaches_the_wanted_state_on_the_device_table():
    for start in (cs.SOD, cs.RTSO, cs.SO, cs.OE):
        for target in (cs.SO, cs.OE):
            s, n = start, 0
            for _ in range(5):  # the driver sends one controlword per SYNC
                nxt = cs.next_state(s, cs.controlword_towards(s, target))
                if nxt is not None:
                    s, n = nxt, n + 1
            assert s == target and n <= 3, (start, target, s, n)


def test_statusword_flags_leave_the_state_bits_alone():
    flags = (0, cs.SW_VOLTAGE_ENABLED | cs.SW_REMOTE, cs.SW_TARGET_REACHED | cs.SW_INTERNAL_LIMIT | cs.SW_SETPOINT_ACK)
    for name, bits in cs.STATE_BITS.items():
        for f in flags:
            assert cs.state_of(bits | f) == name, (name, hex(f))


def _frames(bus, cob):
    out = []
    while (m := bus.recv(0)) is not None:
        if m.arbitration_id == cob:
            out.append(bytes(m.data))
    return out


def test_canopen_heartbeat_producer_would_start_a_thread_on_a_plain_network():
    """Positive control of the next test: canopen's NMT slave starts a wall-clock periodic
    heartbeat when 0x1017 is written (the emulator must keep it off)."""
    bus = can.Bus(interface="virtual", channel="test_plain_hb")
    net = canopen.Network(bus)
    node = canopen.LocalNode(5, str(config_path("linear_motor.eds")))
    net.add_node(node)
    n0 = threading.active_count()
    node.sdo[0x1017].raw = 50
    try:
        assert threading.active_count() == n0 + 1
    finally:
        node.nmt.stop_heartbeat()
        bus.shutdown()


def test_emulated_drive_nmt_and_heartbeat_run_on_rig_time():
    cfg = load_rig("sim", []).linear_motor
    master = LockstepBus("test_drive_nmt")
    emu = LinearMotorEmulator(LockstepBus("test_drive_nmt"), "linear_motor", cfg,
                              config_file(cfg.eds, "linear_motor.eds"), 1e-3)
    hb = 0x700 + cfg.node_id
    n0 = threading.active_count()
    emu.node.sdo[0x1017].raw = 10  # canopen's NMT slave asks the network for its heartbeat here
    assert threading.active_count() == n0 and emu.hb_period == pytest.approx(0.010)
    emu.after_step(0.009, 0.0, None)
    assert _frames(master, hb) == []  # not due yet on rig time
    emu.after_step(0.010, 0.0, None)
    assert _frames(master, hb) == [b"\x7f"]  # PRE-OPERATIONAL
    master.send(can.Message(arbitration_id=0, data=[0x01, cfg.node_id], is_extended_id=False))
    emu.process_rx(0.011)
    assert emu.operational and emu.node.nmt.state == "OPERATIONAL" and emu.tpdos
    emu.after_step(0.020, 0.0, None)
    assert _frames(master, hb) == [b"\x05"]
    master.send(can.Message(arbitration_id=0, data=[0x82, 0], is_extended_id=False))  # broadcast
    emu.process_rx(0.021)
    assert _frames(master, hb) == [b"\x00"]  # boot-up
    assert not emu.operational and emu.node.nmt.state == "PRE-OPERATIONAL"
    assert emu.hb_period == 0.0  # reset communication restored 0x1017 from the EDS
