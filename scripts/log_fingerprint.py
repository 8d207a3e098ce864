"""Fingerprint of a log's data: one SHA-256 per MCAP channel over (log_time, payload) of every
message, metadata records left out (they hold wall-clock timestamps and the commit).

Used to show that a change is structural: run the same seeded procedure before and after and
compare the fingerprints. Reads with the `mcap` library, independent of the project's own reader.

    python scripts/log_fingerprint.py LOG.mcap            # prints topic, count, digest per channel
    python scripts/log_fingerprint.py --run [PROCEDURE]   # runs a seeded sim procedure first
    python scripts/log_fingerprint.py --run --fault ecu_silent@2   # ... with an injected fault
    python scripts/log_fingerprint.py --run --rig sim-direct       # ... on the signal-level rig
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader


def fingerprint(path: Path) -> dict[str, tuple[int, str]]:
    digests: dict[str, hashlib._Hash] = {}
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h = digests.setdefault(channel.topic, hashlib.sha256())
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return {k: (counts[k], digests[k].hexdigest()[:16]) for k in sorted(digests)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", help="an MCAP log")
    ap.add_argument("--run", metavar="PROCEDURE", nargs="?", const="sine-sweep",
                    help="run this procedure on the simulated rig (seeded, 5 s) and fingerprint its log")
    ap.add_argument("--fault", action="append", default=[], metavar="KIND@SECONDS",
                    help="with --run: inject this fault (repeatable); the run then ends on it")
    ap.add_argument("--rig", default="sim", help="with --run: the rig config (sim, sim-direct or a TOML file)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="with --run: a further procedure / rig setting (repeatable)")
    a = ap.parse_args()
    if a.run:
        out = Path(tempfile.mkdtemp()) / "fp.mcap"
        sets = ["--set", "seed=7"]
        if a.run == "sine-sweep":
            sets += ["--set", "T_sweep=4"]
        sets += [x for kv in a.set for x in ("--set", kv)]
        faults = [x for f in a.fault for x in ("--fault", f)]
        cp = subprocess.run([sys.executable, "-c", "import sys; from epsrig.cli import main; sys.exit(main())",
                             "run", a.run, "--no-live", "--rig", a.rig, "--log", str(out), *sets,
                              *faults],
                            stdout=subprocess.DEVNULL)
        if cp.returncode != 0 and not (a.fault and cp.returncode == 3 and out.exists()):
            raise SystemExit(f"run failed with exit code {cp.returncode}")
        path = out
    elif a.log:
        path = Path(a.log)
    else:
        ap.error("give a LOG or --run")
    for topic, (n, d) in fingerprint(path).items():
        print(f"{topic:32s} {n:8d} {d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
