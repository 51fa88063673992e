"""Where the acquisition's CPU goes, thread by thread: the worker's work without a window.

    python benchmarks/run.py worker_cpu          # POSEMETER_WORKER_BENCH_S (default 20 s)
    python benchmarks/bench_worker_cpu.py [RIG] [--seconds S] [--record]   # one run, printed

Runs :class:`app.acquisition.Acquisition` as the worker process does (250-batch queues,
coalescing; results posted nowhere) on a rig for S seconds and reads the CPU time of every
thread from ``/proc/self/task/<tid>/stat`` (``threading`` native ids: device threads
``dev-*``, the dispatcher, the pipelines' queues ``sub-*``, the recorder's writer) and of the
simulated twins' own process.  CPU seconds per wall second, so a loaded machine changes
latency, not these (much).  A cProfile of the same threads would say the parser is the
worker's top entry: it makes tens of thousands of Python calls per second, and cProfile
charges each call its own overhead; thread CPU time does not.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.io.child import cpu_seconds  # noqa: E402


def _task_cpu(tid: int) -> float:
    return cpu_seconds(f"self/task/{tid}")


def _proc_cpu(pid: int) -> float:
    return cpu_seconds(str(pid))


def use_scalar_parser() -> None:
    """The boards' drivers as before the vectorised parser: the frame-by-frame parser and
    the message-by-message frame making (in this process)."""
    from devices import linecam_board as LB
    from devices import protocol_linecam as P

    def consume(self, data):
        if not data:
            return []
        return self._messages(self.parser.feed(data), self.params["camera_id"], time.time())

    P.FrameParser = P.ScalarFrameParser
    LB.LineBoard._consume = consume


def _group(name: str) -> str:
    if name.startswith("dev-"):
        return name
    if name.startswith("sub-"):
        return name
    return name.split("-")[0] if name.startswith("Thread") else name


def measure(rig: str | None, seconds: float, record: bool = False,
            scalar_parser: bool = False) -> dict:
    """CPU seconds per wall second by thread (and of the twins' process);
    ``scalar_parser``: the boards' drivers use the frame-by-frame parser (the before)."""
    sys.path.insert(0, str(ROOT))
    if scalar_parser:
        use_scalar_parser()
    from app.acquisition import Acquisition
    acq = Acquisition(rig, lambda *a, **k: None, queue_batches=250, coalesce=True)
    acq.open()
    srv = getattr(acq.rig, "_server", None)
    time.sleep(0.5)
    tmp = tempfile.mkdtemp()
    load0 = os.getloadavg()
    proc0 = os.times()
    twin0 = _proc_cpu(srv.proc.pid) if srv is not None else 0.0
    acq.start()
    if record:
        acq.start_recording(Path(tmp) / "s.h5")
    seen: dict[int, str] = {}
    base: dict[int, float] = {}
    end = time.time() + seconds
    t0 = time.time()
    while time.time() < end:                       # threads come and go: sample them
        for t in threading.enumerate():
            tid = t.native_id
            if tid is not None and tid not in seen:
                seen[tid] = t.name
                base[tid] = _task_cpu(tid)         # ~0 for a new thread
        last = {tid: _task_cpu(tid) for tid in seen}
        time.sleep(0.25)
    wall = time.time() - t0
    final = {tid: _task_cpu(tid) for tid in seen}
    for tid, v in final.items():
        if v == 0.0 and last.get(tid):
            final[tid] = last[tid]                 # the thread ended: its last reading
    twin = (_proc_cpu(srv.proc.pid) - twin0) if srv is not None else 0.0
    proc1 = os.times()
    st = acq.stats()
    acq.close()
    by: dict[str, float] = defaultdict(float)
    for tid, name in seen.items():
        by[_group(name)] += (final[tid] - base[tid]) / wall
    eng = st.get("engine", {})
    lost = sum(int(c.get("missing", 0)) for n, c in st.items() if n != "engine")
    ring = sum(int(c.get("ring_dropped", 0)) for n, c in st.items() if n != "engine")
    skipped = sum(int(v) for k, v in eng.items() if k.endswith(".dropped_items"))
    delivered = sum(int(c.get("delivered", 0)) for n, c in st.items() if n != "engine")
    return {"threads": dict(by), "process": (proc1.user + proc1.system - proc0.user
                                             - proc0.system) / wall,
            "twins": twin / wall, "wall": wall, "load": (load0, os.getloadavg()),
            "lost": lost, "ring_dropped": ring, "skipped": skipped, "delivered": delivered}


def measure_worker(rig: str | None, seconds: float,
                   view=("1L", "1R", "2L", "2R", "area")) -> dict:
    """The same through the real worker process (``app.worker``, as the window runs it,
    display frames of ``view`` sent): CPU by thread from the worker's own counters."""
    sys.path.insert(0, str(ROOT))
    from app.worker import WorkerAcquisition
    acq = WorkerAcquisition(rig)
    acq.open()
    acq.set_view(list(view))
    time.sleep(0.5)
    load0 = os.getloadavg()

    def snap():
        return dict((getattr(acq, "_worker_stats", None) or {}).get("threads_cpu_s", {}))
    acq.start()
    time.sleep(1.0)                               # the first counters after Start
    th0, w0, tw0, t0 = snap(), acq.worker_cpu_s(), acq.twin_cpu_s(), time.time()
    time.sleep(seconds)
    th1, w1, tw1, wall = snap(), acq.worker_cpu_s(), acq.twin_cpu_s(), time.time() - t0
    st = acq.stats()
    acq.close()
    by = {n: (v - th0.get(n, 0.0)) / wall for n, v in th1.items()}
    lost = sum(int(c.get("missing", 0)) for n, c in st.items() if n != "engine")
    ring = sum(int(c.get("ring_dropped", 0)) for n, c in st.items() if n != "engine")
    eng = st.get("engine", {})
    return {"threads": by, "process": (w1 - w0) / wall, "twins": (tw1 - tw0) / wall,
            "wall": wall, "load": (load0, os.getloadavg()), "lost": lost, "ring_dropped": ring,
            "skipped": sum(int(v) for k, v in eng.items() if k.endswith(".dropped_items")),
            "delivered": sum(int(c.get("delivered", 0)) for n, c in st.items()
                             if n != "engine")}


def _table(d: dict) -> list[str]:
    rows = sorted(d["threads"].items(), key=lambda kv: -kv[1])
    out = ["| thread | CPU (% of one core) |", "|---|---:|"]
    out += [f"| `{n}` | {100 * v:.1f} |" for n, v in rows if v >= 0.002]
    out += [f"| **acquisition process (sum)** | **{100 * d['process']:.1f}** |",
            f"| twins' own process (sim server) | {100 * d['twins']:.1f} |"]
    return out


def _summary(d: dict) -> str:
    la = " ".join(f"{x:.2f}" for x in d["load"][0]) + " → " + \
        " ".join(f"{x:.2f}" for x in d["load"][1])
    return (f"{d['delivered']} frames delivered, lost {d['lost']}, ring dropped "
            f"{d['ring_dropped']}, pipeline items skipped {d['skipped']}; load {la}")


def run() -> str:
    seconds = float(os.environ.get("POSEMETER_WORKER_BENCH_S", "20"))
    lines = [f"## Worker CPU by thread (`benchmarks/bench_worker_cpu.py`), {seconds:g} s per run",
             "", "Default System B rig (4 boards × 2 kHz raw, camera 60 fps, tilt). CPU per "
             "thread from `/proc/self/task/*/stat` (% of one core), and of the twins' own "
             "process (sim server). Through the worker process as the window runs it (the "
             "panels' display frames sent), and the worker's work without a window "
             "(`Acquisition`, 250-batch coalesced queues), with the boards' frame-by-frame "
             "parser for comparison. A profiler would put the parser first (it makes 10⁵ "
             "calls/s and cProfile charges each); thread CPU time does not.", ""]
    runs = (("worker process (`app.worker`), display frames of 1L–2R and area",
             lambda: measure_worker(None, seconds)),
            ("without a window, recording a session", lambda: measure(None, seconds, True)),
            ("without a window, not recording", lambda: measure(None, seconds)),
            ("without a window, not recording, frame-by-frame parser (before)",
             lambda: measure(None, seconds, False, True)))
    for title, fn in runs:
        d = fn()
        lines += [f"### {title}", "", *_table(d), "", _summary(d), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("rig", nargs="?", default=None)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--scalar-parser", action="store_true")
    ap.add_argument("--worker", action="store_true", help="through the worker process")
    a = ap.parse_args(argv)
    d = measure_worker(a.rig, a.seconds) if a.worker else \
        measure(a.rig, a.seconds, a.record, a.scalar_parser)
    print("\n".join(_table(d)))
    print(_summary(d))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
