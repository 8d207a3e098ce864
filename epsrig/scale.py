"""Independent cases (one log's fit, one seed of a study) as Dask tasks, on this machine or a cluster.

`run_cases(fn, cases)` calls `fn(case)` for every case and returns the results in the order of
`cases`, as a serial loop would: each call is its own task, so a case's result does not depend
on which worker ran it or when. Where the tasks run:

- by default a `LocalCluster` started for the batch: one worker process per core (`workers`), one
  thread each (the fits are numpy/numba code that holds the GIL; Dask's nanny also sets
  OMP/MKL/OPENBLAS_NUM_THREADS=1 in the workers, so the cores are not oversubscribed), the
  dashboard on a free port (never a clash with another cluster), logs below ERROR silenced;
- `scheduler="tcp://HOST:8786"`: an existing cluster (`dask scheduler` + `dask worker` on many
  machines). Its workers need epsrig installed and the case inputs (log paths) readable under the
  same names, e.g. on a shared file system;
- in this process, one case after the other, when there is one case or one worker (no cluster is
  worth starting for that).

A case that raises does not stop the batch: its slot holds a `Failed` with the case's name and the
exception as one line. A bar on stderr shows the progress when stderr is a terminal
(`epsrig.progress`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from epsrig.errors import EpsrigError
from epsrig.progress import bar

#: how long to wait for `--scheduler ADDRESS` to answer before saying it does not
CONNECT_TIMEOUT_S = 10.0
_PENDING = object()


@dataclass(frozen=True)
class Failed:
    """A case that raised: `case` names it (a log path, a study case), `error` is one line."""

    case: str
    error: str

    def __str__(self) -> str:
        return f"{self.case}: {self.error}"


def one_line(e: BaseException) -> str:
    """The exception as one line: an EpsrigError's own message, anything else with its type."""
    msg = (str(e).strip().splitlines() or [""])[0]
    if isinstance(e, EpsrigError):
        return msg
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def _probe(scheduler: str, timeout: float) -> None:
    """Raise (OSError, ValueError) when a TCP scheduler address does not parse or does not accept a
    connection, before a Client starts its event-loop thread for it: an unreachable address then
    fails at once and leaves no loop behind."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    proto, loc = parse_address(scheduler)
    if proto not in ("tcp", "tls"):
        return  # another transport (inproc, ucx): the Client judges it
    host, port = parse_host_port(loc)
    socket.create_connection((host, int(port)), timeout=timeout).close()


@contextmanager
def client(scheduler: str | None = None, workers: int = 0,
           timeout: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """A `distributed.Client` on `scheduler` (an address), or on a LocalCluster of `workers`
    processes (0: one per core) that is shut down when the block ends. A scheduler that cannot be
    reached is an EpsrigError naming its address."""
    from distributed import Client

    if scheduler:
        try:
            _probe(scheduler, timeout)
            c = Client(scheduler, timeout=timeout)
        except (OSError, ValueError, TypeError) as e:
            raise EpsrigError(f"--scheduler {scheduler}: cannot connect ({one_line(e)})") from None
        try:
            yield c
        finally:
            c.close()
        return
    with local_cluster(workers) as cluster, Client(cluster) as c:
        yield c


@contextmanager
def local_cluster(workers: int = 0) -> Iterator[Any]:
    """A `distributed.LocalCluster` of `workers` processes (0: one per core), one thread each, the
    dashboard on a free port, its logs below ERROR silenced; closed when the block ends."""
    import dask.config
    from distributed import LocalCluster

    # Two of Dask's defaults cost the cases' CPU time, measured on a diagnose study: the workers'
    # profiler (it samples each task's stack every 10 ms) and MALLOC_TRIM_THRESHOLD_=65536 in the
    # workers' environment (freed numpy buffers go back to the system and fault in again: 400x the
    # page faults, a diagnose 1.6-1.9x slower). The thread limits stay: one BLAS thread per worker.
    env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()
           if k != "MALLOC_TRIM_THRESHOLD_"}
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ": env}), \
            LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                         dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        yield cluster


def run_cases(fn: Callable[[Any], Any], cases: Sequence, *, names: Sequence[str] | None = None,
              scheduler: str | None = None, workers: int = 0, desc: str = "cases", unit: str = "case",
              each: Callable[[int, Any], None] | None = None) -> list:
    """`[fn(c) for c in cases]`, each call a Dask task (see the module): results in the order of
    `cases`, a `Failed` in the slot of a case that raised. `names`: what a failure and the bar call
    each case (default `str(case)`); `workers`: processes of the local cluster (0: one per core;
    1: no cluster, this process); `scheduler`: the address of an existing cluster instead;
    `each(i, result)`: called in the order of `cases`, as soon as case i and all before it are done
    (a long study prints its lines as it goes, in the serial order)."""
    names = [str(c) for c in cases] if names is None else [str(n) for n in names]
    if len(names) != len(cases):
        raise ValueError(f"{len(names)} names for {len(cases)} cases")
    out: list = [_PENDING] * len(cases)
    shown = 0

    def settle(i: int, result) -> None:
        nonlocal shown
        out[i] = result
        tick(names[i])
        while shown < len(out) and out[shown] is not _PENDING:
            if each is not None:
                each(shown, out[shown])
            shown += 1

    with bar(desc, total=len(cases), unit=unit) as tick:
        if not scheduler and (workers == 1 or len(cases) <= 1):
            for i, c in enumerate(cases):
                settle(i, _call(fn, c, names[i]))
            return out
        from distributed import as_completed

        with client(scheduler, min(workers or os.cpu_count() or 1, len(cases))) as cl:
            # pure=False: equal inputs are still separate runs (a study may repeat a case on purpose)
            # the case's exception is caught on the worker (`_call`): one line back, no worker log
            # of it; what fails around the task (a worker killed) is caught here
            futs = [cl.submit(_call, fn, c, names[i], pure=False) for i, c in enumerate(cases)]
            index = {f.key: i for i, f in enumerate(futs)}
            for f in as_completed(futs):
                i = index[f.key]
                try:
                    result = f.result()
                except Exception as e:  # noqa: BLE001 - one case's failure is its slot, not the batch's
                    result = Failed(names[i], one_line(e))
                f.release()
                settle(i, result)
    return out


def _call(fn: Callable[[Any], Any], case, name: str):
    try:
        return fn(case)
    except Exception as e:  # noqa: BLE001 - as on a worker: the case fails, the batch goes on
        return Failed(name, one_line(e))
