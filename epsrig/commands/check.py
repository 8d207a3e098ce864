"""`epsrig check`: which devices of the rig answer and how well, without commanding anything."""

from __future__ import annotations

import argparse

HELP = """\
Opens every configured bus and the load-cell port and listens for --duration seconds of rig time:
ECU frames per DBC message (rate, E2E CRC, alive counter, status flags), each CANopen drive
(heartbeat, NMT and CiA 402 state, identity 0x1018 against the EDS, the PDO mapping the driver will
use, EMCY), the load cell (stream rate, checksum errors, tare). Nothing is commanded: no override,
no drive enabled, no NMT command, no tare. Exit 0 when every device is healthy, 1 with one line per
problem on stderr (the report itself on stderr, or as JSON on stdout with --json).
"""


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="check which devices of the rig answer, and how well (changes no output)",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default="sim", metavar="RIG", help="rig config: 'sim' (default), 'lab' or a TOML file")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of rig time to listen (default 0.5)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="simulated rig: noise seed (default 0)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a rig config key, e.g. --set linear_motor.node_id=4")
    p.add_argument("--fault", dest="faults", action="append", default=[], metavar="KIND@SECONDS",
                   help="simulated rig: inject a fault, as in `epsrig run` (e.g. ecu_bad_crc@0)")
    p.add_argument("--json", action="store_true", help="the report as one JSON document on stdout")
    p.set_defaults(func=handler)


def _fmt(v, unit: str = "", digits: int = 0) -> str:
    return "-" if v is None else f"{v:.{digits}f}{unit}"


def _human(doc: dict) -> list[str]:
    """The report as lines for a person (one block per device)."""
    dev = doc["devices"]
    if any("not_probed" in d for d in dev.values()):
        out = [f"rig {doc['rig']} ({doc['kind']}): devices not probed, a bus or the load-cell port cannot open"]
    else:
        out = [f"rig {doc['rig']} ({doc['kind']}), listened {doc['duration'] * 1e3:.0f} ms"]
    for name, b in doc["buses"].items():
        state = "open" if b.get("open") else "cannot open"
        out.append(f"  bus {name}: {b['interface']} {b['channel']} {state}"
                   + (f", {b['error_frames']} error frames" if b.get("error_frames") else ""))
    ecu = dev.get("ecu", {})
    for m, d in ecu.get("messages", {}).items():
        if not d["from_ecu"]:
            out.append(f"  ecu {m:<16} {d['frames']:5d} frames (sent by the rig PC: none during a check)")
            continue
        out.append(f"  ecu {m:<16} {d['frames']:5d} frames {_fmt(d['rate'], ' Hz'):>9} (nominal "
                   f"{_fmt(d['nominal_rate'], ' Hz')}), CRC errors {d['crc_errors']}, counter repeated "
                   f"{_fmt(d['counter_repeated'])} lost {_fmt(d['counter_lost'])}")
    if "override_state" in ecu:
        out.append(f"  ecu status: override state {ecu['override_state']}, flags {ecu.get('fault_flags') or 'none'}")
    for name in ("linear_motor", "steering_robot"):
        d = dev.get(name, {})
        if not d.get("answers"):
            out.append(f"  {name}: {'not probed' if 'not_probed' in d else 'no answer'}")
            continue
        hb = d.get("heartbeat") or {}
        ident = d.get("identity", {})
        out.append(f"  {name} (node {d['node_id']}): NMT {d.get('nmt_state')}, heartbeat "
                   f"{_fmt(hb.get('period') and hb['period'] * 1e3, ' ms', 1)}, CiA 402 {d.get('cia402_state')}, "
                   "identity " + " ".join(f"{k}=0x{v['device']:X}" for k, v in ident.items()))
        for pdo, p in d.get("pdo", {}).items():
            ent = ", ".join(f"{e['index']} {e['name']}" for e in p["entries"])
            out.append(f"    {pdo} {p['cob_id']} every {p['every_n_sync']} SYNC: {ent}")
    lc = dev.get("loadcell", {})
    if lc.get("answers"):
        out.append(f"  loadcell {lc['port']}: {_fmt(lc.get('rate'), ' Hz')} (nominal {_fmt(lc.get('nominal_rate'), ' Hz')}),"
                   f" checksum errors {lc.get('crc_errors')}, garbage {lc.get('garbage_bytes')} bytes, tared "
                   f"{'yes' if lc.get('tared') else 'no'} (offset {_fmt(lc.get('tare_offset'), ' N', 1)}), F_r "
                   f"{_fmt(lc.get('F_r_mean'), ' N', 1)} +- {_fmt(lc.get('F_r_std'), ' N', 1)}")
    elif "loadcell" in dev:
        out.append(f"  loadcell {lc.get('port', '')}: {'not probed' if 'not_probed' in lc else 'no answer'}")
    return out


def handler(args) -> int:
    from epsrig.cli import emit_json, say
    from procedures.check import DURATION, check_rig
    from procedures.session import load_rig

    cfg = load_rig(args.rig, args.sets or None)
    faults = list(args.faults)  # KIND@SECONDS, parsed where the rig is opened
    rep = check_rig(cfg, seed=args.seed, faults=faults, duration=DURATION if args.duration is None else args.duration)
    doc = rep.to_dict()
    if args.json:
        emit_json(doc)
    else:
        for line in _human(doc):
            say(line)
        for n in rep.notes:
            say(f"note: {n}")
    for p in rep.problems:
        say(f"problem: {p}")
    if not args.json:
        say("all devices healthy" if rep.ok else f"{len(rep.problems)} problem(s)")
    return 0 if rep.ok else 1
