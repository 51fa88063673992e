"""The installed ``posemeter`` command: the core's commands, ``acquire`` (devices) and
``gui`` (this application), composed here, in the top layer, by explicit imports.

Importing this module loads no Qt: ``gui`` imports :mod:`app.main` only when it runs.
``python -m app.cli ...`` is the same as ``posemeter ...``.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from core.cli.main import CORE_COMMANDS
from core.cli.main import main as core_main
from core.cli.registry import Command
from devices import cli as devices_cli


def _add_gui(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", help="rig configuration file (default: the simulated rig)")


def _run_gui(args: argparse.Namespace) -> int:
    from app import main as app_main

    return int(app_main.main(rig=args.rig) or 0)


#: every command of ``posemeter``, in the order they appear in ``--help``
COMMANDS: tuple[Command, ...] = (
    *CORE_COMMANDS, *devices_cli.COMMANDS,
    Command(("gui",), "start the application (simulated rig when no hardware)", _add_gui,
            _run_gui),
)


def main(argv: Sequence[str] | None = None) -> int:
    """``posemeter`` with every command; returns the exit code."""
    if "POSEMETER_ACQUISITION_WORKER" in os.environ:     # a bundle's acquisition worker
        from app.worker import run_from_environment
        code = run_from_environment()
        if code is not None:
            return code
    return core_main(argv, COMMANDS)


def main_exit() -> None:
    """Console-script entry point (``[project.scripts] posemeter``)."""
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    main_exit()
