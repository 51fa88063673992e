"""The near pipeline on the live path (``python benchmarks/run.py near_live``): one camera
frame a call, as the acquisition delivers them at 60 fps, in the three places it can run.

* **alone**: :class:`devices.pipeline.NearPipeline` on this process's only busy thread;
* **beside the acquisition's threads, in their interpreter**: the same, while six threads
  each wake every millisecond (the worker's device readers, dispatcher, sender and
  sink do so hundreds of times a second) and one thread does pure-Python work (the far
  pipeline's per-line part): one GIL for all;
* **in a process of its own** (:class:`devices.pipeline_process.PipelineProcess`, what
  the worker uses), beside the same threads, the frames through its shared-memory ring.

Frames: 240 area-camera images of the simulated default rig at 1.5–2.5 m (LEDs lit; the
pose's mirror candidate takes ~11 LM iterations there).  Reported: CPU a frame of the
thread (process) that runs the pipeline, and wall time from the frame given to its
result.  The obvious alternative for the pose itself, OpenCV's IPPE + RefineLM a frame,
is in the ``near`` section (10⁵ frames).
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from core.io.child import cpu_seconds  # noqa: E402
from devices.pipeline import NearPipeline  # noqa: E402
from devices.pipeline_process import PipelineProcess  # noqa: E402
from devices.rigconfig import Rig, load_rig  # noqa: E402
from devices.scene_core import CoreScene  # noqa: E402


def rig_frames(n: int = 240):
    """``n`` images of the simulated rig's area camera near 2 m, copied out."""
    epoch = time.time()
    frames = []
    with Rig(load_rig(), scene=CoreScene(t0=epoch - 70.0), epoch=epoch) as rig:
        model, target = rig.area_camera_model(), rig.near_target()
        eng = rig.engine()
        eng.subscribe(lambda fs: frames.extend(f._replace(data=np.array(f.data))
                                               for f in fs if f.kind == "image"))
        eng.start()
        end = time.monotonic() + 60.0
        while len(frames) < n and time.monotonic() < end:
            time.sleep(0.05)
        eng.stop()
    return frames[:n], model, target


class Load:
    """Six threads waking every millisecond and one doing Python work, as long as it is
    entered."""

    def __init__(self):
        self.stop = False
        self.threads = [threading.Thread(target=self._wake, daemon=True) for _ in range(6)]
        self.threads.append(threading.Thread(target=self._work, daemon=True))

    def _wake(self):
        while not self.stop:
            time.sleep(0.001)

    def _work(self):
        while not self.stop:
            sum(i * i for i in range(2000))
            time.sleep(0.002)

    def __enter__(self):
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self.stop = True
        for t in self.threads:
            t.join()


def _paced(frames, give, period_s: float) -> dict:
    """Give the frames one at a time at the camera's rate; their send times."""
    sent = {}
    t_next = time.perf_counter()
    for f in frames:
        while time.perf_counter() < t_next:
            time.sleep(0.0005)
        sent[f.counter] = time.perf_counter()
        give(f)
        t_next += period_s
    return sent


def in_thread(frames, model, target, period_s: float = 1 / 60):
    """The pipeline on a thread of this process fed at the camera's rate (as the
    in-process acquisition's queued subscriber): its thread CPU, frame → result."""
    import queue
    npl = NearPipeline(model, target)
    q: queue.Queue = queue.Queue()
    got, cpu = {}, []

    def work():
        c0 = time.thread_time()
        while (f := q.get()) is not None:
            r = npl.process([f])
            if r is not None:
                got.update({int(c): time.perf_counter() for c in r["frame"]})
        cpu.append(time.thread_time() - c0)

    th = threading.Thread(target=work)
    th.start()
    sent = _paced(frames, q.put, period_s)
    q.put(None)
    th.join()
    lat = [got[c] - sent[c] for c in sent if c in got]
    return cpu[0] / len(frames), float(np.median(lat)), len(got), float(np.percentile(lat, 99))


def in_process(frames, model, target, period_s: float = 1 / 60):
    """Frames given at the camera's rate; wall = from a frame given to its result."""
    got = {}
    p = PipelineProcess("devices.pipeline:NearPipeline", (model, target), name="near",
                        on_result=lambda r: got.update({int(c): time.perf_counter()
                                                         for c in r["frame"]}))
    try:
        c0 = cpu_seconds(str(p.popen.pid))
        sent = _paced(frames, lambda f: p([f]), period_s)
        end = time.monotonic() + 10.0
        while len(got) < len(frames) and time.monotonic() < end:
            time.sleep(0.01)
        cpu = cpu_seconds(str(p.popen.pid)) - c0
    finally:
        p.close(10.0)
    lat = [got[c] - sent[c] for c in sent if c in got]
    return cpu / len(frames), float(np.median(lat)), len(got), float(np.percentile(lat, 99))


def run() -> str:
    frames, model, target = rig_frames()
    in_thread(frames[:20], model, target)                     # imports, caches
    cases = [("alone, on a thread of this process", in_thread(frames, model, target))]
    with Load():
        cases.append(("beside 7 busy threads, on a thread of their interpreter",
                      in_thread(frames, model, target)))
        cases.append(("beside 7 busy threads, **in a process of its own**",
                      in_process(frames, model, target)))
    cases.append(("alone, in a process of its own", in_process(frames, model, target)))
    lines = ["## Near pipeline on the live path: in the acquisition's interpreter or its own",
             "", f"{len(frames)} images of the simulated default rig at ~2 m, given one at a "
             "time at 60 fps; CPU of the thread (or the child process) that runs the "
             "pipeline, and the time from a frame given to its result.", "",
             "| where | CPU ms a frame | frame → result median / p99 ms | results |",
             "|---|---:|---:|---:|"]
    lines += [f"| {w} | {c * 1e3:.2f} | {m * 1e3:.1f} / {p * 1e3:.1f} | {n} |"
              for w, (c, m, n, p) in cases]
    (a, *_), (b, bm, _, bp), (c, cm, _, cp) = (x for _, x in cases[:3])
    lines += ["", f"Beside the threads, in their interpreter the pipeline costs {b / a:.2f}× "
              f"its CPU alone and its results come {bm * 1e3:.0f} / {bp * 1e3:.0f} ms after "
              f"the frame (median / p99); in a process of its own {c / a:.2f}× (the ring's "
              f"copy and the socket included) and {cm * 1e3:.0f} / {cp * 1e3:.0f} ms."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
