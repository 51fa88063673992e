"""Scaffolding shared by the tests: waiting for a condition on a loaded machine, reading a
device until enough has arrived, running the command line in-process.

Tests wait for counts and conditions, never for fixed times; ``WAIT`` is generous because
the machine is shared (a condition met in milliseconds when idle can take seconds).
"""

from __future__ import annotations

import time

WAIT = 15.0


def wait_for(cond, timeout: float = WAIT, what: str = "condition") -> None:
    """Poll ``cond()`` every 10 ms until it is true; fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f"{what} not met in {timeout} s"
        time.sleep(0.01)


def read_until(dev, cond, timeout: float = WAIT) -> list:
    """Frames read from ``dev`` until ``cond(frames)`` holds; fail after ``timeout`` s."""
    out: list = []
    end = time.monotonic() + timeout
    while not cond(out):
        if time.monotonic() > end:
            raise AssertionError(f"condition not met in {timeout} s; {len(out)} frames")
        out += dev.read(0.05)
    return out


def run(argv, capsys) -> tuple[int, str, str]:
    """``posemeter ARGV`` (the core's commands) in-process: exit code, stdout, stderr."""
    from core.cli.main import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err
