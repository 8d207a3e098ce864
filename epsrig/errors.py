"""The one exception type that the CLI turns into a one-line message and a non-zero exit."""


class EpsrigError(Exception):
    """A user-facing error: bad input, a missing signal, a rig fault.

    The message is one line that names the file, key, column or signal concerned.
    `exit_code` lets faults (e.g. a rig fault ending a run) exit differently from bad input.
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code
