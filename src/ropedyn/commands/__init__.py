"""The commands of `ropedyn`, one module each, all of them thin.

Each module defines `add_arguments(parser)` and `run(args) -> int`: it parses its flags, calls
library functions and turns library errors into its exit message (`CommandError`). The table
of commands is `ropedyn.cli.COMMANDS`; shared flags are defined once, in `options.py`. Library
code never imports this package.
"""
