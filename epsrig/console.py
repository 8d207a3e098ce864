"""What a command writes: one JSON document on stdout, human text on stderr.

Below the CLI and the application layer, so that both (and a command module) write the same way
without importing each other; `say` is also the default sink of the notes an application call
says while it runs, so a notebook shows them as the command line does.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from epsrig.jsonable import json_values


def emit_json(doc: Any) -> None:
    """Print one JSON document on stdout: the one encoder of the CLI (NaN/inf print as null)."""

    def default(o: Any) -> Any:
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    json.dump(json_values(doc), sys.stdout, default=default, indent=1, allow_nan=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def say(*parts: Any) -> None:
    """Human-readable text for the user: always stderr, so that stdout stays machine-readable."""
    print(*parts, file=sys.stderr, flush=True)

