"""cProfile on every thread of a process (``python -m app.measure --profile FILE``).

``cProfile`` profiles only the thread that enabled it; the application's work runs
on the engine's device threads, its dispatcher, the pipelines' threads and the
recorder's writer.  :func:`start` installs a hook (``threading.setprofile``) that
gives every thread started afterwards its own ``cProfile.Profile``;
:func:`stop` merges them (and the calling thread's) into one ``pstats.Stats``.
No Qt, no app imports: the worker process uses it too.

The timer is each thread's own CPU time (``time.thread_time``), not the wall clock: on
a shared machine a wall-time profile is full of waits (select, locks, sleeps) and of
time the thread spent descheduled; the CPU-time profile says where the CPU goes.
"""

from __future__ import annotations

import cProfile
import io
import pstats
import sys
import threading
import time

_profiles: list[cProfile.Profile] = []
_lock = threading.Lock()


def _new() -> cProfile.Profile:
    return cProfile.Profile(time.thread_time)


def _hook(*_a) -> None:
    sys.setprofile(None)              # replace the bootstrap hook by a real profiler
    p = _new()
    with _lock:
        _profiles.append(p)
    p.enable()


def start() -> None:
    threading.setprofile(_hook)
    p = _new()
    with _lock:
        _profiles.append(p)
    p.enable()


def reset() -> None:
    """Forget what was measured so far (on every thread): profile from here on, e.g.
    the steady state after a window opened.  A thread's entries made while it is
    inside a function that was entered before the reset are still counted."""
    with _lock:
        profs = list(_profiles)
    for p in profs:
        p.clear()


def stop(path: str | None = None) -> pstats.Stats | None:
    threading.setprofile(None)
    with _lock:
        profs = list(_profiles)
        _profiles.clear()
    st = None
    for p in profs:
        try:
            p.disable()
            p.create_stats()
        except Exception:                  # pragma: no cover - a thread still inside it
            continue
        if not getattr(p, "stats", None):
            continue
        if st is None:
            st = pstats.Stats(p)
        else:
            st.add(p)
    if st is not None and path:
        st.dump_stats(path)
    return st


def top(st: pstats.Stats, n: int = 25, sort: str = "tottime") -> str:
    """The ``n`` functions with the most own time, as text."""
    buf = io.StringIO()
    st.stream = buf
    st.sort_stats(sort).print_stats(n)
    return buf.getvalue()
