"""Entry point of the ``posemeter`` command.

Exit codes (contract): 0 success; 2 bad input, with one line
``posemeter: error: <file>[:<line>]: <message>`` on stderr and no traceback; 1 any
other failure (a bug: the traceback is printed).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Sequence

import core
from core.cli.registry import Command
from core.io.errors import InputError

#: command modules, in the order their commands appear in ``--help``
MODULES = ("core.cli.system_a", "core.cli.far", "core.cli.near", "core.cli.session",
           "devices.cli", "core.cli.gui")

GROUP_HELP = {
    "calibrate": "calibrate cameras (plane: wall camera; linecams: line-scan cameras)",
    "map": "map image points to a plane",
    "simulate": "write a complete simulated input set and its truth",
    "detect": "detect features (peaks in line signals, blobs in images)",
    "measure": "run a whole measuring chain from raw observations",
    "demo": "run a complete simulated session end to end and print the paper's tables",
}


def _commands() -> list[Command]:
    cmds: list[Command] = []
    for name in MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that command group is not built yet
                continue
            raise
        cmds.extend(mod.COMMANDS)
    return cmds


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="posemeter",
        description="posemeter: pose metrology with cameras and cooperative targets.")
    parser.add_argument("--version", action="version", version=f"posemeter {core.__version__}")
    top = parser.add_subparsers(dest="command", metavar="COMMAND")
    top.required = True
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {(): top}
    for cmd in _commands():
        for depth in range(1, len(cmd.path)):
            prefix = cmd.path[:depth]
            if prefix not in groups:
                parent = groups[prefix[:-1]]
                word = prefix[-1]
                gp = parent.add_parser(word, help=GROUP_HELP.get(word, word),
                                       description=GROUP_HELP.get(word))
                sub = gp.add_subparsers(dest="_".join(prefix) + "_kind", metavar="KIND")
                sub.required = True
                groups[prefix] = sub
        p = groups[cmd.path[:-1]].add_parser(
            cmd.path[-1], help=cmd.help, description=cmd.description or cmd.help,
            formatter_class=argparse.RawDescriptionHelpFormatter)
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args._run(args) or 0)
        sys.stdout.flush()   # a closed pipe shows here, inside the handler below
        return code
    except InputError as exc:
        msg = " ".join(str(exc).split())  # exactly one line
        print(f"posemeter: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("posemeter: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`posemeter report ... | head`): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


def main_exit() -> None:
    """Console-script wrapper: ``sys.exit(main())``."""
    sys.exit(main())
