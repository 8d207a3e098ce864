"""How a run ends, as a caller sees it: the run's `RunStatus`, the error of the matching kind that a
caller which needed the run to complete raises, and the exit code the command line alone gives each
kind (2 bad input, 3 fault, 4 strict timing, 128 + the signal's number for an abort), which shell
scripts and CI jobs around `epsrig run` branch on."""

from __future__ import annotations

import pytest

from epsrig.cli import exit_code
from epsrig.errors import EpsrigError, InputError, Interrupted, RigFault, TimingError
from procedures.engine import RunResult, RunStatus


@pytest.mark.parametrize("error, code", [
    (None, 0), (EpsrigError("x"), 2), (InputError("x"), 2), (RigFault("x"), 3), (TimingError("x"), 4),
    (Interrupted("x", "SIGINT"), 130), (Interrupted("x", "SIGTERM"), 143)])
def test_each_kind_of_error_has_its_exit_code(error, code):
    assert exit_code(error) == code


def test_a_kind_derived_from_a_kind_exits_as_its_nearest_listed_kind():
    class DriveFault(RigFault):
        pass

    assert exit_code(DriveFault("x")) == 3


@pytest.mark.parametrize("status, kind", [(RunStatus.FAULT, RigFault), (RunStatus.INTERRUPTED, Interrupted),
                                          (RunStatus.LATE, TimingError)])
def test_a_run_that_did_not_complete_is_an_error_of_its_kind_in_one_line(tmp_path, status, kind):
    res = RunResult(tmp_path / "a.mcap", status, "fault: e-stop pressed; safe state reached 3 ms later",
                    late="realtime ticks late: lateness p99 2.00 ms", signal="SIGTERM")
    err = res.error("sine-sweep")
    assert type(err) is kind and not res.completed
    assert "\n" not in str(err) and str(err).startswith("sine-sweep: ") and str(err).endswith(f"(log: {tmp_path / 'a.mcap'})")
    if status is RunStatus.INTERRUPTED:
        assert err.signal == "SIGTERM" and exit_code(err) == 143
    if status is RunStatus.LATE:  # the lateness is the error line, not also a warning beside it
        assert "--strict-timing: realtime ticks late" in str(err)
        assert res.warning_lines() == [] and res.to_json()["warnings"] == [res.late]


def test_a_completed_run_is_no_error_and_its_lateness_a_warning():
    res = RunResult(None, RunStatus.COMPLETED, "completed", warnings=["--fault estop@9 never fired: ..."],
                    late="realtime ticks late: lateness p99 2.00 ms")
    assert res.completed and res.error("sine-sweep") is None
    assert res.warning_lines() == ["--fault estop@9 never fired: ...", res.late]
    assert res.to_json()["warnings"] == res.warning_lines()
