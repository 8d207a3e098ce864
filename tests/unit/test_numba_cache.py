"""A compiled kernel holds the code of the kernels it calls from other files, so its on-disk cache
must be invalidated when any of those files changes (an updated package must never run a stale
compiled estimator or plant). The binding uses numba's cache internals: this test notices if they
change."""

from __future__ import annotations

import os

import estimator.core as core
import rig.sim.plant as plant


def _stamp(folder: str, names) -> tuple:
    out = []
    for n in names:
        st = os.stat(os.path.join(folder, n))
        out += [st.st_mtime, st.st_size]
    return tuple(out)


def test_estimator_step_cache_follows_the_friction_kernels():
    here = os.path.dirname(core.__file__)
    assert core._step._cache._cache_file._source_stamp == _stamp(here, ("core.py", "friction.py", "layout.py"))


def test_plant_cache_follows_every_inlined_file():
    here = os.path.dirname(plant.__file__)
    files = ("plant.py", "plant_layout.py", "lugre.py", "effects.py", "sensors.py", "mismatch.py", "offform.py")
    assert plant._advance._cache._cache_file._source_stamp == _stamp(here, files)
