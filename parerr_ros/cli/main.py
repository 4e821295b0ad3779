"""Entry point of the ``parerr`` command: the parser and the command table.

Each command module contributes its sub-parsers through ``add_commands(commands)``, which returns
the functions it registers by name; nothing is registered behind the table's back. Commands that
need ROS 2 or MCAP import them inside the command, so the offline ones start fast.

Interfaces are SI (m, rad); human-readable output shows µm and degrees, labelled.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
from collections.abc import Callable

from ..accuracy import DesignError
from . import demo, log_commands, node_commands, offline, path_command, study_command

Command = Callable[[argparse.Namespace, argparse.ArgumentParser], int]

#: Modules whose ``add_commands`` builds the sub-parsers, in ``--help`` order. They import
#: only what building their parsers needs; numerical, plotting, ROS, MCAP and Dask modules are
#: imported inside the commands.
COMMAND_MODULES = (offline, path_command, study_command, node_commands, log_commands, demo)


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Command]]:
    """The ``parerr`` parser and its command table (name -> function)."""
    parser = argparse.ArgumentParser(
        prog="parerr",
        description="Exact local maximum position/orientation errors of 3-DOF planar parallel "
        "robots under bounded active-joint errors (Briot & Bonev). SI units on every interface "
        "(m, rad); human output in µm and degrees.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    table: dict[str, Command] = {}
    for module in COMMAND_MODULES:
        table.update(module.add_commands(commands))
    return parser, table


def main(argv: list[str] | None = None) -> int:
    """Run one ``parerr`` command; returns its exit code (2 = bad input)."""
    parser, table = build_parser()
    args = parser.parse_args(argv)
    try:
        return table[args.command](args, parser)
    except DesignError as error:
        print(f"parerr: {error}", file=sys.stderr)
        return 2
    except ValueError as error:  # the core's refusals of bad arguments, e.g. a huge grid
        print(f"parerr: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


#: Exit status when the reader of stdout went away (``parerr ... | head``): 128 + SIGPIPE,
#: what a shell reports for a command that SIGPIPE ended.
EXIT_BROKEN_PIPE = 141


def run() -> None:
    """The console script: :func:`main`, then exit with its code."""
    try:
        code = main()
        sys.stdout.flush()  # inside the try: a closed pipe shows here at the latest
    except BrokenPipeError:
        # The reader stopped reading (head, less quit): not an error of ours. Point stdout at
        # /dev/null so the interpreter's own flush at exit cannot raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        code = EXIT_BROKEN_PIPE
    # The interpreter's last garbage collection at exit walks every object still alive
    # (numba's type registries alone: 0.2-0.5 s after a map, measured); the command's outputs
    # are written and closed by now, so leave them out of it.
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    run()
