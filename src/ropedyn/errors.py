"""Errors shared across the package."""


class CommandError(RuntimeError):
    """A user-facing failure of a command: printed without a traceback, exit status 2."""


class Note(UserWarning):
    """Something a user should know that does not stop the work (a config.json that disagrees
    with its checkpoint, ...). Library code warns with it; commands print it as one line,
    `ropedyn COMMAND: note: MESSAGE`, on stderr."""
