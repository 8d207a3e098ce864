"""numba's on-disk cache of a compiled function is keyed on its own file's (mtime, size) only, so editing
a file whose kernels are inlined into it (the plant's sub-step inlines lugre, effects, sensors and
mismatch kernels) would leave a stale compiled kernel. `bind_cache_to_sources` keys the cache of the
given dispatchers on all the files instead."""

from __future__ import annotations

import os


def bind_cache_to_sources(dispatchers, files, here: str | None = None) -> None:
    """Key each dispatcher's cache on the (mtime, size) of every file in `files` (names relative to
    `here`, default this package). Best effort: uses numba's cache internals and silently keeps
    numba's default if they change."""
    here = here or os.path.dirname(os.path.abspath(__file__))
    stamp = []
    for name in files:
        st = os.stat(os.path.join(here, name))
        stamp += [st.st_mtime, st.st_size]
    for disp in dispatchers:
        try:
            disp._cache._cache_file._source_stamp = tuple(stamp)
        except AttributeError:
            pass
