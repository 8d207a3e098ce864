"""`epsrig init DIR`: a lab folder with editable copies of the config shipped with epsrig."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = """\
Writes DIR/config/ with a copy of every config file shipped with epsrig (rig, EPS params, procedure
defaults, DBC, EDS) and DIR/README.txt saying what is there. Run epsrig from DIR: its ./config/ is
looked up before the shipped defaults, file by file, so an edited file overrides just that file (a
file deleted from DIR/config/ falls back to the shipped one), and runs log to DIR/logs/. Existing
files are never overwritten unless --force.
"""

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


def add_parser(sub) -> None:
    p = sub.add_parser("init", help="write a lab folder with editable copies of the config",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", metavar="DIR", help="the lab folder (created when missing)")
    p.add_argument("--force", action="store_true", help="overwrite files that are already there")
    p.set_defaults(func=handler)


def shipped_files(root: Path) -> list[Path]:
    """The data files of the shipped config, relative to its folder (its package code left out)."""
    return sorted(f.relative_to(root) for f in root.rglob("*")
                  if f.is_file() and f.suffix not in (".py", ".pyc") and "__pycache__" not in f.parts)


def handler(args) -> int:
    import epsrig
    from epsrig.cli import say
    from epsrig.config import default_config_dir
    from epsrig.errors import EpsrigError

    lab = Path(args.dir)
    if lab.exists() and not lab.is_dir():
        raise EpsrigError(f"{lab}: is a file, not a folder")
    src = default_config_dir()
    names = shipped_files(src)
    if not names:
        raise EpsrigError(f"{src}: the shipped config has no files (a broken install?)")
    targets = [(src / n, lab / "config" / n) for n in names] + [(None, lab / "README.txt")]
    there = [dst for _s, dst in targets if dst.exists()]
    if there and not args.force:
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
    say(f"wrote {len(targets)} files to {lab}: config/ ({len(names)} files), README.txt"
        + (f" ({len(there)} overwritten)" if there else ""))
    say(f"next: cd {lab} && epsrig check --rig sim")
    return 0
