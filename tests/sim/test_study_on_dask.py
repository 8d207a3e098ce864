"""A diagnosis study run as Dask tasks on a 2-worker local cluster decides exactly what the serial
run decides, case by case and in the same order: the scale-out changes where the cases run, not
what they find."""

from __future__ import annotations

from benchmarks.bench_diagnose_study import study, without_times
from epsrig.scale import local_cluster

WORLD = "variant:friction_truth"


def test_a_small_study_on_two_workers_equals_the_serial_one(tmp_path):
    serial = without_times(study(tmp_path, 2, WORLD, workers=1, short=True))  # the tests' short pair of runs
    with local_cluster(2) as cluster:  # the logs the serial run made: the workers only decide
        dask = without_times(study(tmp_path, 2, WORLD, existing=True, scheduler=cluster.scheduler_address,
                                   short=True))
    assert [len(r["runs"]) for r in serial.values()] == [2], serial
    assert dask == serial
