"""What every command shares: the warning line and the output-directory check."""

from __future__ import annotations

import sys
from pathlib import Path

from core.io.errors import InputError


def warn(msg: str) -> None:
    """One warning line on stderr (``posemeter: warning: ...``; the contract's form)."""
    print(f"posemeter: warning: {msg}", file=sys.stderr)


def output_dir(path) -> Path:
    """The output directory ``path``, created if needed; bad input (exit 2) when it exists
    and is not a directory, or cannot be created."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise InputError("exists and is not a directory; an output directory is needed", str(d))
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory ({exc.strerror})", str(d)) from None
    return d
