"""Child processes of posemeter's own modules that talk over a socket pair.

The acquisition worker (``app.worker``) and the session recorder's process
(``core.session.recorder_process``) are both started as ``python -m MODULE FD …``: the
child gets one end of a ``socket.socketpair`` as file descriptor ``FD`` and the parent
keeps the other as a ``multiprocessing.connection.Connection`` (pickled messages).  Not
``multiprocessing.Process``: its spawn start re-runs the parent's ``__main__`` module in
the child (the GUI, in the worker's case).  :func:`spawn_with_socket` is that start, in
one place: the project first on the child's ``PYTHONPATH`` (so that ``-m`` finds this
checkout's modules whatever the current directory), the child's end passed and closed
here (so that the child's death ends the parent's ``recv``), standard input from
``/dev/null``, and optionally a lower CPU priority.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from typing import Callable

#: the directory that holds ``core/``, ``app/``, ``devices/``
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def project_env() -> dict[str, str]:
    """This process's environment with :data:`ROOT` first on ``PYTHONPATH``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in env.get(
        "PYTHONPATH", "").split(os.pathsep) if p])
    return env


def spawn_with_socket(command: Callable[[int], tuple[list[str], dict[str, str]]],
                      nice: int = 0):
    """Start a child with one end of a new socket pair.

    ``command(fd)`` gives the child's command line and the variables to add to
    :func:`project_env` for it, ``fd`` being the descriptor number the child's end has
    (the same in the child).  ``nice``: the child runs that much nicer than this process
    (best effort).  Returns ``(popen, connection)``."""
    from multiprocessing.connection import Connection

    a, b = socket.socketpair()
    try:
        cmd, extra = command(b.fileno())
        env = {**project_env(), **extra}
        popen = subprocess.Popen(cmd, pass_fds=(b.fileno(),), env=env, stdin=subprocess.DEVNULL)
    except BaseException:
        a.close()
        raise
    finally:
        b.close()                     # the child's end: its death must end our recv
    if nice:
        try:
            os.setpriority(os.PRIO_PROCESS, popen.pid,
                           min(19, os.getpriority(os.PRIO_PROCESS, 0) + int(nice)))
        except (AttributeError, OSError):
            pass
    return popen, Connection(a.detach())


def child_main(serve: Callable, usage: str, argv: list[str] | None = None) -> int:
    """The child's side of :func:`spawn_with_socket`: ``argv`` (default ``sys.argv[1:]``)
    is the one descriptor number ``FD``; returns ``serve(connection)``, or 2 with
    ``usage`` on standard error.  Ctrl-C in a terminal reaches the whole process group,
    so the child ignores it: its parent decides when it ends (a parent that dies ends
    the socket)."""
    import signal
    from multiprocessing.connection import Connection
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not argv[0].isdigit():
        print(f"usage: {usage}", file=sys.stderr)
        return 2
    return serve(Connection(int(argv[0])))


def proc_stat(which: str) -> list[str] | None:
    """The fields of ``/proc/WHICH/stat`` (``WHICH``: a pid, ``self``, ``self/task/TID``)
    after the command name — the state (``R``, ``S``, ``Z`` …) first — or None when there
    is no such process or thread (or no ``/proc``)."""
    try:
        with open(f"/proc/{which}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def cpu_seconds(which: str) -> float:
    """User + system CPU seconds of ``/proc/WHICH`` (:func:`proc_stat`); 0 when gone."""
    f = proc_stat(which)
    try:
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK") if f else 0.0
    except (IndexError, ValueError):
        return 0.0
