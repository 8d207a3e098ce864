"""Where a command that takes several logs writes one output per log (`estimate --out`, `export --out`).

With one log, OUT is the output file itself (a folder or a ``{stem}`` pattern work too). With
several logs, OUT is a folder (one that exists, or a name ending in ``/``) that gets
``<stem><suffix>`` for each log, or a pattern with ``{stem}`` (the log's file name without its
suffix), e.g. ``csv/{stem}.csv``. Two logs that would write one file are an error, and so is an
output that would overwrite an input log.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from epsrig.errors import EpsrigError

STEM = "{stem}"


def _is_folder(out: str) -> bool:
    return out.endswith(("/", "\\")) or Path(out).is_dir()


def per_log_outputs(logs: Sequence[str], out: str | None, suffix: str, example: str) -> list[Path | None]:
    """The output path of each of `logs` for the option value `out` (None: no output files).
    `suffix`: what a folder's files end in (".csv"); `example`: a pattern for the error message."""
    if out is None:
        return [None] * len(logs)
    if STEM in out:
        paths = [Path(out.replace(STEM, Path(lg).stem)) for lg in logs]
    elif _is_folder(out):
        paths = [Path(out) / f"{Path(lg).stem}{suffix}" for lg in logs]
    elif len(logs) == 1:
        paths = [Path(out)]
    else:
        raise EpsrigError(f"--out {out}: {len(logs)} logs need an output folder (ending in '/') or a pattern "
                          f"with {STEM}, e.g. --out {example}")
    seen: dict[Path, str] = {}
    inputs = {Path(lg).resolve(): lg for lg in logs}
    for lg, p in zip(logs, paths, strict=True):
        key = p.resolve()
        if key in seen:
            raise EpsrigError(f"--out {out}: {seen[key]} and {lg} would both write {p} (use a pattern with "
                              f"{STEM} in a folder per log, or give the logs other names)")
        if key in inputs:
            raise EpsrigError(f"--out {out}: the output {p} would overwrite the log {inputs[key]}")
        seen[key] = lg
    for p in paths:
        p.parent.mkdir(parents=True, exist_ok=True)
    return paths
