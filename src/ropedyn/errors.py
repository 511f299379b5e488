"""Errors shared across the package."""


class CommandError(RuntimeError):
    """A user-facing failure of a command: printed without a traceback, exit status 2."""


class Note(UserWarning):
    """Something a user should know that does not stop the work (a config.json that disagrees
    with its checkpoint, ...). Library code warns with it; commands print it as one line,
    `ropedyn COMMAND: note: MESSAGE`, on stderr."""


class SettingError(ValueError):
    """A bad field of a library settings dataclass (DemoSettings, PlanStudy): `field` names it
    and `text` is the rest of the message, so str(err) == field + text in the library's words,
    and a command can say the same of its flag (`ropedyn.commands.options.as_flag`)."""

    def __init__(self, field: str, text: str) -> None:
        super().__init__(field + text)
        self.field, self.text = field, text
