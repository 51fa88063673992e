"""Running a real command on a mutated input and judging the outcome (issue 10).

The judgement is the contract's: a command either fails with exit 2, exactly one line
``posemeter: error: ...`` on stderr and no output file (nor a temporary one) left, or
it succeeds and writes exactly what it writes for the unmutated input.  Never a
traceback (an exception escaping ``main``), never a line on stderr that is not
posemeter's own (a library's message, a Python warning).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from pathlib import Path

from app.cli import main


def run(argv: list[str], capfd) -> tuple[int, list[str], list[str]]:
    """``main(argv)`` in-process: ``(exit code, stderr lines, warning messages)``.

    Warnings are recorded (``always``) instead of printed, so one raised anywhere is
    seen even when Python would show it only once."""
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(argv)
    err = capfd.readouterr().err
    return code, [ln for ln in err.splitlines() if ln.strip()], [
        f"{w.category.__name__}: {w.message}" for w in caught]


def judge(code, err, caught, out: Path, baseline: bytes | None, inputs: set[str],
          workdir: Path) -> str:
    """Assert the contract; returns ``"error"`` or ``"same"`` (for hypothesis' events)."""
    assert not caught, f"library warnings: {caught}"
    assert all(ln.startswith("posemeter: ") for ln in err), f"foreign stderr lines: {err}"
    left = {p.name for p in workdir.iterdir()} - inputs
    if code == 0:
        assert out.exists(), "exit 0 without an output"
        if baseline is not None:
            assert out.read_bytes() == baseline, "success with a different result"
        return "same"
    assert code == 2, f"exit {code}: {err}"
    errors = [ln for ln in err if ln.startswith("posemeter: error: ")]
    assert len(errors) == 1 and len(err) == 1, f"not one error line: {err}"
    assert not left, f"output left behind on error: {left}"
    return "error"


class Workdir:
    """A fresh directory holding copies of the given input files (name → bytes)."""

    def __init__(self, files: dict[str, bytes]):
        self.files = files

    def __enter__(self) -> Path:
        self._tmp = tempfile.mkdtemp(prefix="fuzz")
        d = Path(self._tmp)
        for name, data in self.files.items():
            (d / name).write_bytes(data)
        return d

    def __exit__(self, *exc):
        shutil.rmtree(self._tmp, ignore_errors=True)
        return False


def chdir_run(d: Path, argv: list[str], capfd):
    old = os.getcwd()
    os.chdir(d)
    try:
        return run(argv, capfd)
    finally:
        os.chdir(old)
