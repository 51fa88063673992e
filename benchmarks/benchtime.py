"""Best-of-N timing, shared by the benchmarks.

``best(fn, repeat)`` runs ``fn`` ``repeat`` times and returns the shortest wall-clock
and CPU (this process) times in seconds and the last result.  The minimum is the
figure least disturbed by other work on a shared machine; CPU time is what an
oversubscribed machine distorts least, so benchmarks that compare candidates on one
core quote it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class Timing:
    wall_s: float  # shortest wall-clock time of one run (s)
    cpu_s: float  # shortest process CPU time of one run (s)
    result: Any  # what the last run returned


def best(fn: Callable[[], Any], repeat: int = 3) -> Timing:
    if repeat < 1:
        raise ValueError(f"repeat must be >= 1, got {repeat}")
    wall, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return Timing(wall, cpu, out)


def best_wall(fn: Callable[[], Any], repeat: int = 3) -> float:
    """Shortest wall-clock time of ``repeat`` runs (s)."""
    return best(fn, repeat).wall_s


def best_cpu(fn: Callable[[], Any], repeat: int = 3) -> float:
    """Shortest process CPU time of ``repeat`` runs (s)."""
    return best(fn, repeat).cpu_s
