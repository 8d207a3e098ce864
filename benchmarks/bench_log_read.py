"""log_read: read 1 h of 1 kHz x 10 signals from an epsrig log into numpy arrays.

Written in the same run: our MCAP log (chunked the way the online writer chunks it, one chunk per
0.5 s), an MDF4 file with the same data written by asammdf (its defaults: uncompressed), and the
raw float64 columns as one binary file.  Each read is repeated and the best time kept (the machine
is shared and noisy); reads of the three files are interleaved.

Entries:
* ``log_read``: our time; peer asammdf (``MDF(path).select(names)``); ratio = asammdf / ours.
* ``log_read_vs_fromfile``: ratio = ``numpy.fromfile`` of the raw float64 data / ours (the limit).
* ``log_read_zstd``: the same log written with zstd chunks; ratio = asammdf / ours (why the default
  compression is none).
* ``log_read_vs_mcap``: a 5 min log (300 k samples, the first 5 min of the same data) read with the
  ``mcap`` library (``make_reader(f).iter_messages``, payloads joined and viewed as a numpy record
  array: the fastest use of it we found) and with ours; ratio = mcap / ours (why epsrig has its own
  reader).  Measured on 5 min, not 1 h: the library's per-message Python makes an hour take minutes.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAMES = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r", "delta_sw", "omega_sw", "temp", "F_r_hat"]


def make_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """t (n,) and values (n, 10): slow sines plus sensor-like noise (not compressible by design)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    v = np.empty((n, len(NAMES)))
    for j in range(len(NAMES)):
        v[:, j] = np.sin(t * 0.3 * (j + 1)) * (j + 1) + 1e-3 * rng.standard_normal(n)
    return t, v


def write_mcap(path: Path, t: np.ndarray, v: np.ndarray, compression: str) -> float:
    from epsrig.log import LogWriter

    t0 = time.perf_counter()
    with LogWriter(path, metadata={"procedure": "bench"}, compression=compression) as w:
        w.add_signals("/signals", NAMES)
        step = 500  # 0.5 s of samples per call: the chunking of an online run
        for i in range(0, len(t), step):
            w.write_block("/signals", t[i: i + step], v[i: i + step])
    return time.perf_counter() - t0


def write_mdf(path: Path, t: np.ndarray, v: np.ndarray) -> float:
    from asammdf import MDF, Signal

    t0 = time.perf_counter()
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.ascontiguousarray(v[:, j]), t, name=n) for j, n in enumerate(NAMES)],
               common_timebase=True)
    mdf.save(path, overwrite=True)
    mdf.close()
    return time.perf_counter() - t0


def read_ours(path: Path) -> dict:
    from epsrig.log import LogReader

    with LogReader(path) as r:
        return r.signals(NAMES)


def read_mcap_library(path: Path) -> dict:
    """The same signals through the ``mcap`` library: one Python object per message, so the best it
    can do is join the payloads and view them with the channel's dtype."""
    from mcap.reader import make_reader

    from epsrig.log import payload_dtype, ros2_field_names

    with open(path, "rb") as f:
        parts = [m.data[4:] for _s, _c, m in make_reader(f).iter_messages(topics=["/signals"],
                                                                          log_time_order=False)]
    text = "".join(f"float64 {n}\n" for n in ros2_field_names(["t", *NAMES]))
    a = np.frombuffer(b"".join(parts), dtype=payload_dtype(text, ["t", *NAMES]))
    return {n: np.array(a[n]) for n in ["t", *NAMES]}


def read_asammdf(path: Path) -> dict:
    from asammdf import MDF

    with MDF(path) as mdf:
        sigs = mdf.select(NAMES)
        out = {"t": np.asarray(sigs[0].timestamps)}
        out.update({n: np.asarray(s.samples) for n, s in zip(NAMES, sigs, strict=True)})
    return out


def read_raw(path: Path, n: int) -> dict:
    a = np.fromfile(path, dtype=np.float64).reshape(len(NAMES) + 1, n)
    return {"t": a[0], **{name: a[j + 1] for j, name in enumerate(NAMES)}}


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False) -> dict:
    n = 300_000 if quick else 3_600_000  # 5 min or 1 h at 1 kHz
    repeat = 3 if quick else 5
    t, v = make_data(n)
    with tempfile.TemporaryDirectory(prefix="epsrig-bench-") as d:
        d = Path(d)
        p_none, p_zstd, p_mdf, p_raw = d / "log.mcap", d / "log_zstd.mcap", d / "log.mf4", d / "raw.f64"
        w_ours = write_mcap(p_none, t, v, "none")
        w_zstd = write_mcap(p_zstd, t, v, "zstd")
        w_mdf = write_mdf(p_mdf, t, v)
        np.concatenate([t[None, :], v.T]).tofile(p_raw)
        # correctness first: every reader returns the same arrays
        ours, zs, peer = read_ours(p_none), read_ours(p_zstd), read_asammdf(p_mdf)
        for k in ["t", *NAMES]:
            col = t if k == "t" else v[:, NAMES.index(k)]
            assert np.array_equal(ours[k], col) and np.array_equal(zs[k], col), k
            assert np.array_equal(peer[k], col), f"asammdf {k}"
        del ours, zs, peer
        times = {"ours": float("inf"), "zstd": float("inf"), "asammdf": float("inf"), "raw": float("inf")}
        for _ in range(repeat):  # interleaved rounds, best of each
            times["ours"] = min(times["ours"], _best(lambda: read_ours(p_none), 1))
            times["asammdf"] = min(times["asammdf"], _best(lambda: read_asammdf(p_mdf), 1))
            times["raw"] = min(times["raw"], _best(lambda: read_raw(p_raw, n), 1))
            times["zstd"] = min(times["zstd"], _best(lambda: read_ours(p_zstd), 1))
        n_lib = min(n, 300_000)
        p_lib = d / "log_5min.mcap"
        write_mcap(p_lib, t[:n_lib], v[:n_lib], "none")
        lib, ours = read_mcap_library(p_lib), read_ours(p_lib)
        assert all(np.array_equal(lib[k], ours[k]) for k in ours), "mcap library"
        del lib, ours
        times["lib_ours"] = _best(lambda: read_ours(p_lib), repeat)
        times["lib"] = _best(lambda: read_mcap_library(p_lib), 2)
        sizes = {k: os.path.getsize(p) for k, p in
                 (("mcap", p_none), ("mcap_zstd", p_zstd), ("mdf4", p_mdf), ("raw", p_raw))}
    samples = f"{n} samples x {len(NAMES)} signals"
    return {
        "log_read": {"value": times["ours"], "unit": "s", "peer": "asammdf",
                     "ratio": times["asammdf"] / times["ours"], "peer_value": times["asammdf"],
                     "size": samples, "file_bytes": sizes["mcap"], "peer_file_bytes": sizes["mdf4"],
                     "write_s": w_ours, "peer_write_s": w_mdf},
        "log_read_vs_fromfile": {"value": times["ours"], "unit": "s", "peer": "numpy.fromfile",
                                 "ratio": times["raw"] / times["ours"], "peer_value": times["raw"],
                                 "size": samples, "peer_file_bytes": sizes["raw"]},
        "log_read_zstd": {"value": times["zstd"], "unit": "s", "peer": "asammdf",
                          "ratio": times["asammdf"] / times["zstd"], "peer_value": times["asammdf"],
                          "size": samples, "file_bytes": sizes["mcap_zstd"], "write_s": w_zstd},
        "log_read_vs_mcap": {"value": times["lib_ours"], "unit": "s", "peer": "mcap library",
                             "ratio": times["lib"] / times["lib_ours"], "peer_value": times["lib"],
                             "size": f"{n_lib} samples x {len(NAMES)} signals"},
    }


if __name__ == "__main__":
    import json

    json.dump(run(quick="--quick" in sys.argv), sys.stdout, indent=1)
    print()
