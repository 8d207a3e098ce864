"""The errors a user sees: one line each, no traceback.

`EpsrigError` is the base; its kinds say *what* went wrong, so that a caller can tell a bad input
from a run that a fault ended without parsing the message. Which process exit code a kind gets is
the command line's business (`epsrig.cli.EXIT_CODES`), not the library's.
"""


class EpsrigError(Exception):
    """A user-facing error: bad input, a missing signal, a rig fault.

    The message is one line that names the file, key, column or signal concerned."""


class InputError(EpsrigError):
    """A file, option or parameter the user gave cannot be used (the message names which)."""


class RigFault(EpsrigError):
    """A fault ended a run: the rig went to its safe state and the log is closed with the reason."""


class TimingError(EpsrigError):
    """A realtime run completed, but its ticks were late and strict timing was asked for."""


class Interrupted(EpsrigError):
    """A run was aborted by a signal (`signal`: its name, "SIGINT" or "SIGTERM"); the rig went to
    its safe state and the log is closed."""

    def __init__(self, message: str, signal: str):
        super().__init__(message)
        self.signal = signal
