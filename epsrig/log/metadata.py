"""Run metadata values: JSON strings in MCAP Metadata records, and the provenance the writer adds
(epsrig version, git commit, start time)."""

from __future__ import annotations

import datetime as _dt
import json
import subprocess
from pathlib import Path
from typing import Any

from epsrig.jsonable import json_values


def dumps(o: Any) -> str:
    """A metadata value or event payload as strict JSON (arrays as lists, NaN as null)."""
    return json.dumps(json_values(o), default=str, allow_nan=False)


def loads(v: str) -> Any:
    """A metadata value back (the string itself when it is not JSON)."""
    try:
        return json.loads(v)
    except ValueError:
        return v


_GIT_COMMIT: str | None = None


def git_commit() -> str:
    """The epsrig source tree's git commit ('' when unknown, e.g. installed from a wheel); computed
    once per process. Only a checkout whose top folder holds the package: git would otherwise walk
    up from site-packages and report the commit of whatever repository the venv sits in."""
    global _GIT_COMMIT
    if _GIT_COMMIT is None:
        root = Path(__file__).resolve().parents[2]
        if not (root / ".git").exists():
            _GIT_COMMIT = ""
            return _GIT_COMMIT
        try:
            out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                 text=True, timeout=5)
            _GIT_COMMIT = out.stdout.strip() if out.returncode == 0 else ""
        except (OSError, subprocess.SubprocessError):
            _GIT_COMMIT = ""
    return _GIT_COMMIT


def utc_now() -> str:
    """Now as ISO 8601 UTC with milliseconds, ``...Z``."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def version() -> str:
    import epsrig

    return epsrig.__version__
