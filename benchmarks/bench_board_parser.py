"""The line boards' driver path, frame by frame vs batched: parse + make the frames.

    python benchmarks/run.py board_parser

What a board's device thread does with every read: ``LineBoard._consume`` (parse the bytes,
turn the data frames into :class:`devices.base.Frame` objects, count gaps, map the clock),
in memory, for reads of 1, 4, 20 and 100 frames (a 2 kHz board read every 2 ms gives ~4;
peak mode at 10 kHz ~20; a loaded machine reads less often and gets more).  Before: the
frame-by-frame ``ScalarFrameParser`` and the message-by-message frame making; now: the
batched ``FrameParser.feed_batch`` (payloads decoded per kind in one numpy call) and the
batch path of the driver.  CPU time of the thread (``time.thread_time``), best of 5: the
machine is shared.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from devices import linecam_board as LB  # noqa: E402
from devices import protocol_linecam as P  # noqa: E402

READS = (1, 4, 20, 100)


def _streams() -> dict[str, list[bytes]]:
    rng = np.random.default_rng(0)
    raw = [P.encode_raw(0, k, 500 * k, rng.integers(0, 4096, 2048).astype(np.uint16),
                        P.strobe_flags(k % 4)) for k in range(4000)]
    one = np.array([[1000.25, 3000.0, 5.5]])
    peaks = [P.encode_peaks(0, k, 100 * k, one if k % 4 != 3 else one[:0], P.strobe_flags(k % 4))
             for k in range(40000)]
    return {"raw, 2048 px": raw, "peaks (3 of 4 frames with one peak)": peaks}


def _per_frame_us(frames: list[bytes], per: int) -> float:
    chunks = [b"".join(frames[i:i + per]) for i in range(0, len(frames), per)]
    best = float("inf")
    for _ in range(5):
        d = LB.LineBoard("b", port_factory=lambda: None)
        t0 = time.thread_time()
        n = 0
        for c in chunks:
            n += len(d._consume(c))
        best = min(best, time.thread_time() - t0)
        assert n == len(frames)
    return best / len(frames) * 1e6


def measure() -> dict:
    streams = _streams()
    now = {(s, k): _per_frame_us(f, k) for s, f in streams.items() for k in READS}
    saved = (P.FrameParser, LB.LineBoard._consume)
    import bench_worker_cpu
    bench_worker_cpu.use_scalar_parser()
    try:
        before = {(s, k): _per_frame_us(f, k) for s, f in streams.items() for k in READS}
    finally:
        P.FrameParser, LB.LineBoard._consume = saved
    return {"now": now, "before": before, "load": os.getloadavg()}


def run() -> str:
    d = measure()
    L = ["## Line boards: the driver's parse + frame making, frame by frame vs batched", "",
         "`LineBoard._consume` in memory (`benchmarks/bench_board_parser.py`): µs of CPU per "
         "frame (thread CPU time, best of 5), by frames per read. Before: `ScalarFrameParser` "
         "and message-by-message frames; now: `FrameParser.feed_batch` and the driver's batch "
         f"path. Load average {' '.join(f'{x:.1f}' for x in d['load'])}.", "",
         "| stream | frames per read | before (µs/frame) | now (µs/frame) | ratio |",
         "|---|---:|---:|---:|---:|"]
    for (s, k), v in d["now"].items():
        b = d["before"][s, k]
        L.append(f"| {s} | {k} | {b:.2f} | {v:.2f} | {b / v:.2f}× |")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    print(run())
