"""The ``posemeter`` command line: the parser tree and the dispatcher.

Exit codes (contract): 0 success; 2 bad input, with one line
``posemeter: error: <file>[:<line>]: <message>`` on stderr and no traceback; 1 any
other failure (a bug: the traceback is printed).

This module knows the core's commands (:data:`CORE_COMMANDS`).  The full command set
(with ``acquire`` from ``devices`` and ``gui`` from ``app``) is composed one layer up, in
:mod:`app.cli`, the installed ``posemeter`` script; ``python -m core.cli.main`` runs the
core's commands alone.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from typing import Sequence

import core
from core.cli import far, near, segmented, session, simulate, system_a
from core.cli.registry import Command
from core.io.errors import InputError

#: the core's commands, in the order they appear in ``--help``
CORE_COMMANDS: tuple[Command, ...] = (*system_a.COMMANDS, *far.COMMANDS, *near.COMMANDS,
                                      *segmented.COMMANDS, *simulate.COMMANDS, *session.COMMANDS)

GROUP_HELP = {
    "calibrate": "calibrate cameras (plane: wall camera; linecams: line-scan cameras)",
    "map": "map image points to a plane",
    "simulate": "write a complete simulated input set and its truth",
    "detect": "detect features (peaks in line signals, blobs and laser spots in images)",
    "measure": "run a whole measuring chain from raw observations",
    "demo": "run a complete simulated session end to end and print the paper's tables",
}


def build_parser(commands: Sequence[Command] = CORE_COMMANDS) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="posemeter",
        description="posemeter: pose metrology with cameras and cooperative targets.")
    parser.add_argument("--version", action="version", version=f"posemeter {core.__version__}")
    top = parser.add_subparsers(dest="command", metavar="COMMAND")
    top.required = True
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {(): top}
    for cmd in commands:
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


def main(argv: Sequence[str] | None = None, commands: Sequence[Command] = CORE_COMMANDS) -> int:
    """Parse ``argv`` against ``commands``, run the chosen one, return the exit code."""
    parser = build_parser(commands)
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            # no library message reaches stderr: a numerical warning (overflow, invalid
            # value, all-NaN slice) means the input is out of range -> the one error line
            warnings.simplefilter("ignore")
            warnings.simplefilter("error", RuntimeWarning)
            code = int(args._run(args) or 0)
        sys.stdout.flush()   # a closed pipe shows here, inside the handler below
        return code
    except InputError as exc:
        msg = " ".join(str(exc).split())  # exactly one line
        print(f"posemeter: error: {msg}", file=sys.stderr)
        return 2
    except RuntimeWarning as exc:
        where = ", ".join(_input_files(args)) or "input"
        print(f"posemeter: error: {where}: the values drive the computation out of range "
              f"(numpy: {' '.join(str(exc).split())}); values of a plausible size are needed",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("posemeter: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`posemeter report ... | head`): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _input_files(args: argparse.Namespace) -> list[str]:
    """The command's arguments that name existing files (for an error without a file)."""
    out = []
    for k, v in vars(args).items():
        if k in ("output", "_run"):
            continue
        for x in (v if isinstance(v, (list, tuple)) else [v]):
            if isinstance(x, str) and os.path.isfile(x):
                out.append(x)
    return out


#: commands of the layers above the core (composed in :mod:`app.cli`)
UPPER_COMMANDS = ("acquire", "gui")


def main_exit() -> None:
    """``sys.exit(main())`` with the core's commands alone (``python -m core.cli.main``).

    A ``posemeter`` script installed before the entry point moved to :mod:`app.cli`
    still calls this; for the upper layers' commands it says how to get them."""
    if len(sys.argv) > 1 and sys.argv[1] in UPPER_COMMANDS:
        print(f"posemeter: error: {sys.argv[1]!r} is not a core command; run `python -m app.cli "
              f"{sys.argv[1]} ...` or reinstall posemeter (the script now calls app.cli)",
              file=sys.stderr)
        sys.exit(2)
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    main_exit()
