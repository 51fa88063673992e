"""How a command module declares its sub-commands."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Command:
    """One CLI command.

    ``path`` is the word sequence after ``posemeter`` (``("calibrate", "plane")``);
    ``add_arguments`` fills the sub-parser; ``run(args)`` does the work and returns
    the exit code (normally 0).  ``run`` raises :class:`core.io.errors.InputError` for
    bad input; the dispatcher formats it.
    """

    path: tuple[str, ...]
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None
