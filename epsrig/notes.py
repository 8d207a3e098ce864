"""Notes about odd inputs (a log cut short by a crash, a footer missing), said on stderr by the
reader that finds them, so every command that reads a log says them without code of its own, once
per command however often the command opens the file (`begin` starts a command)."""

from __future__ import annotations

import sys

_told: set[str] = set()


def begin() -> None:
    """A new command starts: every note may be said again (the CLI calls this for each command)."""
    _told.clear()


def tell(note: str) -> None:
    """Print ``epsrig: note: <note>`` on stderr (each LogReader says its notes when it opens)."""
    _told.add(note)
    print(f"epsrig: note: {note}", file=sys.stderr, flush=True)


def tell_once(note: str) -> None:
    """tell(note) unless this process has said it already: for a command that repeats the notes it
    got back from a reader together with its own."""
    if note not in _told:
        tell(note)


def forget() -> None:
    """A new command starts (the CLI's `main`): notes said by an earlier one in this process are
    said again when they come up."""
    _told.clear()
