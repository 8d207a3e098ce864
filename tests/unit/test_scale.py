"""Independent cases as Dask tasks (epsrig/scale.py) and `fit friction --per-log` on them: the same
results in the same order as a serial run, a failing case reported with its input while the others
go on, a bad --scheduler address one line; the population of the per-log fits as text, JSON and a
report plot, with the units of a shifted friction level flagged.

One 2-worker LocalCluster serves the module (`--scheduler` its address); one test starts the
default local cluster itself. Logs are synthetic preload-id runs written through epsrig.log."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from epsrig.app import fit_friction_per_log
from epsrig.cli import main
from epsrig.errors import EpsrigError
from epsrig.scale import Failed, client, local_cluster, run_cases

sys.path.insert(0, str(Path(__file__).parent))
from test_ident_arrays import MECH, synth_preload_log  # noqa: E402
from test_ident_cli import write_log  # noqa: E402


@pytest.fixture(scope="module")
def scheduler():
    with local_cluster(2) as cluster:
        yield cluster.scheduler_address


def unit_log(path: Path, seed: int, dk0: float = 0.0) -> Path:
    """A preload-id run of one unit; `dk0`: its friction level k0 (both directions) shifted by it."""
    sig, ev = synth_preload_log(seed=seed)
    sig["T_sen"] = sig["T_sen"] + np.sign(sig["omega_rot"]) * dk0 * MECH.i_APA / MECH.i_pi
    return write_log(path, sig, ev)


@pytest.fixture(scope="module")
def three(tmp_path_factory) -> list[str]:
    d = tmp_path_factory.mktemp("three")
    return [str(unit_log(d / f"u{s}.mcap", s)) for s in (1, 2, 3)]


@pytest.fixture(scope="module")
def twelve(tmp_path_factory) -> list[str]:
    """12 units, the 4th and the 9th with a friction level 10 mNm higher (k0_pos 0.056 -> 0.066)."""
    d = tmp_path_factory.mktemp("twelve")
    return [str(unit_log(d / f"unit{i:02d}.mcap", 10 + i, 0.01 if i in (4, 9) else 0.0)) for i in range(1, 13)]


def test_cases_in_input_order_and_a_failure_in_its_slot(scheduler):
    xs = [9.0, -1.0, 4.0, 16.0, 1.0]
    seen: list[int] = []
    serial = run_cases(math.sqrt, xs, workers=1)
    dask = run_cases(math.sqrt, xs, scheduler=scheduler, each=lambda i, r: seen.append(i))
    assert serial == dask == [3.0, Failed("-1.0", "ValueError: math domain error"), 2.0, 4.0, 1.0]
    assert seen == [0, 1, 2, 3, 4]  # `each` in the order of the inputs, whatever finished first


def test_per_log_on_dask_equals_serial_and_a_bad_log_is_named(scheduler, three, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log")
    logs = [three[0], str(bad), three[1], three[2]]
    serial = fit_friction_per_log(logs, jobs=1).to_json()
    dask = fit_friction_per_log(logs, scheduler=scheduler).to_json()
    assert json.dumps(dask) == json.dumps(serial)  # the same figures, bit for bit, in the same order
    assert [r["log"] for r in dask["logs"]] == logs
    assert dask["failed"] == 1 and str(bad) in dask["logs"][1]["error"]
    assert all("params" in dask["logs"][i] for i in (0, 2, 3))
    assert dask["population"]["n"] == 3


def test_per_log_default_local_cluster_cli(three, capsys):
    assert main(["fit", "friction", *three, "--per-log", "--jobs", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["log"] for r in doc["logs"]] == three and doc["failed"] == 0
    assert set(doc) == {"logs", "failed", "population"}


def test_population_flags_the_shifted_units(scheduler, twelve, capsys, tmp_path):
    rep = tmp_path / "rep"
    code = main(["fit", "friction", *twelve, "--per-log", "--scheduler", scheduler, "--json", "--report", str(rep)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    pop = doc["population"]
    assert set(pop["flagged"]) == {"unit04.mcap", "unit09.mcap"}, pop["flagged"]
    assert set(pop["params"]["k0_pos"]["flagged"]) == set(pop["params"]["k0_neg"]["flagged"]) == set(pop["flagged"])
    assert pop["params"]["k0_pos"]["median"] == pytest.approx(0.056, rel=0.02)
    assert "3.5" in pop["rule"] and pop["n"] == 12
    html = (rep / "report.html").read_text()
    assert "unit04.mcap" in html and (rep / "population.png").stat().st_size > 1000
    assert doc["report"] == str(rep / "report.html")
    assert main(["fit", "friction", *twelve, "--per-log", "--scheduler", scheduler]) == 0
    err = capsys.readouterr().err
    assert "population of 12 logs" in err and "1.4826 MAD" in err
    k0 = next(ln for ln in err.splitlines() if ln.startswith("k0_pos "))
    assert "unit04.mcap (" in k0 and "unit09.mcap (" in k0
    assert "outside the population: unit04.mcap (k0_pos, k0_neg), unit09.mcap (k0_pos, k0_neg)" in err


def test_two_logs_form_no_population(scheduler, three, capsys):
    assert main(["fit", "friction", *three[:2], "--per-log", "--scheduler", scheduler]) == 0
    assert "no population: 2 fitted log(s), it needs at least 3" in capsys.readouterr().err


def test_bad_scheduler_address_is_one_line(three, capsys):
    assert main(["fit", "friction", *three, "--per-log", "--scheduler", "nonsense::"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--scheduler nonsense::" in err and "Traceback" not in err
    with pytest.raises(EpsrigError, match="tcp://127.0.0.1:1"), client("tcp://127.0.0.1:1", timeout=0.5):
        pass


def _worker_settings() -> tuple:
    import os

    import dask.config

    return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OPENBLAS_NUM_THREADS"), \
        dask.config.get("distributed.worker.profile.enabled")


def test_local_workers_without_the_defaults_that_slow_the_cases(scheduler):
    """No profiler sampling the tasks and no malloc trim threshold (measured: a diagnose 1.6-1.9x slower
    with Dask's defaults); one BLAS thread per worker."""
    from distributed import Client

    with Client(scheduler, timeout=10) as c:
        assert set(c.run(_worker_settings).values()) == {(None, "1", False)}


def test_a_bar_on_a_terminal_none_in_a_pipe(scheduler, three):
    import contextlib
    import io

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    def stderr_of(err) -> str:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            assert main(["fit", "friction", *three, "--per-log", "--scheduler", scheduler, "--json"]) == 0
        return err.getvalue()

    shown, piped = stderr_of(Terminal()), stderr_of(io.StringIO())
    assert "fit friction:" in shown and "\r" in shown
    assert piped == ""
