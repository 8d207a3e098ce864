"""A lab folder: editable copies of the config shipped with epsrig and a README saying what is
there; run from the folder, its ./config/ is looked up before the shipped defaults, file by file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import epsrig
from epsrig.config import default_config_dir
from epsrig.errors import EpsrigError

README = """\
epsrig lab folder
=================

Run epsrig from this folder (cd here first). Then:

  config/      editable copies of the config shipped with epsrig {version}:
                 rig.sim.toml, rig.sim-direct.toml   the simulated rig (its [sim] table: the true physics)
                 rig.lab.toml                        the real rig: CAN buses, node ids, serial port, limits
                 eps.toml                            the EPS model parameters (--params eps)
                 procedures/NAME.toml                defaults of `epsrig run NAME`
                 *.dbc, *.eds                        the ECU's frames, the drives' object dictionaries
  logs/        created by the first run: `epsrig run` writes its MCAP logs here

Config files are looked up file by file, the first found wins:
  1. --config DIR               (epsrig --config DIR COMMAND ...)
  2. $EPSRIG_CONFIG_DIR
  3. ./config of the working directory (this folder's config/)
  4. the config shipped with epsrig
so a file you delete here falls back to the shipped one. Logs go to --out/--log, else
$EPSRIG_LOGS_DIR, else ./logs.

First steps:
  epsrig check --rig sim          which devices of the (simulated) rig answer
  epsrig run sine-sweep           a run; prints the path of its log
  epsrig --help                   every command
"""



@dataclass
class LabFolder:
    """What `init_lab` wrote: `files` in all (the config's `config_files` and README.txt), of which
    `overwritten` were there before."""

    path: Path
    files: int
    config_files: int
    overwritten: int

    def lines(self) -> list[str]:
        return [f"wrote {self.files} files to {self.path}: config/ ({self.config_files} files), README.txt"
                + (f" ({self.overwritten} overwritten)" if self.overwritten else ""),
                f"next: cd {self.path} && epsrig check --rig sim"]


def shipped_files(root: Path) -> list[Path]:
    """The data files of the shipped config, relative to its folder (its package code left out)."""
    return sorted(f.relative_to(root) for f in root.rglob("*")
                  if f.is_file() and f.suffix not in (".py", ".pyc") and "__pycache__" not in f.parts)


def init_lab(folder: str | Path, force: bool = False) -> LabFolder:
    """`epsrig init DIR`: DIR/config/ with a copy of every shipped config file and DIR/README.txt;
    files already there are an error unless `force` (then overwritten)."""
    lab = Path(folder)
    if lab.exists() and not lab.is_dir():
        raise EpsrigError(f"{lab}: is a file, not a folder")
    src = default_config_dir()
    names = shipped_files(src)
    if not names:
        raise EpsrigError(f"{src}: the shipped config has no files (a broken install?)")
    targets = [(src / n, lab / "config" / n) for n in names] + [(None, lab / "README.txt")]
    there = [dst for _s, dst in targets if dst.exists()]
    if there and not force:
        more = f" and {len(there) - 1} more" if len(there) > 1 else ""
        raise EpsrigError(f"{there[0]}: exists{more}; nothing written (--force overwrites)")
    try:
        for s, dst in targets:
            dst.parent.mkdir(parents=True, exist_ok=True)
            if s is None:
                dst.write_text(README.format(version=epsrig.__version__))
            else:
                dst.write_bytes(s.read_bytes())
    except OSError as e:
        raise EpsrigError(f"{e.filename or lab}: cannot write ({e.strerror or e})") from None
    return LabFolder(lab, len(targets), len(names), len(there))
