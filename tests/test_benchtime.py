"""The benchmarks' shared best-of-N timer (benchmarks/benchtime.py)."""

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from benchtime import best, best_cpu, best_wall  # noqa: E402


def test_best_keeps_the_shortest_run_and_the_result():
    sleeps = iter([0.05, 0.0, 0.03])

    def fn():
        time.sleep(next(sleeps))
        return "done"

    t = best(fn, 3)
    assert t.result == "done"
    assert t.wall_s < 0.02          # the 0 s run, not the mean (≈ 27 ms) or the last
    assert t.cpu_s < 0.02           # sleeping costs no CPU


def test_cpu_time_counts_work_not_waiting():
    def spin():
        t0 = time.process_time()
        while time.process_time() - t0 < 0.03:
            pass

    assert best_cpu(spin, 1) >= 0.03
    assert best_cpu(lambda: time.sleep(0.03), 1) < 0.01
    assert best_wall(lambda: time.sleep(0.03), 1) >= 0.03


def test_repeat_must_be_positive():
    with pytest.raises(ValueError, match="repeat must be >= 1"):
        best(lambda: None, 0)
