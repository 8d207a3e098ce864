"""Progress of long analysis on a terminal: a tqdm bar on stderr when stderr is a terminal, nothing
otherwise, so pipes, CI logs and `--json` documents stay as they are.

The analysis code (`identification`) takes a plain callable ``tick(what: str = "")`` and knows
nothing of bars; the CLI makes one with `bar` and hands it down.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm

Tick = Callable[..., None]


def on_terminal() -> bool:
    """stderr is a terminal (the one test of it for every bar: analysis and runs)."""
    return sys.stderr.isatty()


@contextmanager
def bar(desc: str, total: int | None = None, unit: str = "fit") -> Iterator[Tick]:
    """A `tick(what="")` that advances the bar by one and shows `what` beside it; the bar goes when
    the block ends (the result lines follow on a clean terminal)."""
    b = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True,
             disable=not on_terminal(), mininterval=0.2)

    def tick(what: str = "") -> None:
        if what:
            b.set_postfix_str(what, refresh=False)
        b.update(1)

    try:
        yield tick
    finally:
        b.close()
