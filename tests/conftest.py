"""Session fixtures that produce simulated rig logs for the tests of tests/sim (tests/unit runs no
procedure on the simulated rig: a test there that asks for one of these fixtures stops the
collection with its name).

    def test_something(sim_log):
        path = sim_log("sine-sweep", T_sweep=6.0, seed=2)      # MCAP path, made once per session
        r = LogReader(path)

    def test_other(preload_log, sine_sweep_log, step_log, freq_response_log, torque_injection_log):
        ...                                                     # the SHORT presets below

    def test_fault(sim_run):
        res = sim_run("step", faults=[("estop", 1.0)])         # procedures.engine.RunResult
        res.path, res.status, res.reason, res.t_fault, res.t_safe

Keyword arguments are procedure parameters (`--set` keys, values as Python numbers/lists/strings);
`sets=[...]` passes raw `--set` strings (e.g. "rig.limits.x_r_soft=0.05"), `faults=[(kind, t)]`
injects simulator faults, `params=PATH` picks the EPS params file of the online estimator, `rig=`
the simulated rig: "sim" (the protocol rig, the default of `sim_run` / `sim_log`) or "sim-direct"
(the signal-level rig: the same decoded signals, no frames; what the SHORT presets use, since the
analysis tests need the physics, not the protocols). Runs go through
`procedures.session.run_procedure` in-process (lockstep virtual clock, no live view), exactly what
`epsrig run` does, and are cached by their arguments. `sim_log` logs are built once per test run,
also across pytest-xdist workers: the first worker that needs one builds it under a file lock in a
folder all workers share, the others wait and read it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
from pathlib import Path

import pytest

from epsrig.cli import single_threaded_blas

# before numpy is imported here or in a worker (xdist workers and the pages' commands inherit it):
# measured from a fresh clone, pytest 571 s with numpy's two BLAS threads in each worker, 519 s with one
single_threaded_blas()

#: short but realistic parameter sets (seconds of rig time, not minutes); same physics as the defaults
SHORT: dict[str, dict] = {
    # 3 preloads x 2 speeds x both directions, one repetition: ~20 s of rig time
    "preload-id": {"preloads": [0.0, 1500.0, 3000.0], "omega_rot": [5.0, 20.0], "reps": 1,
                   "t_settle": 0.2, "t_measure": 0.4, "t_return": 1.0},
    # 0-4 Hz in 8 s at the paper's 750 N
    "sine-sweep": {"T_sweep": 8.0, "t_fade": 0.5, "t_pre": 0.5, "t_post": 0.5},
    # four levels with standstill phases
    "step": {"levels": [1000.0, 0.0, -1000.0, 0.0], "t_hold": 1.5, "t_pre": 0.5, "t_post": 0.5},
    # the default 40 s sweep at the paper's 4 Nm: `fit frf` refuses a 10-15 s sweep (J_1m interval +-20 %)
    "freq-response": {"t_pre": 0.5, "t_post": 0.5},
    # one injection per direction
    "torque-injection": {"reps": 2, "t_center": 0.6},
}


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


class _SimLogs:
    def __init__(self, root: Path, shared: Path):
        self.root = root
        self.shared = shared  # the same folder for every xdist worker of this run
        self.cache: dict = {}

    @staticmethod
    def _key(procedure, sets, faults, params, rig, kw):
        set_list = [f"{k}={_toml_value(v)}" for k, v in sorted(kw.items())] + list(sets)
        return set_list, (procedure, tuple(set_list), tuple(tuple(f) for f in faults), params, rig)

    def run(self, procedure: str, *, sets: list[str] | tuple = (), faults=(), params: str | None = None,
            rig: str = "sim", **kw):
        from procedures.session import run_procedure

        set_list, key = self._key(procedure, sets, faults, params, rig, kw)
        if key not in self.cache:
            path = self.root / f"{procedure}-{len(self.cache):03d}.mcap"
            self.cache[key] = run_procedure(procedure, sets=set_list, path=path, live=False, progress=False,
                                            faults=[tuple(f) for f in faults], params_path=params, rig=rig)
        return self.cache[key]

    def log(self, procedure: str, *, sets=(), faults=(), params=None, rig: str = "sim", **kw) -> tuple[Path, bool, str]:
        """(path, completed, reason) of a run, built by whichever worker asks first."""
        from procedures.session import run_procedure

        set_list, key = self._key(procedure, sets, faults, params, rig, kw)
        name = f"{procedure}-{hashlib.sha256(repr(key).encode()).hexdigest()[:16]}"
        path, done = self.shared / f"{name}.mcap", self.shared / f"{name}.json"
        with open(self.shared / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not done.exists():
                res = run_procedure(procedure, sets=set_list, path=path, live=False, progress=False,
                                    faults=[tuple(f) for f in faults], params_path=params, rig=rig)
                done.write_text(json.dumps({"completed": res.completed, "reason": res.reason}))
        doc = json.loads(done.read_text())
        return path, doc["completed"], doc["reason"]


@pytest.fixture(scope="session")
def _sim_logs(tmp_path_factory, worker_id) -> _SimLogs:
    base = tmp_path_factory.getbasetemp()
    shared = (base.parent if worker_id != "master" else base) / "sim_logs_shared"
    shared.mkdir(exist_ok=True)
    return _SimLogs(tmp_path_factory.mktemp("sim_logs"), shared)


@pytest.fixture(scope="session")
def sim_run(_sim_logs):
    """Factory: `sim_run(procedure, faults=(), sets=(), params=None, rig="sim", **params)` → RunResult."""
    return _sim_logs.run


@pytest.fixture(scope="session")
def sim_log(_sim_logs):
    """Factory: `sim_log(procedure, rig="sim", **params)` → path of a completed simulated run's MCAP log
    (fails the test when the run did not complete)."""
    def make(procedure: str, **kw) -> Path:
        path, completed, reason = _sim_logs.log(procedure, **kw)
        if not completed and not kw.get("faults"):
            pytest.fail(f"simulated {procedure} run did not complete: {reason}")
        return path
    return make


@pytest.fixture(scope="session")
def preload_log(sim_log) -> Path:
    return sim_log("preload-id", rig="sim-direct", **SHORT["preload-id"])


@pytest.fixture(scope="session")
def sine_sweep_log(sim_log) -> Path:
    return sim_log("sine-sweep", rig="sim-direct", **SHORT["sine-sweep"])


@pytest.fixture(scope="session")
def step_log(sim_log) -> Path:
    return sim_log("step", rig="sim-direct", **SHORT["step"])


@pytest.fixture(scope="session")
def freq_response_log(sim_log) -> Path:
    return sim_log("freq-response", rig="sim-direct", **SHORT["freq-response"])


@pytest.fixture(scope="session")
def torque_injection_log(sim_log) -> Path:
    return sim_log("torque-injection", rig="sim-direct", **SHORT["torque-injection"])


#: tests of a minute or more (each runs a page of the docs as written): started first, so that the
#: two workers share the rest of the suite beside them instead of waiting on them at the end
LONG_FIRST = ("test_tutorials.py::test_page_runs_as_written",)


#: the fixtures that run procedures on the simulated rig
SIM_FIXTURES = frozenset({"_sim_logs", "sim_run", "sim_log", "preload_log", "sine_sweep_log", "step_log",
                          "freq_response_log", "torque_injection_log"})
UNIT = Path(__file__).resolve().parent / "unit"


def pytest_collection_modifyitems(session, config, items):
    for it in items:
        uses = SIM_FIXTURES.intersection(it.fixturenames) if isinstance(it, pytest.Function) else ()
        if uses and it.path.is_relative_to(UNIT):
            name = min(uses, key=lambda n: (n.startswith("_"), n))  # the one the test asked for
            raise pytest.UsageError(f"{it.nodeid} runs a procedure on the simulated rig (fixture {name}): "
                                    "it belongs in tests/sim")
    items.sort(key=lambda it: not any(s in it.nodeid for s in LONG_FIRST))  # stable: the rest keep their order
