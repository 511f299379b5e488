"""Errors shared across the package."""


class CommandError(RuntimeError):
    """A user-facing failure of a command: printed without a traceback, exit status 2."""
