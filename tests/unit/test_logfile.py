"""The MCAP run log (epsrig.log): round trips, standard-reader validity, crash safety."""

from __future__ import annotations

import json
import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from epsrig.errors import EpsrigError
from epsrig.log import LogReader, LogWriter

NAMES = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r"]


def _values(t: float) -> tuple[float, ...]:
    return (np.sin(t), 0.5 * t, -t, t * t, 1000.0 + t)


def _write_sample_log(path, n=1500, compression="zstd"):
    with LogWriter(path, metadata={"procedure": "preload_id", "procedure_params": {"F": 500.0},
                                   "seed": 7}, compression=compression) as w:
        w.add_signals("/signals", NAMES)
        w.add_signals("/estimator", ["F_r_hat", "T_f_hat"])
        for i in range(n):
            t = i * 1e-3
            w.write("/signals", t, _values(t))
            if i % 2 == 0:
                w.write("/estimator", t, (2.0 * t, 0.1))
            w.write_can("ecu", t, 0x18FF0010 if i % 3 else 0x123, bool(i % 3), bytes([i % 256, 1, 2]),
                        is_rx=i % 2 == 0)
            if i % 10 == 0:
                w.write_serial("loadcell", t, b"F=%d\r\n" % i)
            if i % 500 == 0:
                w.write_event(t, "step", f"step{i}", phase="measure", omega_rot_target=1.5, rep=i)
        w.write_event((n - 1) * 1e-3, "fault", "ecu_silent", stream="ecu")
    return path


def test_round_trip_all_record_kinds(tmp_path):
    p = _write_sample_log(tmp_path / "a.mcap")
    r = LogReader(p)
    assert not r.truncated and r.notes == []
    assert r.exit_reason == "completed"
    md = r.metadata
    assert md["procedure"] == "preload_id" and md["procedure_params"] == {"F": 500.0} and md["seed"] == 7
    assert md["epsrig_version"] and md["started_utc"].endswith("Z")
    assert r.signal_names() == NAMES + ["F_r_hat", "T_f_hat"]
    s = r.signals(NAMES)
    t = np.arange(1500) * 1e-3
    assert np.array_equal(s["t"], t)
    for j, name in enumerate(NAMES):
        assert s[name].dtype == np.float64
        assert np.array_equal(s[name], np.array([_values(x)[j] for x in t]))
    sub = r.signals(["F_r", "T_sen"])  # a sparse subset takes the field-by-field path
    assert list(sub) == ["t", "F_r", "T_sen"] and np.array_equal(sub["F_r"], s["F_r"])
    ev = r.events
    assert [e["kind"] for e in ev] == ["step", "step", "step", "fault"]
    assert ev[1] == {"t": 0.5, "kind": "step", "detail": "step500",
                     "params": {"phase": "measure", "omega_rot_target": 1.5, "rep": 500}}
    can = r.can_frames()
    assert len(can) == 1500
    assert can["id"][0] == 0x123 and not can["is_extended"][0] and can["is_rx"][0]
    assert can["id"][1] == 0x18FF0010 and can["is_extended"][1] and not can["is_rx"][1]
    assert can["dlc"][5] == 3 and list(can["data"][5][:4]) == [5, 1, 2, 0]
    assert len(r.can_frames(bus="ecu")) == 1500 and len(r.can_frames(bus="other")) == 0
    ser = r.serial_chunks()
    assert len(ser) == 150 and ser[3] == (pytest.approx(0.03), "loadcell", b"F=30\r\n")
    ch = {c["topic"]: c for c in r.channels()}
    assert ch["/signals"]["count"] == 1500 and ch["/signals"]["rate"] == pytest.approx(1000.0)
    assert ch["/estimator"]["count"] == 750 and ch["/estimator"]["rate"] == pytest.approx(500.0, rel=1e-3)
    assert ch["/can/ecu"]["count"] == 1500 and ch["/events"]["count"] == 4
    assert ch["/signals"]["units"]["F_r"] == "N"
    assert r.duration == pytest.approx(1.499)


def test_mcap_library_reads_the_file_and_decodes_messages(tmp_path):
    p = _write_sample_log(tmp_path / "b.mcap")
    with open(p, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats.message_count == 1500 + 750 + 1500 + 150 + 4
        assert {c.topic for c in summary.channels.values()} == {
            "/signals", "/estimator", "/can/ecu", "/serial/loadcell", "/events"}
        for ci in summary.chunk_indexes:
            assert len(ci.message_index_offsets) == 1  # one channel per chunk
        topics: dict[str, list] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            topics.setdefault(channel.topic, []).append((schema, channel, msg))
        assert {k: len(v) for k, v in topics.items()} == {
            "/signals": 1500, "/estimator": 750, "/can/ecu": 1500, "/serial/loadcell": 150, "/events": 4}
        schema, channel, msg = topics["/signals"][100]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.data.decode() == "float64 t\n" + "".join(f"float64 {n.lower()}\n" for n in NAMES)
        assert json.loads(channel.metadata["signals"]) == NAMES
        for sch in summary.schemas.values():  # field names Foxglove's ros2msg parser accepts
            if sch.encoding == "ros2msg":
                for line in sch.data.decode().splitlines():
                    assert re.fullmatch(r"(float64|uint32|bool|uint8|uint8\[\d*\]) [a-z](?:_?[a-z0-9]+)*", line)
        assert msg.data[:4] == b"\x00\x01\x00\x00"
        vals = struct.unpack("<6d", msg.data[4:])
        assert vals == (0.1, *_values(0.1)) and msg.log_time == 100_000_000
        schema, channel, msg = topics["/events"][0]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(msg.data)["kind"] == "step"
        json.loads(schema.data)
        schema, channel, msg = topics["/can/ecu"][1]
        t, cid, ext, rx, dlc = struct.unpack_from("<dI??B", msg.data, 4)
        assert (t, cid, ext, rx, dlc) == (0.001, 0x18FF0010, True, False, 3) and len(msg.data) == 4 + 79
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["run"]["seed"]) == 7
        assert json.loads(meta["run_end"]["exit_reason"]) == "completed"
    with open(p, "rb") as f:  # record by record with CRC checks, no seeking
        kinds = [type(rec).__name__ for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records]
    assert kinds[0] == "Header" and kinds[-1] == "Footer" and "DataEnd" in kinds


def test_standard_ros2_cdr_decoder_decodes_every_channel(tmp_path):
    """The schemas and payloads are what ROS 2 tools (Foxglove) expect: mcap_ros2's decoder, which
    also enforces the ROS 2 field-name rules, decodes every CDR message to the logged values."""
    DecoderFactory = pytest.importorskip("mcap_ros2.decoder").DecoderFactory
    p = _write_sample_log(tmp_path / "ros.mcap", n=600)
    got: dict[str, list] = {}
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, ch, _m, dec in reader.iter_decoded_messages(
                topics=["/signals", "/estimator", "/can/ecu", "/serial/loadcell"], log_time_order=False):
            got.setdefault(ch.topic, []).append(dec)
    assert len(got["/signals"]) == 600 and len(got["/estimator"]) == 300
    m = got["/signals"][123]
    assert (m.t, m.t_sen, m.t_em, m.omega_rot, m.phi_rot, m.f_r) == (0.123, *_values(0.123))
    c = got["/can/ecu"][4]
    assert (c.t, c.id, c.is_extended, c.is_rx, c.dlc, bytes(c.data[:3])) == (0.004, 0x18FF0010, True, True, 3,
                                                                            bytes([4, 1, 2]))
    assert bytes(got["/serial/loadcell"][2].data) == b"F=20\r\n"


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_write_block_equals_write(tmp_path, compression):
    t = np.arange(2000) * 1e-3 + 0.25
    vals = np.column_stack([np.sin(t), np.cos(t), t, -t, np.full_like(t, np.nan)])
    with LogWriter(tmp_path / "blk.mcap", compression=compression, chunk_size=10_000) as w:
        w.add_signals("/signals", NAMES)
        w.write_block("/signals", t[:700], vals[:700])
        w.write_block("/signals", t[700:1400], vals[700:1400].T)  # (k, n) accepted
        w.write_block("/signals", t[1400:], {n: vals[1400:, j] for j, n in enumerate(NAMES)})
    r = LogReader(tmp_path / "blk.mcap")
    s = r.signals()
    assert np.array_equal(s["t"], t)
    for j, n in enumerate(NAMES):
        assert np.array_equal(s[n], vals[:, j], equal_nan=True)
    with open(tmp_path / "blk.mcap", "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    assert n == 2000
    w2 = LogWriter(tmp_path / "y.mcap")
    w2.add_signals("/signals", NAMES)
    with pytest.raises(EpsrigError, match="shape"):
        w2.write_block("/signals", t[:10], vals[:9])
    with pytest.raises(EpsrigError, match="no values for 'F_r'"):
        w2.write_block("/signals", t[:10], {n: t[:10] for n in NAMES[:-1]})
    w2.close()


def test_signals_on_two_channels_are_resampled_onto_the_first(tmp_path):
    with LogWriter(tmp_path / "r.mcap") as w:
        w.add_signals("/signals", ["T_sen"])
        w.add_signals("/estimator", ["F_r_hat"])
        t = np.arange(100) * 1e-3
        w.write_block("/signals", t, t[:, None] * 2)
        w.write_block("/estimator", t[::4], (t[::4] * 10)[:, None])
    r = LogReader(tmp_path / "r.mcap")
    s = r.signals(["T_sen", "F_r_hat"])
    assert np.array_equal(s["t"], t) and np.array_equal(s["T_sen"], 2 * t)
    assert np.allclose(s["F_r_hat"][:97], 10 * t[:97])  # linear interpolation is exact for a ramp
    s2 = r.signals(["F_r_hat", "T_sen"])
    assert np.array_equal(s2["t"], t[::4]) and np.allclose(s2["T_sen"], 2 * t[::4])


def test_missing_signal_not_mcap_empty_and_missing_file(tmp_path):
    p = _write_sample_log(tmp_path / "c.mcap", n=50)
    with pytest.raises(EpsrigError, match=r"c\.mcap: no signal 'x_r'"):
        LogReader(p).signals(["T_sen", "x_r"])
    bad = tmp_path / "notes.mcap"
    bad.write_text("t,T_sen\n0,1\n")
    with pytest.raises(EpsrigError, match=r"notes\.mcap: not an MCAP log \(bad magic\)"):
        LogReader(bad)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(EpsrigError, match=r"empty\.mcap: not an MCAP log \(empty file\)"):
        LogReader(empty)
    with pytest.raises(EpsrigError, match="no such log file"):
        LogReader(tmp_path / "nope.mcap")


def test_truncated_at_any_byte_reads_a_prefix(tmp_path):
    p = tmp_path / "full.mcap"
    with LogWriter(p, chunk_size=4000) as w:  # many small chunks
        w.add_signals("/signals", NAMES)
        for i in range(1200):
            w.write("/signals", i * 1e-3, _values(i * 1e-3))
            if i % 300 == 0:
                w.write_event(i * 1e-3, "step", "s")
    data = p.read_bytes()
    full = LogReader(p).signals(NAMES)
    rng = np.random.default_rng(1)
    cuts = sorted(set(rng.integers(9, len(data) - 1, 25).tolist()) | {9, 40, len(data) - 30, len(data) - 1})
    last_n = 0
    for cut in cuts:
        q = tmp_path / "cut.mcap"
        q.write_bytes(data[:cut])
        r = LogReader(q)
        assert r.truncated and r.notes and ("truncated" in r.notes[0] or "summary" in r.notes[0])
        if "T_sen" in r.signal_names():
            if next(c["count"] for c in r.channels() if c["topic"] == "/signals") < 2:
                # nothing to compute from: the error says so, naming the file and where it ends
                with pytest.raises(EpsrigError, match=rf"^{re.escape(str(q))}: [01] sample\(s\) on "
                                   r"/signals, the log is truncated at byte \d+ of \d+"):
                    r.signals(NAMES)
                r.close()
                continue
            s = r.signals(NAMES)
            n = len(s["t"])
            assert n >= last_n
            last_n = n
            for k in ["t", *NAMES]:
                assert np.array_equal(s[k], full[k][:n])
        r.close()
    assert last_n == 1200  # a cut inside the summary loses no data


def test_flushed_every_half_second_while_open(tmp_path):
    """While the writer is still open, the file on disk already holds all but the last <= 0.5 s."""
    p = tmp_path / "open.mcap"
    w = LogWriter(p)
    w.add_signals("/signals", NAMES)
    for i in range(3217):
        w.write("/signals", i * 1e-3, _values(i * 1e-3))
        w.write_can("ecu", i * 1e-3, 0x10, False, b"\x01")
    r = LogReader(p)
    assert r.truncated
    s = r.signals(["T_sen"])
    assert s["t"][-1] >= 3.216 - 0.5 - 1e-9
    assert np.array_equal(s["t"], np.arange(len(s["t"])) * 1e-3)
    assert len(r.can_frames()) >= len(s["t"]) - 1
    w.close()
    assert len(LogReader(p).signals(["T_sen"])["t"]) == 3217


_CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from epsrig.log import LogWriter
    names = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw", "temp",
             "F_r_hat"]
    w = LogWriter(sys.argv[1], metadata={"procedure": "crash_test"})
    w.add_signals("/signals", names)
    t0 = time.monotonic()
    i = 0
    while True:
        t = i * 1e-3
        w.write("/signals", t, [t * (j + 1) for j in range(10)])
        w.write_can("ecu", t, 0x100 + i % 7, False, (i % 65536).to_bytes(2, "little"))
        if i % 100 == 0:
            w.write_event(t, "step", f"s{i}")
        if i % 20 == 0:
            print(f"{t:.3f}", flush=True)  # this sample has been handed to the writer
            lag = t - (time.monotonic() - t0)
            if lag > 0:
                time.sleep(lag)  # 1 kHz in real time, like the rig
        i += 1
""")


def test_sigkill_mid_run_leaves_a_readable_file(tmp_path):
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(p)], stdout=subprocess.PIPE, text=True)
    last = 0.0
    deadline = time.monotonic() + 60
    try:
        while last < 2.0 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            last = float(line)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL and last >= 2.0
    r = LogReader(p)
    assert r.truncated and "truncated" in r.notes[0] and r.exit_reason is None
    assert r.metadata["procedure"] == "crash_test"
    s = r.signals(["T_sen", "F_r_hat"])
    n = len(s["t"])
    assert s["t"][-1] >= last - 1.0  # at most 1 s of data lost (flush every 0.5 s of log time)
    assert np.array_equal(s["t"], np.arange(n) * 1e-3)
    assert np.array_equal(s["F_r_hat"], s["t"] * 10)
    can = r.can_frames()
    assert can["t"][-1] >= last - 1.0
    assert np.array_equal(can["data"][:, 0], (np.arange(len(can)) % 256).astype(np.uint8))
    assert [e["kind"] for e in r.events] == ["step"] * len(r.events) and len(r.events) >= int(last) * 10 - 10


def test_reads_mixed_channel_chunks_from_another_writer(tmp_path):
    """A file from the reference mcap writer (channels interleaved in chunks) reads through the
    generic path with the same result."""
    from mcap.writer import Writer

    p = tmp_path / "other.mcap"
    with open(p, "wb") as f:
        w = Writer(f, chunk_size=5000)
        w.start()
        sid = w.register_schema("x/msg/S", "ros2msg", b"float64 t\nfloat64 T_sen\n")
        c1 = w.register_channel("/signals", "cdr", sid)
        sid2 = w.register_schema("x/msg/E", "ros2msg", b"float64 t\nfloat64 F_r_hat\n")
        c2 = w.register_channel("/estimator", "cdr", sid2)
        for i in range(1000):
            t = i * 1e-3
            w.add_message(c1, int(t * 1e9), b"\x00\x01\x00\x00" + struct.pack("<dd", t, 3 * t), int(t * 1e9))
            w.add_message(c2, int(t * 1e9), b"\x00\x01\x00\x00" + struct.pack("<dd", t, 4 * t), int(t * 1e9))
        w.finish()
    r = LogReader(p)
    assert not r.truncated and r.signal_names() == ["T_sen", "F_r_hat"]
    s = r.signals(["T_sen", "F_r_hat"])
    t = np.arange(1000) * 1e-3
    assert np.array_equal(s["t"], t) and np.array_equal(s["T_sen"], 3 * t)
    assert np.allclose(s["F_r_hat"], 4 * t)
    assert {c["topic"]: c["count"] for c in r.channels()} == {"/signals": 1000, "/estimator": 1000}


def test_context_manager_records_the_exit_reason_of_an_exception(tmp_path):
    p = tmp_path / "err.mcap"
    with pytest.raises(RuntimeError):
        with LogWriter(p) as w:
            w.add_signals("/signals", ["T_sen"])
            w.write("/signals", 0.0, (1.0,))
            raise RuntimeError("drive fault")
    r = LogReader(p)
    assert r.exit_reason == "error: RuntimeError: drive fault" and not r.truncated
    with LogWriter(tmp_path / "ab.mcap") as w:
        w.add_metadata({"seed": 3})
    w.close(exit_reason="ignored: already closed")
    r = LogReader(tmp_path / "ab.mcap")
    assert r.metadata["seed"] == 3 and r.exit_reason == "completed"


def test_writer_rejects_bad_channels(tmp_path):
    w = LogWriter(tmp_path / "w.mcap")
    w.add_signals("/signals", ["T_sen"])
    with pytest.raises(EpsrigError, match="already exists"):
        w.add_signals("/signals", ["T_em"])
    with pytest.raises(EpsrigError, match="'T_sen' is already on /signals"):
        w.add_signals("/estimator", ["T_sen"])
    with pytest.raises(EpsrigError, match="given twice"):
        w.add_signals("/x", ["a", "a"])
    with pytest.raises(EpsrigError, match="no signal channel /nope"):
        w.write("/nope", 0.0, (1.0,))
    with pytest.raises(EpsrigError, match="1 signals"):
        w.write("/signals", 0.0, (1.0, None))
    w.write("/signals", 0.0, (None,))  # None is logged as NaN
    w.close()
    assert np.isnan(LogReader(tmp_path / "w.mcap").signals(["T_sen"])["T_sen"][0])


def test_batched_online_writes_give_the_records_of_single_writes(tmp_path):
    """write_can_batch (one call per tick) and write (one call per sample, records moved into the
    chunk SETTLE_N at a time) store byte for byte the records of write_can / write_block: ids, flags,
    lengths 0-64, sequence numbers, log times, on two buses interleaved, across several chunks."""
    rng = np.random.default_rng(7)
    n = 2085
    frames = []
    for i in range(n):
        k = int(rng.choice([0, 1, 2, 8, 8, 8, 64]))
        frames.append(("ecu" if rng.random() < 0.4 else "drives", i * 1.25e-4, int(rng.integers(0, 1 << 29)),
                       bool(rng.random() < 0.3), bytearray(rng.integers(0, 256, k, dtype=np.uint8).tobytes()),
                       bool(rng.random() < 0.5)))
    t = np.arange(700) * 1e-3
    vals = np.column_stack([np.sin(t), t, -t, t * t, 1000.0 + t])
    vals[5, 2] = np.nan
    kw = {"chunk_size": 150_000}  # several chunks per channel
    with LogWriter(tmp_path / "single.mcap", **kw) as w:
        w.add_signals("/signals", NAMES)
        for f in frames:
            w.write_can(*f)
        w.write_block("/signals", t, vals)
    with LogWriter(tmp_path / "batched.mcap", **kw) as w:
        w.add_signals("/signals", NAMES)
        for i in range(0, n, 7):  # the engine hands over one tick's frames at a time
            w.write_can_batch(frames[i:i + 7])
        for i in range(len(t)):
            row = [float(x) for x in vals[i]]
            if i == 5:
                row[2] = None  # stored as NaN
            w.write("/signals", float(t[i]), row)
    a, b = LogReader(tmp_path / "single.mcap"), LogReader(tmp_path / "batched.mcap")
    for bus in ("ecu", "drives"):
        fa, fb = a.can_frames(bus), b.can_frames(bus)
        assert len(fa) == sum(f[0] == bus for f in frames)
        assert fa.tobytes() == fb.tobytes()
    sa, sb = a.signals(), b.signals()
    for name in ["t", *NAMES]:
        assert np.array_equal(sa[name], sb[name], equal_nan=True)
    assert np.isnan(sb["omega_rot"][5])
    # the raw Message records (header: channel, sequence, log time) are the same too
    for topic in ("/can/ecu", "/can/drives", "/signals"):
        ra = [(m.sequence, m.log_time, m.data) for _s, c, m in make_reader(open(tmp_path / "single.mcap", "rb"))
              .iter_messages(topics=[topic])]
        rb = [(m.sequence, m.log_time, m.data) for _s, c, m in make_reader(open(tmp_path / "batched.mcap", "rb"))
              .iter_messages(topics=[topic])]
        assert ra == rb and len(ra) > 0


def test_online_writes_fail_with_the_channel_named(tmp_path):
    with LogWriter(tmp_path / "bad.mcap") as w:
        w.add_signals("/signals", NAMES)
        with pytest.raises(EpsrigError, match=r"/signals has 5 signals"):
            w.write("/signals", 0.0, [1.0, 2.0])
        with pytest.raises(EpsrigError, match=r"/signals: a value is not a number"):
            w.write("/signals", 0.0, [1.0, 2.0, "x", 4.0, 5.0])
        w.write("/signals", 0.0, [1.0, 2.0, 3.0, 4.0, 5.0])  # the failed rows left nothing behind
        with pytest.raises(EpsrigError, match=r"CAN frame 0x10 on ecu: 65 data bytes"):
            w.write_can_batch([("ecu", 0.0, 0x11, False, b"\x01", True), ("ecu", 0.0, 0x10, False, bytes(65), True),
                               ("ecu", 0.001, 0x12, False, b"\x02", True)])
    r = LogReader(tmp_path / "bad.mcap")
    assert len(r.signals()["t"]) == 1
    assert list(r.can_frames("ecu")["id"]) == [0x11, 0x12]  # the good frames of the batch are kept


@pytest.mark.parametrize("raw", ["zstd", "none"])
def test_raw_frames_compressed_signals_not(tmp_path, raw):
    p = tmp_path / f"c_{raw}.mcap"
    with LogWriter(p, raw_compression=raw) as w:
        w.add_signals("/signals", NAMES)
        for i in range(3000):
            t = i * 1e-3
            w.write("/signals", t, _values(t))
            w.write_can_batch([("ecu", t, 0x101, False, (i % 256).to_bytes(1, "little") * 8, True)])
    with open(p, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        kinds = {}
        for ci in summary.chunk_indexes:
            for cid in ci.message_index_offsets:
                kinds.setdefault(topics[cid], set()).add(ci.compression)
        assert sum(1 for _ in reader.iter_messages(topics=["/can/ecu"])) == 3000
    assert kinds["/signals"] == {""}
    assert kinds["/can/ecu"] == ({"zstd"} if raw == "zstd" else {""})
    r = LogReader(p)
    assert len(r.can_frames("ecu")) == 3000 and len(r.signals()["t"]) == 3000
    # a CanFrame record is 114 bytes for 8 payload bytes: compressed, the 342 kB of CAN records
    # shrink to a small part of the file (the 3000 x 83-byte signal records stay as they are; the
    # message indexes hold 16 bytes per message of either channel)
    can_bytes = 3000 * 114
    if raw == "zstd":
        assert p.stat().st_size < 3000 * (83 + 2 * 16) + 0.3 * can_bytes
    else:
        assert p.stat().st_size > 3000 * 83 + can_bytes
