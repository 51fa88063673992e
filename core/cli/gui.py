"""``posemeter gui``: start the Qt application (imported only when asked for)."""

from __future__ import annotations

import argparse
import importlib

from core.cli.registry import Command
from core.io.errors import InputError


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", help="rig configuration file (default: the simulated rig)")


def _run(args: argparse.Namespace) -> int:
    try:
        app_main = importlib.import_module("app.main")
    except ModuleNotFoundError as exc:
        if exc.name in ("app.main", "app"):
            raise InputError("the GUI is not part of this build yet") from None
        raise
    return int(app_main.main(rig=args.rig) or 0)


COMMANDS = [Command(("gui",), "start the application (simulated rig when no hardware)", _add, _run)]
