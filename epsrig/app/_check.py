"""The rig check (`epsrig check`): which devices of the rig answer, and how well, without commanding
anything (`procedures.check`)."""

from __future__ import annotations

from dataclasses import dataclass

from procedures.check import DURATION, Report, check_rig
from rig.backends import load_rig


@dataclass
class CheckResult:
    """What the check found: per bus and device what answered and how (`to_json()`), and one line
    per problem (healthy when there is none)."""

    report: Report

    @property
    def ok(self) -> bool:
        return self.report.ok

    @property
    def problems(self) -> list[str]:
        return self.report.problems

    @property
    def notes(self) -> list[str]:
        return self.report.notes

    def to_json(self) -> dict:
        """The `epsrig check --json` document."""
        return self.report.to_dict()

    def lines(self) -> list[str]:
        """The report for a person: one block per bus and device."""
        return _human(self.to_json())


def check(rig: str = "sim", *, sets: list[str] | None = None, seed: int = 0, faults: list | None = None,
          duration: float | None = None) -> CheckResult:
    """Listen to every device of `rig` (its config with the `--set` overrides `sets`) for `duration`
    s of rig time (default DURATION); on the simulated rig with noise `seed` and the `faults`
    ("KIND@SECONDS") injected."""
    cfg = load_rig(rig, sets or None)
    return CheckResult(check_rig(cfg, seed=seed, faults=list(faults or []),
                                 duration=DURATION if duration is None else duration))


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
