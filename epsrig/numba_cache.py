"""numba's on-disk cache of a compiled function is keyed on its own file's (mtime, size) only, but a
compiled kernel also holds the code of every kernel it calls from other files (the simulated plant's
sub-step inlines the lugre, effects, sensors and mismatch kernels; the estimator's step the friction
kernels). Editing one of those files (an update of the package) would leave a stale compiled kernel
that silently runs the old physics. `bind_cache_to_sources` keys the cache of the given dispatchers
on all the files instead."""

from __future__ import annotations

import os


def bind_cache_to_sources(dispatchers, files, here: str) -> None:
    """Key each dispatcher's cache on the (mtime, size) of every file in `files` (names relative to
    the folder `here`). Uses numba's cache internals (numba has no public hook for this); a test
    notices when they change."""
    stamp = []
    for name in files:
        st = os.stat(os.path.join(here, name))
        stamp += [st.st_mtime, st.st_size]
    for disp in dispatchers:
        try:
            disp._cache._cache_file._source_stamp = tuple(stamp)
        except AttributeError:
            pass
