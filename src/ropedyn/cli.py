"""The `ropedyn` command line: a table of subcommands, each living beside the code it drives.

Every subcommand module defines `add_arguments(parser)` and `run(args) -> int`. Modules are
imported only when their command runs, so `ropedyn --help` stays fast and nothing heavy
happens at import time.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Defined outside this module so that `python -m ropedyn.cli` (which imports this file twice,
# once as __main__) and the commands agree on one class.
from ropedyn.errors import CommandError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("ropedyn.sim.collect", "simulate pick-and-drag episodes into an HDF5 dataset"),
    "info": ("ropedyn.data.info", "summarise an HDF5 rope dataset"),
    "import-reference": ("ropedyn.data.reference", "import the reference dataset layout"),
    "model-summary": ("ropedyn.models.summary", "parameter counts and FLOPs of a model"),
    "train": ("ropedyn.training.command", "train a model on a dataset"),
    "predict": ("ropedyn.evaluation.predict", "draw one multi-step rollout beside the truth"),
    "evaluate": ("ropedyn.evaluation.command", "multi-step prediction metrics of trained runs"),
    "plan": ("ropedyn.planning.command", "CEM planning trials (paper Table I, closed loop)"),
    "demo": ("ropedyn.experiments.demo", "a small end-to-end run on built-in defaults"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ropedyn", description=__doc__.splitlines()[0])
    from ropedyn import __version__

    parser.add_argument("--version", action="version", version=f"ropedyn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == command:  # only the chosen command's module is imported
            importlib.import_module(module).add_arguments(p)
    return parser


__all__ = ["COMMANDS", "CommandError", "build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 1
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except (CommandError, FileNotFoundError, ValueError) as err:
        print(f"ropedyn {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
