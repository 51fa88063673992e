"""Watchdog of a test run (started by ``tests/conftest.py``): ``python hangwatch.py PID HANG_S``.

Reads ``start NODEID`` / ``end`` lines on standard input, one pair per test.  A test still
running after ``HANG_S`` seconds is taken for hung: the watched process's native stacks
(gdb, where installed: ``thread apply all bt``) go into ``posemeter-hang-PID.txt`` in the
temporary directory and to standard error, then the process gets SIGABRT, on which
pytest's faulthandler prints every thread's Python stack.  Ends with its standard input.
"""

from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time


def main(argv: list[str]) -> int:
    pid, hang_s = int(argv[0]), float(argv[1])
    test, since = None, 0.0
    buf = ""
    while True:
        ready, _, _ = select.select([sys.stdin], [], [], 5.0)
        if ready:
            chunk = os.read(sys.stdin.fileno(), 65536).decode(errors="replace")
            if not chunk:
                return 0
            buf += chunk
            *lines, buf = buf.split("\n")
            for line in lines:
                if line.startswith("start "):
                    test, since = line[6:], time.monotonic()
                elif line == "end":
                    test = None
        if test is not None and time.monotonic() - since > hang_s:
            dump(pid, test, hang_s)
            return 1


def dump(pid: int, test: str, hang_s: float) -> None:
    path = os.path.join(tempfile.gettempdir(), f"posemeter-hang-{pid}.txt")
    with open(path, "w") as f:
        f.write(f"test {test} still running after {hang_s:.0f} s\n")
        gdb = shutil.which("gdb")
        if gdb:
            f.write("--- native stacks (gdb) ---\n")
            f.flush()
            try:
                subprocess.run([gdb, "-p", str(pid), "-batch", "-ex", "thread apply all bt"],
                               stdout=f, stderr=subprocess.STDOUT, timeout=120)
            except subprocess.TimeoutExpired:
                f.write("gdb timed out\n")
        else:
            f.write("(gdb not installed: no native stacks)\n")
    with open(path) as f:
        sys.stderr.write(f.read())
    sys.stderr.write(f"\nhangwatch: {path}; aborting {pid} (its Python stacks follow)\n")
    sys.stderr.flush()
    os.kill(pid, signal.SIGABRT)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
