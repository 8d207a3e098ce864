"""What `epsrig run` tells the person at the terminal: a fault line that names the device and the fault
and when the safe state was reached; a warning for a requested fault the run never reached; late
realtime ticks as a warning, or exit code 4 with --strict-timing; no lateness figures in lockstep;
the saved live-view recording named, and --viewer without a display saying that it saved instead."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import pytest

from epsrig.cli import main
from epsrig.log import LogReader
from procedures.engine import RunStatus

#: 1.4 s of rig time: a short sweep that still moves the rack
SWEEP = {"T_sweep": 1.0, "t_fade": 0.2, "t_pre": 0.2, "t_post": 0.2}
SETS = [a for k, v in SWEEP.items() for a in ("--set", f"{k}={v}")]
#: 0.6 s of rig time at the rig's highest tick rate, 10 kHz: a tick period of 0.1 ms, which a
#: Python tick (about as long on the protocol rig) cannot keep on any machine
LATE = ["--set", "T_sweep=0.3", "--set", "t_fade=0.1", "--set", "t_pre=0.1", "--set", "t_post=0.1",
        "--set", "rig.fs=10000", "--realtime", "--rt-priority", "0"]

FAULT_LINE = re.compile(r"^fault: EMCY 0x2310 \([^)]+\) from the (?P<who>[a-z ]+ drive \(node \d\)), error "
                        r"register 0x[0-9A-F]{2}; safe state reached (?P<ms>\d+) ms later "
                        r"\(t = (?P<t>\d+\.\d{3}) s\)$")


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["run", "sine-sweep", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("target, who", [("", "linear motor drive (node 2)"),
                                         ("steering_robot", "steering robot drive (node 3)")])
def test_a_fault_line_names_the_device_and_when_the_safe_state_was_reached(sim_run, target, who):
    kind = f"drive_fault:{target}" if target else "drive_fault"
    res = sim_run("sine-sweep", faults=[(kind, 0.5)], **SWEEP)
    assert res.status is RunStatus.FAULT
    m = FAULT_LINE.match(res.reason)
    assert m, res.reason
    assert m["who"] == who
    assert float(m["t"]) == pytest.approx(res.t_safe, abs=5e-4)
    assert int(m["ms"]) == round((res.t_safe - res.t_fault) * 1e3)
    r = LogReader(res.path)
    assert r.exit_reason == res.reason  # the log's exit reason is the same line
    fault = next(e for e in r.events if e["kind"] == "fault")
    assert fault["params"]["device"] == (target or "linear_motor")
    assert not [w for w in res.warnings if "never fired" in w]  # it fired


def test_the_cli_error_line_is_the_fault_line(capsys, tmp_path):
    log = tmp_path / "f.mcap"
    code, out, err = _cli(capsys, "--no-live", "--log", str(log), "--fault", "drive_fault@0.5", *SETS)
    assert code == 3 and out.strip() == str(log)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("epsrig: error: sine-sweep: fault: EMCY 0x2310")
    assert "from the linear motor drive (node 2)" in lines[0] and "safe state reached" in lines[0]
    assert lines[0].endswith(f"(log: {log})")


def test_a_requested_fault_that_never_fired_is_a_warning(capsys, tmp_path):
    code, out, err = _cli(capsys, "--rig", "sim-direct", "--no-live", "--json", "--log", str(tmp_path / "a.mcap"),
                          "--fault", "estop@999", "--fault", "estop@0.9", *SETS)
    doc = json.loads(out)
    # the estop at 0.9 s fired and ended the run; the one at 999 s was never reached
    assert code == 3 and doc["code"] == 3 and doc["t_fault"] == pytest.approx(0.9, abs=0.02)
    never = [w for w in doc["warnings"] if "never fired" in w]
    assert len(never) == 1 and never[0].startswith("--fault estop@999 never fired: the run ended at t = 0.9")
    assert f"epsrig: warning: {never[0]}" in err.splitlines()


def test_a_fault_after_the_plan_is_a_warning_and_a_plain_run_has_none(capsys, tmp_path):
    code, out, _err = _cli(capsys, "--rig", "sim-direct", "--no-live", "--json", "--log", str(tmp_path / "b.mcap"),
                           *SETS)
    doc = json.loads(out)
    assert code == 0 and not doc["warnings"]
    # the same plan with a fault after its end
    code, out, err = _cli(capsys, "--rig", "sim-direct", "--no-live", "--json", "--log", str(tmp_path / "c.mcap"),
                          "--fault", "estop@1.5", *SETS)
    doc = json.loads(out)
    assert code == 0
    assert doc["warnings"] == [f"--fault estop@1.5 never fired: the run ended at t = {doc['stats']['rig_s']:.3f} s, "
                               "before 1.5 s"]


def test_late_realtime_ticks_warn_and_exit_4_with_strict_timing(capsys, tmp_path):
    log = tmp_path / "late.mcap"
    code, out, err = _cli(capsys, "--no-live", "--log", str(log), "--strict-timing", *LATE)
    assert code == 4, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("epsrig: error: sine-sweep: --strict-timing: realtime ticks "
                                                   "late: lateness p99 "), err
    assert lines[0].endswith(f"(log: {log})") and out.strip() == str(log)
    with LogReader(log) as r:  # closed before the exit: complete, with its timing
        assert not r.truncated and r.exit_reason == "completed"
        assert r.run_end["timing"]["lateness_ms"]["p99"] > 0.1
    # without the option: the same lateness is a warning, the run exits 0
    code, out, err = _cli(capsys, "--no-live", "--json", "--log", str(tmp_path / "late2.mcap"), *LATE)
    doc = json.loads(out)
    assert code == 0 and doc["code"] == 0
    late = [w for w in doc["warnings"] if w.startswith("realtime ticks late")]
    assert len(late) == 1 and f"epsrig: warning: {late[0]}" in err


def test_lockstep_runs_report_no_lateness_even_with_strict_timing(capsys, tmp_path):
    code, out, err = _cli(capsys, "--no-live", "--json", "--strict-timing", "--log", str(tmp_path / "ls.mcap"),
                          *SETS)
    doc = json.loads(out)
    assert code == 0 and doc["code"] == 0 and not doc["warnings"], err
    assert not [k for k in doc["stats"] if "lateness" in k or k == "overruns"], doc["stats"]
    with LogReader(tmp_path / "ls.mcap") as r:
        assert "timing" not in r.run_end


def test_the_viewer_needs_a_display():
    from procedures.live import live_target

    spawn, note = live_target(True, display=False)
    assert spawn is False and note.startswith("--viewer: no display") and "saved to a .rrd" in note
    assert live_target(True, display=True) == (True, None)
    assert live_target(None, display=True) == (True, None)
    assert live_target(None, display=False) == (False, None)


def test_viewer_without_a_display_says_so_and_the_saved_rrd_is_named(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    log = tmp_path / "v.mcap"
    code, _out, err = _cli(capsys, "--rig", "sim-direct", "--viewer", "--log", str(log), *SETS)
    assert code == 0, err
    rrd = log.with_suffix(".rrd")
    assert rrd.is_file() and rrd.stat().st_size > 10_000
    lines = err.strip().splitlines()
    assert lines[0].startswith("epsrig: warning: --viewer: no display"), err
    assert lines[-1].startswith(f"epsrig: live view saved to {rrd} "), err


def test_a_recording_that_was_not_written_is_a_warning_not_an_announcement(tmp_path):
    from procedures.engine import RunResult
    from procedures.session import _live_outcome

    res = RunResult(None, RunStatus.COMPLETED, "completed")
    viewer = SimpleNamespace(target=str(tmp_path / "none.rrd"), proc=SimpleNamespace(returncode=1), batches=3,
                             dropped=0)
    _live_outcome(viewer, res)
    assert res.stats["live"] is None
    assert res.warnings == [f"live view: {tmp_path / 'none.rrd'} was not written (the live-view process exited "
                            "with code 1; is the rerun-sdk package installed?)"]
