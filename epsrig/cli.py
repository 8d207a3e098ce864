"""The `epsrig` command line.

Each sub-command lives in its own module in `epsrig/commands/` with a function
`add_parser(subparsers)` that registers it and sets `func=handler` on its parser; `handler(args)`
returns the exit code (0 = success). Commands are discovered, so adding one touches no shared file.

Conventions (docs/DEVELOPING.md): `--help` everywhere; `--json` prints one JSON document on stdout;
human text, progress and warnings go to stderr; on bad input or a fault a non-zero exit with one
line on stderr and no traceback (EPSRIG_DEBUG=1 shows it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys
from pathlib import Path

import epsrig
from epsrig import notes
from epsrig.console import emit_json, say  # noqa: F401 - the commands' writers, re-exported
from epsrig.errors import EpsrigError, InputError, Interrupted, RigFault, TimingError

#: the process exit code of each kind of error (its most specific kind listed counts)
EXIT_CODES: dict[type[EpsrigError], int] = {EpsrigError: 2, InputError: 2, RigFault: 3, TimingError: 4}
SIGNAL_EXIT = 128  # a run a signal aborted exits as a shell reports a process the signal ended: 128 + its number
INTERNAL_EXIT = 70  # EX_SOFTWARE (sysexits.h): an exception that is not an EpsrigError, a bug


def exit_code(error: EpsrigError | None) -> int:
    """The exit code of a command that ended with `error` (0 for None)."""
    if error is None:
        return 0
    if isinstance(error, Interrupted):
        return SIGNAL_EXIT + signal.Signals[error.signal].value
    return next(EXIT_CODES[kind] for kind in type(error).__mro__ if kind in EXIT_CODES)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as argparse does, without the usage dump
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="epsrig", description="EPS test-rig software: run procedures, log to MCAP, "
                     "fit the friction model, estimate rack force, diagnose the model.")
    parser.add_argument("--version", action="version", version=f"epsrig {epsrig.__version__}")
    parser.add_argument("--config", metavar="DIR", help="config folder looked in first, file by file "
                        "(then $EPSRIG_CONFIG_DIR, ./config, the config shipped with epsrig)")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=_Parser)
    import epsrig.commands as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"epsrig.commands.{info.name}")
        module.add_parser(sub)
    return parser


#: BLAS/OpenMP thread pools of one thread unless the user set them: the fits and the diagnosis solve
#: many small least-squares problems, where a second BLAS thread costs more than it brings. Measured
#: with `epsrig diagnose` on two logs (2 cores): 23.6 s wall and 20.7 s CPU with one thread against
#: 26.9 s and 40.1 s with the default two; two diagnoses side by side 22.6 s against 41.7 s.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> None:
    """Set each of BLAS_THREADS to 1 unless it is set; effective before numpy is first imported (the
    command line imports it only once a command runs), and inherited by the processes it starts."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")


def main(argv: list[str] | None = None) -> int:
    single_threaded_blas()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help(sys.stderr)
        return 2
    notes.begin()
    try:
        use_config_option(args.config)
        code = args.func(args)
        return int(code or 0)
    except EpsrigError as e:
        print(f"epsrig: error: {e}", file=sys.stderr)
        return exit_code(e)
    except KeyboardInterrupt:
        print("epsrig: interrupted", file=sys.stderr)
        return SIGNAL_EXIT + signal.SIGINT
    except BrokenPipeError:
        return 0
    except Exception as e:  # noqa: BLE001 - the contract: no traceback on the console
        if os.environ.get("EPSRIG_DEBUG"):
            raise
        print(f"epsrig: internal error: {type(e).__name__}: {e} (EPSRIG_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return INTERNAL_EXIT
    finally:
        use_config_option(None)  # main() runs in-process in tests: one call's --config ends with it


def use_config_option(folder: str | None) -> None:
    """`--config DIR`: first in the config lookup; a folder that is not there stops at once."""
    from epsrig.config import set_config_option  # pydantic: imported only once a command runs

    if folder is not None and not Path(folder).is_dir():
        raise EpsrigError(f"--config {folder}: no such folder")
    set_config_option(folder)


if __name__ == "__main__":
    sys.exit(main())
