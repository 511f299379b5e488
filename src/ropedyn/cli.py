"""The `ropedyn` command line: a table of subcommands, one module each in `ropedyn.commands`.

Every subcommand module defines `add_arguments(parser)` and `run(args) -> int`. Modules are
imported only when their command runs, so `ropedyn --help` stays fast and nothing heavy
happens at import time.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import select
import signal
import sys
import threading
import warnings
from collections.abc import Iterator

# Defined outside this module so that `python -m ropedyn.cli` (which imports this file twice,
# once as __main__) and the commands agree on one class.
from ropedyn.atomic import DISK_FULL
from ropedyn.errors import CommandError, Note

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "ropedyn.commands.simulate",
        "simulate pick-and-drag episodes into an HDF5 dataset",
    ),
    "info": ("ropedyn.commands.info", "summarise an HDF5 rope dataset"),
    "import-reference": (
        "ropedyn.commands.import_reference",
        "import the reference dataset layout",
    ),
    "model-summary": ("ropedyn.commands.model_summary", "parameter counts and FLOPs of a model"),
    "train": ("ropedyn.commands.train", "train a model on a dataset"),
    "predict": ("ropedyn.commands.predict", "draw one multi-step rollout beside the truth"),
    "calibrate": ("ropedyn.commands.calibrate", "choose a run's mask threshold on validation data"),
    "evaluate": ("ropedyn.commands.evaluate", "multi-step prediction metrics of trained runs"),
    "plan": ("ropedyn.commands.plan", "CEM planning trials (paper Table I, closed loop)"),
    "demo": ("ropedyn.commands.demo", "a small end-to-end run on built-in defaults"),
    "sweep": ("ropedyn.commands.sweep", "train and evaluate a grid of configs, locally or on Ray"),
    "reproduce": (
        "ropedyn.commands.reproduce",
        "the paper's study end to end: data, every model, ablations, report",
    ),
}


DESCRIPTION = (
    "Learn how a rope moves from 50 x 50 binary masks of it, and plan the pick-and-drag "
    "actions that bring it to a goal shape: simulate rope data in MuJoCo, train a dynamics "
    "model, evaluate its multi-step predictions beside the copy baseline, and plan with the "
    "cross-entropy method in closed loop."
)
EPILOG = (
    "Run 'ropedyn COMMAND --help' for a command's options and their defaults. "
    "'ropedyn demo' runs the shipped models end to end in a few minutes."
)


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Adds "(default: VALUE)" to an option's help where the default says something: not for
    on/off switches, unset (None) or empty defaults, nor where the help already names its
    default in its own words."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_ = action.help
        if not help_ or help_ is argparse.SUPPRESS or "default" in help_.lower():
            return help_
        shown = _shown_default(action)
        if shown is None:
            return help_
        return f"{help_} (default: {shown.replace('%', '%%')})"


def _shown_default(action: argparse.Action) -> str | None:
    """The default of `action` as its help shows it, or None when there is nothing to show."""
    default = action.default
    if default is None or default is argparse.SUPPRESS or isinstance(default, bool):
        return None
    if not action.option_strings and action.nargs not in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
        return None  # a required positional argument has no default
    if isinstance(default, (list, tuple)):
        return " ".join(str(v) for v in default) if default else None
    return str(default)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ropedyn",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=DefaultsHelpFormatter,
    )
    from ropedyn import __version__

    parser.add_argument("--version", action="version", version=f"ropedyn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(
            name, help=help_, description=help_, formatter_class=DefaultsHelpFormatter
        )
        if name == command:  # only the chosen command's module is imported
            importlib.import_module(module).add_arguments(p)
    return parser


__all__ = ["COMMANDS", "CommandError", "DefaultsHelpFormatter", "build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status.

    0 success, 2 an error (one line on stderr, no traceback), 130 Ctrl-C (interrupted
    simulation and training resume when the same command runs again), 1 stdout closed early
    (`ropedyn info F | head -1`: the rest of the output is dropped quietly)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    for arg in argv:
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:  # bytes the terminal could not decode (surrogate escapes)
            try:  # the bytes as given on the command line
                shown = arg.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
            except UnicodeEncodeError:
                shown = arg.encode("utf-8", "backslashreplace").decode()
            print(
                f"ropedyn: error: argument '{shown}' is not valid UTF-8; ropedyn records the "
                "paths it is given in its JSON files, so names must be UTF-8",
                file=sys.stderr,
            )
            return 2
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 1
    name = f"ropedyn {args.command}"
    try:
        module = importlib.import_module(COMMANDS[args.command][0])
        with _notes_as_lines(name), _sigterm_as_interrupt():
            status = int(module.run(args) or 0)
        sys.stdout.flush()  # a closed pipe fails here, not at exit with a traceback
        return status
    except Terminated:
        print(f"{name}: terminated (SIGTERM); rerun the same command to resume", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"{name}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except BrokenPipeError:
        if not _stdout_closed():
            raise
        # Python flushes stdout once more at exit: point it at devnull so that is quiet too.
        with contextlib.suppress(AttributeError, OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        return 1
    except (CommandError, FileNotFoundError, ValueError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        if err.errno in DISK_FULL:
            where = f" while writing {err.filename}" if err.filename else ""
            full = os.strerror(err.errno).lower()
            hint = "free some space and rerun the same command"
            print(f"{name}: error: {full}{where}; {hint}", file=sys.stderr)
        elif err.filename is not None or err.errno is not None:
            # a path that cannot be used as given: read-only, too long, no permission, ...
            what = err.strerror or str(err)
            if err.filename is not None:
                what += f": {err.filename}"
            if err.filename2 is not None:
                what += f" -> {err.filename2}"
            print(f"{name}: error: {what}", file=sys.stderr)
        else:
            raise
        return 2


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt, so that the same
    clean-up runs (temporary files removed, worker pools stopped) and the work resumes."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM handled like Ctrl-C while a command runs (main thread only: elsewhere Python
    allows no handler), the previous handler restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _notes_as_lines(name: str) -> Iterator[None]:
    """Print the library's `Note` warnings as `NAME: note: MESSAGE` on stderr, every time;
    other warnings are shown as Python shows them."""
    with warnings.catch_warnings():  # restores the filters and showwarning afterwards
        warnings.simplefilter("always", Note)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, Note):
                print(f"{name}: note: {message}", file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (so a BrokenPipeError was stdout's)."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll() or no file descriptor: assume so
        return True


if __name__ == "__main__":
    sys.exit(main())
